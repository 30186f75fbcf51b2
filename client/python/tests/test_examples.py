"""The examples as a user runs them: client/python/examples/*.py with this interpreter."""

import json
import os
import re
import subprocess
import sys

import pytest

EXAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples")
FLY = os.path.join(EXAMPLES, "fly_mission.py")
SUMMARY = re.compile(r"^position_error_m: rms=([0-9.]+) final=([0-9.]+) max=([0-9.]+)$",
                     re.MULTILINE)


def fly(server, plan_file, *args):
    return subprocess.run([sys.executable, FLY, "--server=" + server.address, plan_file] +
                          list(args), capture_output=True, text=True, timeout=120)


def write_plan(tmp_path, plan, name="plan.json"):
    path = tmp_path / name
    path.write_text(json.dumps(plan))
    return str(path)


SHORT_PLAN = {"label": "short", "speed_mps": 3.0, "waypoints": [[0, 0], [120, 0], [240, 30]],
              "start": {"x_m": 0, "y_m": 8, "psi_deg": 0}, "duration_s": 70,
              "controller": {"sample_time_s": 0.5, "observer": "OBSERVER_KIND_EKF"},
              "disturbance": "paper"}  # the path takes 81 s


def test_short_plan_converges_onto_the_path(server, tmp_path):
    result = fly(server, write_plan(tmp_path, dict(SHORT_PLAN, check={"final_position_m": 2})))
    assert result.returncode == 0, result.stderr
    rms, final, worst = map(float, SUMMARY.search(result.stdout).groups())
    assert worst >= 7.9  # it started 8 m off
    assert final < 2.0
    assert re.search(r"^steps: 140 \(70\.0 s\)$", result.stdout, re.MULTILINE)


# The Otter USV of sim/vessels/otter.textproto: the full model (m23, quadratic damping).
OTTER_PLAN = {
    "label": "otter", "speed_mps": 1.5, "waypoints": [[0, 0], [40, 0], [70, 15]],
    "start": {"x_m": 0, "y_m": 2, "psi_deg": 0}, "duration_s": 45,
    "vessel": {"m11_kg": 85.28, "m22_kg": 162.5, "m33_kgm2": 42.65, "d11_kgps": 77.55,
               "d22_kgps": 162.5, "d33_kgm2ps": 42.65, "m23_kgm": 12.25,
               "dv_quad_kgpm": 211.1, "dr_quad_kgm2": 487.3},
    "controller": {"sample_time_s": 0.1, "observer": "OBSERVER_KIND_EKF",
                   "bounds": {"min": {"surge_n": -54, "yaw_nm": -31.2},
                              "max": {"surge_n": 160, "yaw_nm": 31.2}}},
}


def test_a_plans_vessel_is_the_controllers_model_and_the_simulated_ship(server, tmp_path):
    result = fly(server, write_plan(tmp_path, dict(OTTER_PLAN,
                                                   check={"final_position_m": 0.5})))
    assert result.returncode == 0, result.stdout + result.stderr
    surge, yaw = map(float, re.search(r"^max_abs_input: surge_n=([0-9.]+) yaw_nm=([0-9.]+)",
                                      result.stdout, re.MULTILINE).groups())
    assert 0 < surge <= 160 and 0 < yaw <= 31.5  # the Otter's bounds, not the paper ship's
    assert re.search(r"^steps: 450 \(45\.0 s\)$", result.stdout, re.MULTILINE)


def test_a_check_that_is_not_met_exits_3(server, tmp_path):
    plan = dict(SHORT_PLAN, duration_s=5, check={"final_position_m": 0.001})
    result = fly(server, write_plan(tmp_path, plan))
    assert result.returncode == 3
    assert "CHECK FAILED: final_position_m" in result.stderr


@pytest.mark.parametrize("plan_file", ["mission.json", "mission.yaml"])
def test_shipped_plans_fly_within_their_checks(server, plan_file):
    if plan_file.endswith(".yaml"):
        pytest.importorskip("yaml")
    result = fly(server, os.path.join(EXAMPLES, plan_file))
    assert result.returncode == 0, result.stdout + result.stderr
    assert SUMMARY.search(result.stdout)


@pytest.mark.parametrize("change, message", [
    ({"speed_mps": None}, "waypoints need speed_mps"),
    ({"waypoints": [[0, 0]]}, "at least 2"),
    ({"waypoints": [[0, 0], [0, 0]]}, "waypoints[1] repeats"),
    ({"colour": "red"}, "unknown plan keys: colour"),
    ({"controller": {"sample_time": 0.5}}, "controller:"),
    ({"disturbance": "storm"}, "disturbance must be one of"),
    ({"vessel": {"m11_kg": "heavy"}}, "vessel:"),
])
def test_bad_plans_exit_2_naming_the_problem(server, tmp_path, change, message):
    plan = dict(SHORT_PLAN, **change)
    plan = {k: v for k, v in plan.items() if v is not None}
    result = fly(server, write_plan(tmp_path, plan))
    assert result.returncode == 2
    assert message in result.stderr, result.stderr


def test_a_plan_the_server_refuses_exits_1_with_its_code(server, tmp_path):
    plan = dict(SHORT_PLAN, vessel={"m11_kg": 1e5})  # the other five left 0
    result = fly(server, write_plan(tmp_path, plan))
    assert result.returncode == 1
    assert result.stderr.startswith("ERROR INVALID_ARGUMENT:"), result.stderr

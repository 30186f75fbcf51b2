"""shipctl.plant: the simulated ship and the segment reference."""

import math

import numpy as np
import pytest

from shipctl import pb
from shipctl.plant import PAPER_SHIP, Ship, no_disturbance, segment_reference_pose


def test_surge_settles_where_thrust_equals_damping():
    ship = Ship(disturbance=no_disturbance)
    state = np.zeros(6)
    tau = np.array([PAPER_SHIP["d11_kgps"] * 4.0, 0.0])  # d11 u = tau_u at u = 4 m/s
    for k in range(200):
        state = ship.step(state, tau, k * 1.0, 1.0)
    assert state[3] == pytest.approx(4.0, rel=1e-3)
    assert abs(state[1]) < 1e-9 and abs(state[2]) < 1e-12  # straight on, no yaw input


def test_ship_parameters_as_the_server_reads_them():
    paper = Ship(pb.ShipParameters())
    assert paper.params["m11_kg"] == 120e3
    with pytest.raises(ValueError, match="left 0: m22_kg"):
        Ship({"m11_kg": 1e5, "m33_kgm2": 1e7, "d11_kgps": 1e4, "d22_kgps": 1e5,
              "d33_kgm2ps": 1e6})
    with pytest.raises(ValueError, match="unknown ship parameters: mass"):
        Ship({"mass": 1.0})
    with pytest.raises(ValueError, match="m23"):
        Ship(dict(PAPER_SHIP, m23_kgm=1e9))


def test_full_model_terms_change_the_motion():
    tau = np.array([0.0, 1e5])  # a yaw moment only, from rest
    plain = Ship(disturbance=no_disturbance).step(np.zeros(6), tau, 0.0, 5.0)
    coupled = Ship(dict(PAPER_SHIP, m23_kgm=2e5, dr_quad_kgm2=1e9),
                   disturbance=no_disturbance).step(np.zeros(6), tau, 0.0, 5.0)
    assert plain[4] == 0.0 and abs(coupled[4]) > 1e-4  # m23: the yaw moment drives sway
    assert coupled[5] < plain[5]  # quadratic yaw damping


def test_segment_reference_pose_follows_lines_and_arcs():
    path = pb.PathSpec(start=pb.Pose(x_m=0.0, y_m=0.0, psi_rad=0.0), start_time_s=10.0)
    path.segments.add().line.CopyFrom(pb.LineSegment(length_m=100.0, speed_mps=4.0))
    path.segments.add().arc.CopyFrom(pb.ArcSegment(radius_m=50.0, turn_angle_rad=math.pi,
                                                   speed_mps=5.0))
    assert segment_reference_pose(path, 0.0) == (0.0, 0.0, 0.0)  # before the start
    assert segment_reference_pose(path, 20.0) == pytest.approx((40.0, 0.0, 0.0))
    half_turn_s = math.pi * 50.0 / 5.0
    # A positive turn goes to starboard (+y): the half circle ends 100 m over, heading back.
    assert segment_reference_pose(path, 35.0 + half_turn_s) == \
        pytest.approx((100.0, 100.0, math.pi))
    # After the end: straight on at the last speed.
    assert segment_reference_pose(path, 37.0 + half_turn_s) == \
        pytest.approx((90.0, 100.0, math.pi))

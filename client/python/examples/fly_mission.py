#!/usr/bin/env python3
"""Flies a mission plan on a ship_server: a scripted client with a simulated ship.

The plan (JSON, or YAML when python3-yaml is installed: by the file's extension) says
where to go and with what:

    {
      "label": "harbour-loop",                  # optional session label
      "speed_mps": 3.0,                         # with "waypoints": the speed along them
      "waypoints": [[0, 0], [300, 0], [450, 150]],   # x (north), y (east) in m
      "path": {...},                            # instead of waypoints: a shipctl.v1.PathSpec
                                                #   in JSON form (segments: line / arc)
      "start": {"x_m": 0, "y_m": 15, "psi_deg": 0},  # the ship's initial pose, at rest
                                                #   (default: the path's start, its heading)
      "duration_s": 200,                        # default: the path's duration
      "controller": {"sample_time_s": 0.5, "observer": "OBSERVER_KIND_EKF"},
                                                # a shipctl.v1.ControllerConfig, JSON form
      "vessel": {"m11_kg": 120e3, ...},         # shipctl.v1.ShipParameters (default: the
                                                #   paper's ship): the controller's model
                                                #   and the simulated ship alike
      "disturbance": "paper",                   # "paper" (section 4's d1, d2) or "none"
      "check": {"final_position_m": 5, "max_position_m": 30}  # optional limits
    }

It creates a session with that path and configuration, then simulates the ship
(shipctl.plant.Ship: the session's effective ship parameters, RK4 at Ta/10) in closed loop
over a Control stream, and prints a summary: position and heading errors against the
server's reference (StepReply.reference), the largest inputs, the distance sailed.

    python3 fly_mission.py --server=HOST:PORT mission.json [--duration_s=S] [--token=T]

Exit codes: 0 ok, 1 RPC error, 2 bad plan or arguments, 3 a "check" limit exceeded.
"""

import argparse
import json
import math
import os
import sys

import grpc
import numpy as np
from google.protobuf import json_format

from shipctl import ShipControlClient, failure_text, pb
from shipctl.plant import Ship, no_disturbance, paper_disturbance, wrap

PLAN_KEYS = {"label", "speed_mps", "waypoints", "path", "start", "duration_s", "controller",
             "vessel", "disturbance", "check"}
CHECK_KEYS = {"final_position_m", "max_position_m", "final_heading_deg"}
DISTURBANCES = {"paper": paper_disturbance, "none": no_disturbance}


class PlanError(ValueError):
    pass


def load_plan(path):
    """The plan file as a dict (JSON, or YAML for .yaml / .yml)."""
    with open(path) as f:
        text = f.read()
    if os.path.splitext(path)[1].lower() in (".yaml", ".yml"):
        try:
            import yaml  # python3-yaml
        except ImportError:
            raise PlanError("%s: YAML plans need PyYAML (Debian: python3-yaml)" % path)
        try:
            plan = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise PlanError("%s: %s" % (path, e))
    else:
        try:
            plan = json.loads(text)
        except json.JSONDecodeError as e:
            raise PlanError("%s: %s" % (path, e))
    if not isinstance(plan, dict):
        raise PlanError("%s: a plan is a mapping of the keys %s" % (path, sorted(PLAN_KEYS)))
    return plan


def positive(plan, key):
    value = plan[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or \
            not math.isfinite(value):
        raise PlanError("%s must be a number > 0, is %r" % (key, value))
    return float(value)


def waypoint_path(waypoints, speed_mps):
    """A PathSpec through the waypoints at a constant speed (time-stamped by distance)."""
    if not isinstance(waypoints, list) or len(waypoints) < 2:
        raise PlanError("waypoints must be a list of at least 2 [x_m, y_m] points")
    path = pb.PathSpec(start_time_s=0.0)
    t, previous = 0.0, None
    for i, point in enumerate(waypoints):
        if (not isinstance(point, (list, tuple)) or len(point) != 2 or
                not all(isinstance(v, (int, float)) and math.isfinite(v) for v in point)):
            raise PlanError("waypoints[%d] must be [x_m, y_m], is %r" % (i, point))
        if previous is not None:
            leg = math.hypot(point[0] - previous[0], point[1] - previous[1])
            if leg == 0.0:
                raise PlanError("waypoints[%d] repeats the point before it" % i)
            t += leg / speed_mps
        path.waypoints.add(t_s=t, x_m=float(point[0]), y_m=float(point[1]))
        previous = point
    first, second = path.waypoints[0], path.waypoints[1]
    path.start.CopyFrom(pb.Pose(x_m=first.x_m, y_m=first.y_m,
                                psi_rad=math.atan2(second.y_m - first.y_m,
                                                   second.x_m - first.x_m)))
    return path


def path_duration_s(path):
    if path.waypoints:
        return path.waypoints[-1].t_s - path.start_time_s
    total = 0.0
    for segment in path.segments:
        kind = segment.WhichOneof("kind")
        if kind == "line":
            total += segment.line.length_m / segment.line.speed_mps
        elif kind == "arc":
            total += abs(segment.arc.turn_angle_rad) * segment.arc.radius_m / \
                segment.arc.speed_mps
    return total


def parse_message(value, message, key):
    if not isinstance(value, dict):
        raise PlanError("%s must be a mapping (a %s in JSON form)" % (
            key, message.DESCRIPTOR.full_name))
    try:
        return json_format.ParseDict(value, message)
    except json_format.ParseError as e:
        raise PlanError("%s: %s" % (key, e))


def build_mission(plan, duration_override=None):
    """The plan -> (CreateSessionRequest, initial state [x, y, psi, u, v, r], duration s,
    disturbance function, checks); PlanError naming what is wrong."""
    unknown = sorted(set(plan) - PLAN_KEYS)
    if unknown:
        raise PlanError("unknown plan keys: %s (known: %s)" % (
            ", ".join(unknown), ", ".join(sorted(PLAN_KEYS))))
    if ("waypoints" in plan) == ("path" in plan):
        raise PlanError("a plan has either waypoints (with speed_mps) or a path")
    if "waypoints" in plan:
        if "speed_mps" not in plan:
            raise PlanError("waypoints need speed_mps")
        path = waypoint_path(plan["waypoints"], positive(plan, "speed_mps"))
    else:
        if "speed_mps" in plan:
            raise PlanError("speed_mps goes with waypoints; a path's segments have their own")
        path = parse_message(plan["path"], pb.PathSpec(), "path")

    config = parse_message(plan.get("controller", {}), pb.ControllerConfig(), "controller")
    if "vessel" in plan:
        config.ship.CopyFrom(parse_message(plan["vessel"], pb.ShipParameters(), "vessel"))

    start = plan.get("start", {})
    if not isinstance(start, dict) or set(start) - {"x_m", "y_m", "psi_deg"}:
        raise PlanError("start must be a mapping of x_m, y_m, psi_deg")
    pose = (float(start.get("x_m", path.start.x_m)), float(start.get("y_m", path.start.y_m)),
            math.radians(start["psi_deg"]) if "psi_deg" in start else path.start.psi_rad)
    if not all(math.isfinite(v) for v in pose):
        raise PlanError("start must be finite")

    if duration_override is not None:
        duration = duration_override
    elif "duration_s" in plan:
        duration = positive(plan, "duration_s")
    else:
        duration = path_duration_s(path)

    name = plan.get("disturbance", "none")
    if name not in DISTURBANCES:
        raise PlanError("disturbance must be one of %s, is %r" % (sorted(DISTURBANCES), name))
    checks = plan.get("check", {})
    if not isinstance(checks, dict) or set(checks) - CHECK_KEYS:
        raise PlanError("check must be a mapping of %s" % ", ".join(sorted(CHECK_KEYS)))

    request = pb.CreateSessionRequest(
        config=config, path=path, start_time_s=path.start_time_s,
        initial_pose=pb.Pose(x_m=pose[0], y_m=pose[1], psi_rad=pose[2]),
        label=str(plan.get("label", "fly_mission")))
    state = np.array([pose[0], pose[1], pose[2], 0.0, 0.0, 0.0])
    return request, state, duration, DISTURBANCES[name], checks


def fly(client, request, state, duration_s, disturbance):
    """Flies the mission; returns the summary (a dict)."""
    created = client.create_session(request)
    config = created.effective_config
    ta = config.sample_time_s
    ship = Ship(config.ship, disturbance=disturbance, substeps=10)
    steps = max(1, int(round(duration_s / ta)))
    t0 = request.start_time_s
    position_errors, heading_errors = [], []
    max_abs_input = np.zeros(2)
    distance, fallbacks = 0.0, 0
    try:
        with client.open_stream() as stream:
            for k in range(steps):
                t = t0 + k * ta
                reply = stream.step(pb.StepRequest(
                    session_id=created.session_id, seq=k + 1, t_s=t,
                    pose=pb.Pose(x_m=state[0], y_m=state[1], psi_rad=state[2])))
                position_errors.append(math.hypot(state[0] - reply.reference.x_m,
                                                  state[1] - reply.reference.y_m))
                heading_errors.append(math.degrees(wrap(state[2] - reply.reference.psi_rad)))
                tau = np.array([reply.applied.surge_n, reply.applied.yaw_nm])
                if not np.all(np.isfinite(tau)):
                    raise ValueError("non-finite control at t=%g: %s" % (t, tau))
                max_abs_input = np.maximum(max_abs_input, np.abs(tau))
                fallbacks += reply.fallback
                before = state
                state = ship.step(state, tau, t, ta)
                distance += math.hypot(state[0] - before[0], state[1] - before[1])
    finally:
        try:
            client.close(created.session_id)
        except grpc.RpcError:
            pass  # best effort; the server's idle timeout reaps it otherwise
    pos, head = np.array(position_errors), np.array(heading_errors)
    return {
        "session_id": created.session_id, "steps": steps, "sample_time_s": ta,
        "controller": pb.ControllerKind.Name(config.kind),
        "observer": pb.ObserverKind.Name(config.observer),
        "position_error_m": (math.sqrt(np.mean(pos ** 2)), pos[-1], pos.max()),
        "heading_error_deg": (math.sqrt(np.mean(head ** 2)), abs(head[-1]), np.abs(head).max()),
        "max_abs_input": tuple(max_abs_input), "fallbacks": fallbacks,
        "distance_m": distance, "final_state": state,
    }


def print_summary(s):
    print("session_id: %s" % s["session_id"])
    print("controller: %s observer=%s Ta=%g s" % (s["controller"], s["observer"],
                                                  s["sample_time_s"]))
    print("steps: %d (%.1f s)" % (s["steps"], s["steps"] * s["sample_time_s"]))
    print("position_error_m: rms=%.3f final=%.3f max=%.3f" % s["position_error_m"])
    print("heading_error_deg: rms=%.3f final=%.3f max=%.3f" % s["heading_error_deg"])
    print("max_abs_input: surge_n=%.0f yaw_nm=%.0f fallbacks=%d" % (
        s["max_abs_input"] + (s["fallbacks"],)))
    x = s["final_state"]
    print("distance_m: %.1f" % s["distance_m"])
    print("final_pose: x=%.2f y=%.2f psi_deg=%.2f u=%.3f" % (
        x[0], x[1], math.degrees(x[2]), x[3]))


def failed_checks(summary, checks):
    limits = {"final_position_m": summary["position_error_m"][1],
              "max_position_m": summary["position_error_m"][2],
              "final_heading_deg": summary["heading_error_deg"][1]}
    return ["%s %.3f > %g" % (key, limits[key], float(limit))
            for key, limit in sorted(checks.items()) if not limits[key] <= float(limit)]


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("plan", help="mission plan, .json or .yaml")
    parser.add_argument("--server", required=True, help="ship_server HOST:PORT")
    parser.add_argument("--duration_s", type=float, default=None,
                        help="fly this long instead of the plan's duration")
    parser.add_argument("--token", default=None)
    parser.add_argument("--tls_ca", default=None, help="PEM root certificates (TLS)")
    parser.add_argument("--timeout_s", type=float, default=10.0, help="per-call deadline")
    args = parser.parse_args(argv)  # exits 2 on bad arguments
    if args.duration_s is not None and not args.duration_s > 0:
        parser.error("--duration_s must be > 0")
    try:
        request, state, duration, disturbance, checks = build_mission(
            load_plan(args.plan), args.duration_s)
    except (OSError, PlanError) as e:
        print("bad plan: %s" % e, file=sys.stderr)
        return 2
    try:
        with ShipControlClient(args.server, token=args.token, tls_ca_file=args.tls_ca,
                               timeout_s=args.timeout_s) as client:
            summary = fly(client, request, state, duration, disturbance)
    except (grpc.RpcError, ConnectionError) as e:
        print("ERROR " + failure_text(e), file=sys.stderr)
        return 1
    print_summary(summary)
    failures = failed_checks(summary, checks)
    for failure in failures:
        print("CHECK FAILED: %s" % failure, file=sys.stderr)
    return 3 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

#!/usr/bin/env python3
"""Steps a simulated ship through the paper's scenario on a ship_server.

Creates a session with the paper's path (section 4: 1200 m straight at 4 m/s,
a full circle of radius 200 m in 325 s, 1000 m straight at 4 m/s), starting
10 m off the path at rest, then runs a plant of its own (RK4 of the 3-DOF
model, paper Table 1, the paper's disturbance d1, d2) in closed loop over a
Control stream, and prints the position and heading errors. The plant is
shipctl.plant.Ship with the session's effective ship parameters.

    python3 client/python/examples/paper_plant.py --server=HOST:PORT

with the shipctl package installed (client/python/README.md).

Exit codes: 0 ok, 1 RPC error, 2 bad arguments, 3 a --check_* limit exceeded.
"""

import argparse
import math
import sys

import grpc
import numpy as np
from google.protobuf import text_format

from shipctl import ShipControlClient, failure_text, pb
from shipctl.plant import Ship, paper_disturbance, segment_reference_pose, wrap

LINE_SPEED = 4.0
CIRCLE_RADIUS = 200.0
CIRCLE_SPEED = 2.0 * math.pi * CIRCLE_RADIUS / 325.0


def paper_path():
    path = pb.PathSpec(start=pb.Pose(x_m=0.0, y_m=0.0, psi_rad=0.0), start_time_s=0.0)
    path.segments.add().line.CopyFrom(pb.LineSegment(length_m=1200.0, speed_mps=LINE_SPEED))
    path.segments.add().arc.CopyFrom(
        pb.ArcSegment(radius_m=CIRCLE_RADIUS, turn_angle_rad=2.0 * math.pi,
                      speed_mps=CIRCLE_SPEED))
    path.segments.add().line.CopyFrom(pb.LineSegment(length_m=1000.0, speed_mps=LINE_SPEED))
    return path


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--server", required=True, help="ship_server HOST:PORT")
    parser.add_argument("--duration_s", type=float, default=60.0)
    parser.add_argument("--sample_time_s", type=float, default=0.5,
                        help="Ta, unless --controller_config sets it")
    parser.add_argument("--observer", choices=["default", "direct", "ekf"], default="default",
                        help="observer kind (default: the server's default)")
    parser.add_argument("--controller_config", default=None,
                        help="a shipctl.v1.ControllerConfig textproto file to start from")
    parser.add_argument("--token", default=None)
    parser.add_argument("--tls_ca", default=None, help="PEM root certificates (TLS)")
    parser.add_argument("--tls_cert", default=None, help="mTLS: PEM client certificate")
    parser.add_argument("--tls_key", default=None, help="mTLS: PEM client private key")
    parser.add_argument("--tls_server_name", default=None,
                        help="name expected in the server's certificate")
    parser.add_argument("--timeout_s", type=float, default=10.0, help="per-call deadline")
    parser.add_argument("--check_final_position_m", type=float, default=None,
                        help="exit 3 if the final position error exceeds this")
    parser.add_argument("--check_final_heading_deg", type=float, default=None,
                        help="exit 3 if the final heading error exceeds this")
    args = parser.parse_args(argv)  # exits 2 on bad arguments
    if not (args.duration_s > 0 and args.sample_time_s > 0 and args.timeout_s > 0):
        parser.error("--duration_s, --sample_time_s and --timeout_s must be > 0")
    return args


def controller_config(args):
    """The ControllerConfig the session is created with; raises on a bad file."""
    config = pb.ControllerConfig()
    if args.controller_config:
        with open(args.controller_config) as f:
            text_format.Parse(f.read(), config)
    if not config.sample_time_s:
        config.sample_time_s = args.sample_time_s
    if args.observer != "default":
        config.observer = {"direct": pb.OBSERVER_KIND_DIRECT, "ekf": pb.OBSERVER_KIND_EKF}[
            args.observer]
    return config


def run(args, config):
    client = ShipControlClient(args.server, token=args.token, tls_ca_file=args.tls_ca,
                               timeout_s=args.timeout_s, tls_cert_file=args.tls_cert,
                               tls_key_file=args.tls_key, tls_server_name=args.tls_server_name)
    path = paper_path()
    request = pb.CreateSessionRequest(
        config=config,
        path=path,
        initial_pose=pb.Pose(x_m=0.0, y_m=10.0, psi_rad=0.0),
        start_time_s=0.0,
        label="example_paper_plant")
    created = client.create_session(request)
    config = created.effective_config
    ta = config.sample_time_s
    print("session_id: %s" % created.session_id)
    print("controller: kind=%s N=%d Nc=%d Ta=%g s linearization=%s solver=%s observer=%s" % (
        pb.ControllerKind.Name(config.kind), config.mpc.horizon, config.mpc.control_horizon, ta,
        pb.LinearizationMode.Name(config.mpc.linearization), pb.SolverKind.Name(config.mpc.solver),
        pb.ObserverKind.Name(config.observer)))

    ship = Ship(config.ship, disturbance=paper_disturbance, substeps=10)
    state = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])  # 10 m off the path, at rest
    steps = int(round(args.duration_s / ta))
    position_errors, heading_errors = [], []
    reference_mismatch = 0.0
    fallbacks = 0
    max_abs_input = np.zeros(2)

    def record(t):
        xr, yr, psir = segment_reference_pose(path, t)
        position_errors.append(math.hypot(state[0] - xr, state[1] - yr))
        heading_errors.append(wrap(state[2] - psir))
        return xr, yr, psir

    try:
        with client.open_stream() as stream:
            for k in range(steps):
                t = k * ta
                xr, yr, psir = record(t)
                reply = stream.step(pb.StepRequest(
                    session_id=created.session_id, seq=k + 1, t_s=t,
                    pose=pb.Pose(x_m=state[0], y_m=state[1], psi_rad=state[2])))
                if reply.HasField("reference"):
                    reference_mismatch = max(reference_mismatch, math.hypot(
                        reply.reference.x_m - xr, reply.reference.y_m - yr))
                fallbacks += reply.fallback
                tau = np.array([reply.applied.surge_n, reply.applied.yaw_nm])
                if not np.all(np.isfinite(tau)):
                    print("non-finite control at t=%g: %s" % (t, tau), file=sys.stderr)
                    return 1
                max_abs_input = np.maximum(max_abs_input, np.abs(tau))
                state = ship.step(state, tau, t, ta)
        record(steps * ta)
    finally:
        try:
            client.close(created.session_id)
        except grpc.RpcError:
            pass  # best effort; the server's idle timeout reaps it otherwise
        client.close_channel()

    pos = np.array(position_errors)
    head = np.degrees(np.array(heading_errors))
    print("steps: %d (%.1f s of the scenario, Ta %g s)" % (steps, steps * ta, ta))
    print("position_error_m: rms=%.3f final=%.3f max=%.3f" % (
        math.sqrt(np.mean(pos ** 2)), pos[-1], pos.max()))
    print("heading_error_deg: rms=%.3f final=%.3f max=%.3f" % (
        math.sqrt(np.mean(head ** 2)), abs(head[-1]), np.abs(head).max()))
    print("max_abs_input: surge_n=%.0f yaw_nm=%.0f fallbacks=%d" % (
        max_abs_input[0], max_abs_input[1], fallbacks))
    print("server_reference_mismatch_m: %.3g" % reference_mismatch)
    print("final_pose: x=%.2f y=%.2f psi_deg=%.2f u=%.3f" % (
        state[0], state[1], math.degrees(state[2]), state[3]))

    if not np.all(np.isfinite(pos)) or not np.all(np.isfinite(head)):
        print("CHECK FAILED: non-finite errors", file=sys.stderr)
        return 3
    if args.check_final_position_m is not None and pos[-1] > args.check_final_position_m:
        print("CHECK FAILED: final position error %.3f m > %g m" % (
            pos[-1], args.check_final_position_m), file=sys.stderr)
        return 3
    if args.check_final_heading_deg is not None and abs(head[-1]) > args.check_final_heading_deg:
        print("CHECK FAILED: final heading error %.3f deg > %g deg" % (
            abs(head[-1]), args.check_final_heading_deg), file=sys.stderr)
        return 3
    return 0


def main(argv):
    args = parse_args(argv)
    try:
        config = controller_config(args)
    except (OSError, text_format.ParseError) as e:
        print("bad --controller_config: %s" % e, file=sys.stderr)
        return 2
    try:
        return run(args, config)
    except (grpc.RpcError, ConnectionError) as e:
        print("ERROR " + failure_text(e), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""A ship_server for the tests, and the requests they send."""

import math
import os
import signal
import subprocess
import time

from shipctl import pb

SAMPLE_TIME_S = 0.5
# The auth_server fixture's tokens file: principal -> token (ops is an admin).
TOKENS = {"alice": "alice-token-0123456789", "bob": "bob-token-0123456789",
          "ops": "ops-token-0123456789"}


class ShipServer:
    """The built ship_server on 127.0.0.1: port 0 at the first start (--port_file tells the
    port), the same port on a restart. Stops with SIGTERM (the drain writes --state_dir)."""

    def __init__(self, binary, work_dir, *flags):
        self.binary = binary
        self.work_dir = work_dir
        self.flags = list(flags)
        self.port = 0
        self.process = None
        self.starts = 0
        os.makedirs(work_dir, exist_ok=True)

    @property
    def address(self):
        return "127.0.0.1:%d" % self.port

    def log(self):
        with open(os.path.join(self.work_dir, "server.log"), errors="replace") as f:
            return f.read()

    def start(self, timeout_s=20.0):
        port_file = os.path.join(self.work_dir, "port")
        if os.path.exists(port_file):
            os.remove(port_file)
        log = open(os.path.join(self.work_dir, "server.log"), "a")
        self.process = subprocess.Popen(
            [self.binary, "--listen=127.0.0.1:%d" % self.port, "--port_file=" + port_file] +
            self.flags, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        log.close()
        self.starts += 1
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError("ship_server exited with %d:\n%s" % (
                    self.process.returncode, self.log()))
            try:
                with open(port_file) as f:
                    text = f.read().strip()
            except FileNotFoundError:
                text = ""
            port = text.rsplit(":", 1)[-1]
            if port.isdigit():
                self.port = int(port)
                return self
            time.sleep(0.02)
        self.stop()
        raise RuntimeError("ship_server wrote no port file within %g s:\n%s" % (
            timeout_s, self.log()))

    def stop(self, sig=signal.SIGTERM):
        if self.process is None or self.process.poll() is not None:
            return
        self.process.send_signal(sig)
        try:
            self.process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()

    def restart(self):
        self.stop()
        return self.start()


def line_path(length_m=2000.0, speed_mps=4.0):
    path = pb.PathSpec(start=pb.Pose(x_m=0.0, y_m=0.0, psi_rad=0.0), start_time_s=0.0)
    path.segments.add().line.CopyFrom(pb.LineSegment(length_m=length_m, speed_mps=speed_mps))
    return path


def create_request(label="pytest", observer=pb.OBSERVER_KIND_DIRECT):
    """A session on a straight line at 4 m/s, the ship starting 10 m off it."""
    return pb.CreateSessionRequest(
        config=pb.ControllerConfig(sample_time_s=SAMPLE_TIME_S, observer=observer),
        path=line_path(), initial_pose=pb.Pose(x_m=0.0, y_m=10.0, psi_rad=0.0),
        start_time_s=0.0, label=label)


def step_request(session_id, seq):
    """Step ``seq`` (1, 2, ...) of a made-up smooth track converging on the line: the
    same request for the same seq, so that two sessions can be compared step by step."""
    t = (seq - 1) * SAMPLE_TIME_S
    return pb.StepRequest(session_id=session_id, seq=seq, t_s=t, pose=pb.Pose(
        x_m=3.8 * t, y_m=10.0 * math.exp(-t / 40.0), psi_rad=0.02 * math.sin(t / 5.0)))


def without_timing(reply):
    """The reply with the fields that may differ between equal computations cleared."""
    copy = type(reply)()
    copy.CopyFrom(reply)
    copy.ClearField("compute_time_us")
    copy.ClearField("session_id")
    return copy

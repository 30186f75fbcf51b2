#!/usr/bin/python3
"""A partitioned stale replica: its late write is fenced, and the session goes on exactly.

Deterministic, with direct calls (the Python stubs, no retries) on a session of its own, while
the paper scenario runs through haproxy on another session:
  1. session S is created on r1 and stepped there (seq 0..K-1): r1 holds it;
  2. r1 is stopped (SIGSTOP); Step K is sent to r1 and sits in r1's socket;
  3. the same Step K is sent to r2, which takes S over from the store (epoch + 1) and answers;
  4. r1 continues (SIGCONT): it computes Step K on its stale copy, the store refuses the write
     (r1's shipctl_store_fenced_writes_total + 1) and r1 answers UNAVAILABLE, not a reply;
  5. S goes on through haproxy (seq K+1..): every reply, and r2's reply to K, must equal those of
     a reference session created alike on r3 and stepped without disturbance (1e-9 relative;
     compute_time_us left out).
The ship_sim report must equal an undisturbed run's and no step may take longer than 1 s.
"""
import math
import signal
import sys
import time

import cluster as C

K = 20  # the step sent to the stopped replica
STEPS = 40
SAMPLE_TIME_S = 0.5


def load_stubs():
    # The shipctl package (client/python), installed: the test runs with its venv's python.
    import grpc  # python3-grpcio
    from shipctl.v1 import control_service_pb2, control_service_pb2_grpc, types_pb2
    return grpc, control_service_pb2, control_service_pb2_grpc, types_pb2


def same(a, b, path="reply"):
    """Differences between two messages: numbers to 1e-9 relative; compute_time_us skipped."""
    diffs = []
    fa = {f.name: v for f, v in a.ListFields()}
    fb = {f.name: v for f, v in b.ListFields()}
    for name in sorted(set(fa) | set(fb)):
        if name in ("compute_time_us", "session_id"):
            continue
        x, y = fa.get(name), fb.get(name)
        if x is None or y is None:
            diffs.append("%s.%s: %r vs %r" % (path, name, x, y))
        elif hasattr(x, "ListFields"):
            diffs += same(x, y, path + "." + name)
        elif isinstance(x, float):
            if x != y and abs(x - y) > 1e-9 * max(abs(x), abs(y)):
                diffs.append("%s.%s: %r vs %r" % (path, name, x, y))
        elif hasattr(x, "__len__") and not isinstance(x, (str, bytes)):
            if len(x) != len(y):
                diffs.append("%s.%s: %d vs %d entries" % (path, name, len(x), len(y)))
            for i, (u, v) in enumerate(zip(x, y)):
                diffs += same(u, v, "%s.%s[%d]" % (path, name, i)) if hasattr(u, "ListFields") \
                    else ([] if u == v else ["%s.%s[%d]: %r vs %r" % (path, name, i, u, v)])
        elif x != y:
            diffs.append("%s.%s: %r vs %r" % (path, name, x, y))
    return diffs


def scenario(tools, args):
    grpc, pb, rpc, types = load_stubs()

    def request(sid, seq):
        t = seq * SAMPLE_TIME_S
        # A made-up but smooth track near the path's start (the controller has no plant here).
        pose = types.Pose(x_m=3.8 * t, y_m=10 * math.exp(-t / 40), psi_rad=0.02 * math.sin(t / 5))
        return pb.StepRequest(session_id=sid, seq=seq, t_s=t, pose=pose)

    with C.Cluster(tools, replicas=3) as c:
        baseline = c.baseline()
        sim = c.start_sim("run")
        r1, r2, r3 = c.replicas[:3]
        stubs = {}

        def stub(addr):
            if addr not in stubs:
                stubs[addr] = rpc.ShipControlStub(grpc.insecure_channel(addr))
            return stubs[addr]

        def step(addr, sid, seq, timeout_s=5):
            return stub(addr).Step(request(sid, seq), timeout=timeout_s,
                                   metadata=[("x-shipctl-session", sid)])

        c.wait_sim_time(sim, 100)
        ref = c.create_session(r3.addr)
        sid = c.create_session(r1.addr)
        C.log("session %s on r1, reference %s on r3" % (sid, ref))
        expected = [step(r3.addr, ref, seq) for seq in range(STEPS)]
        got = {}
        for seq in range(K):
            got[seq] = step(r1.addr, sid, seq)
        before = c.store_record(sid)
        C.log("after %d steps on r1 the store has %s" % (K, before))
        fenced_before = r1.metric("shipctl_store_fenced_writes_total")
        takeovers_before = r2.metric("shipctl_store_takeovers_total")
        r1_takeovers_before = r1.metric("shipctl_store_takeovers_total")
        r1_steps_before = r1.metric("shipctl_steps_total")

        r1.proc.signal(signal.SIGSTOP)
        try:
            # kill() returns before every thread has stopped: a request sent meanwhile could
            # be read and answered first, and the test would prove nothing.
            r1.proc.wait_stopped()
            late = stub(r1.addr).Step.future(request(sid, K), timeout=20,
                                             metadata=[("x-shipctl-session", sid)])
            time.sleep(0.2)  # the request is in r1's socket
            got[K] = step(r2.addr, sid, K)
            taken = c.store_record(sid)
            C.log("r2 answered step %d; the store has %s" % (K, taken))
            C.check(taken["epoch"] == before["epoch"] + 1 and taken["holder"] == "r2"
                    and taken["last_seq"] == K,
                    "r2 did not take the session over: %s before, %s after" % (before, taken))
            states = r1.proc.thread_states()
            C.check(r1.proc.stopped(states),
                    "r1 ran while it should have been stopped: thread states %s"
                    % sorted(states.items()))
        finally:
            r1.proc.signal(signal.SIGCONT)
        try:
            reply = late.result()
            # What r1 did, so that a failure says which of its paths answered: a fenced
            # write (+1) with a takeover (+1) means it took the session back and replayed.
            raise C.Failure(
                "the stale replica r1 answered step %d (r1: fenced writes +%g, takeovers +%g, "
                "steps +%g; the store has %s): %s"
                % (K, r1.metric("shipctl_store_fenced_writes_total") - fenced_before,
                   r1.metric("shipctl_store_takeovers_total") - r1_takeovers_before,
                   r1.metric("shipctl_steps_total") - r1_steps_before, c.store_record(sid),
                   reply))
        except grpc.RpcError as e:
            C.log("r1's late step %d: %s: %s" % (K, e.code().name, e.details()))
            C.check(e.code() == grpc.StatusCode.UNAVAILABLE,
                    "r1's late step ended %s, not UNAVAILABLE" % e.code().name)
        fenced = r1.metric("shipctl_store_fenced_writes_total") - fenced_before
        C.check(fenced == 1, "r1's shipctl_store_fenced_writes_total rose by %g, not 1" % fenced)
        C.check(r2.metric("shipctl_store_takeovers_total") - takeovers_before == 1,
                "r2's shipctl_store_takeovers_total did not rise by 1")
        after = c.store_record(sid)
        C.check(after["epoch"] == taken["epoch"] and after["last_seq"] == K,
                "r1's late write changed the store: %s, then %s" % (taken, after))

        for seq in range(K + 1, STEPS):
            got[seq] = step(c.address, sid, seq)
        diffs = []
        for seq in range(STEPS):
            diffs += same(got[seq], expected[seq], "step %d" % seq)
        for d in diffs[:20]:
            print("DIFF", d)
        C.check(not diffs, "%d differences from the undisturbed reference session" % len(diffs))
        C.log("%d replies equal the reference session's; the store has %s"
              % (STEPS, c.store_record(sid)))

        c.finish_sim(sim)
        C.compare_with_baseline(tools, sim.report, baseline)


if __name__ == "__main__":
    sys.exit(C.main(scenario, __doc__.splitlines()[0]))

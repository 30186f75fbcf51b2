#!/usr/bin/python3
"""redis-server restarts during a run: the run completes, and no acknowledged step is lost.

Three replicas, Redis with AOF (appendfsync always). At simulated t = 200 s Redis gets SIGTERM
and is started again on the same port and directory while the run goes on (the steps meanwhile
fail with UNAVAILABLE and are retried). At t = 500 s ship_sim is stopped (SIGSTOP) between two
steps: the session's last_seq in Redis then is what was acknowledged; Redis is killed (kill -9:
with appendfsync always even a crash keeps every acknowledged write) and started again, and must
give back the same last_seq and epoch (what the AOF kept), ship_sim continues (SIGCONT),
and at t = 600 s the replica holding the session is killed (kill -9), so that the rest of the run
continues from the state the restarted Redis kept. The report must equal an undisturbed run's
and no step may take longer than 1 s. At last, with the replicas idle, Redis is restarted once
more and a CloseSession (a call no client retries) on each replica must succeed.
"""
import signal
import sys
import time

import cluster as C

SAMPLE_TIME_S = 0.5  # the paper scenario's controller.sample_time_s


def scenario(tools, args):
    with C.Cluster(tools, replicas=3) as c:
        baseline = c.baseline()
        sim = c.start_sim("run")
        c.wait_sim_time(sim, 10)
        sessions = c.store_sessions()
        C.check(len(sessions) == 1, "expected the run's session in the store, found %s" % sessions)
        sid = sessions[0]

        t = c.wait_sim_time(sim, 200)
        C.log("t = %.1f s: restarting redis-server under the run" % t)
        c.restart_redis()

        t = c.wait_sim_time(sim, 500)
        sim.signal(signal.SIGSTOP)
        sim.wait_stopped()
        time.sleep(0.3)  # a step in flight is answered meanwhile
        acked = C.sim_time(sim.csv) / SAMPLE_TIME_S  # a lower bound: the CSV is buffered
        before = c.store_record(sid)
        C.log("ship_sim stopped at t = %.1f s; the store has %s" % (t, before))
        C.check(before["last_seq"] >= acked, "the store's last_seq %d is behind the CSV's %d"
                % (before["last_seq"], acked))
        c.restart_redis(signal.SIGKILL)
        after = c.store_record(sid)
        C.log("after the restart the store has", after)
        C.check(after["last_seq"] == before["last_seq"] and after["epoch"] == before["epoch"],
                "the restart lost acknowledged state: %s before, %s after" % (before, after))
        sim.signal(signal.SIGCONT)

        c.wait_sim_time(sim, 600)
        c.owner().kill()
        c.finish_sim(sim)
        C.compare_with_baseline(tools, sim.report, baseline)

        # Calls that no client retries (CloseSession here) must not fail for a restart that
        # happened while the replicas were idle: the store's pooled connections to the old
        # redis-server are dead, and a replica must notice that without failing the call.
        ids = {r.name: c.create_session(r.addr) for r in c.running()}
        c.restart_redis()
        failed = []
        for r in c.running():
            rc, _, err = c.ship_client(r.addr, "close", "--session=" + ids[r.name])
            if rc != 0:
                failed.append("%s: %s" % (r.name, err.strip()))
        C.check(not failed, "CloseSession after a restart of redis-server failed on "
                + "; ".join(failed))
        C.log("CloseSession after an idle restart of redis-server: OK on every replica")
        C.log("store round trips in error, by replica:", c.store_errors())


if __name__ == "__main__":
    sys.exit(C.main(scenario, __doc__.splitlines()[0]))

#!/usr/bin/python3
"""Scale out to four replicas and in to two during a run, through haproxy's runtime API.

Three replicas at the start. At simulated t = 150 s a fourth (r4) is started and put into the
backend through the stats socket (set server addr / check-port / state ready: no reload), and the
streams on the replica holding the session are shut down (what moves sessions to a new replica:
a Control stream is routed once, when it opens), so the session goes wherever the hash now puts
it. At t = 400 s the cluster shrinks to two: the replica holding the session and r4 (or r4 and r1
when r4 holds it) are set to maintenance and stopped (SIGTERM). The report must equal an
undisturbed run's and no step may take longer than 1 s.
"""
import sys

import cluster as C


def scenario(tools, args):
    with C.Cluster(tools, replicas=3) as c:
        baseline = c.baseline()
        sim = c.start_sim("run")
        c.wait_sim_time(sim, 150)
        owner = c.owner()
        c.scale_out(4)
        C.check(c.server_states()["r4"].startswith("UP"), "r4 is not UP in haproxy")
        c.shutdown_streams(owner.index)
        C.log("streams on %s shut down; the session is now on %s" % (owner.name, c.owner().name))
        t = c.wait_sim_time(sim, 400)
        owner = c.owner()
        leaving = [owner.index, 4] if owner.index != 4 else [4, 1]
        C.log("t = %.1f s: the session is on %s; scaling in: %s" % (
            t, owner.name, ", ".join("r%d" % k for k in leaving)))
        for k in leaving:
            c.scale_in(k)
        states = c.server_states()
        C.check(sum(1 for s in states.values() if s.startswith("UP")) == 2,
                "expected two servers UP, haproxy says %s" % states)
        C.log("the session is now on %s" % c.owner().name)
        c.finish_sim(sim)
        C.compare_with_baseline(tools, sim.report, baseline)


if __name__ == "__main__":
    sys.exit(C.main(scenario, __doc__.splitlines()[0]))

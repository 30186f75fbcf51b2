#!/usr/bin/python3
"""kill -9 of each replica in turn during a run through haproxy, each restarted a while later.

The paper scenario runs through haproxy at 20x real time on three replicas sharing the Redis
session store. At simulated t = 100, 300 and 500 s the replicas r1, r2, r3 are killed (SIGKILL),
each started again 60 simulated seconds later on the same ports. Whichever held the session, the
next replica takes it over from the store: the report must equal an undisturbed run's (1e-9
relative, timing keys skipped) and no step may take longer than 1 s.
"""
import sys

import cluster as C


def scenario(tools, args):
    with C.Cluster(tools, replicas=3) as c:
        baseline = c.baseline()
        sim = c.start_sim("run")
        for i, replica in enumerate(c.replicas[:3]):
            at = 100 + 200 * i
            t = c.wait_sim_time(sim, at)
            owner = c.owner()
            C.log("t = %.1f s: the session is on %s" % (t, owner.name))
            replica.kill()
            c.wait_sim_time(sim, at + 60)
            replica.start()
            c.wait_servers_up([replica.name])
            C.log("%s restarted" % replica.name)
        c.finish_sim(sim)
        C.compare_with_baseline(tools, sim.report, baseline)
        takeovers = c.total("shipctl_store_takeovers_total")
        C.log("takeovers (since each replica's last start):", takeovers)


if __name__ == "__main__":
    sys.exit(C.main(scenario, __doc__.splitlines()[0]))

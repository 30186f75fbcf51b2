#!/usr/bin/python3
"""A rolling restart of the three replicas during a run through haproxy.

At simulated t = 100, 300 and 500 s one replica after the other (r1, r2, r3) gets SIGTERM; once
it has exited (status 0, drained) it is started again on the same ports and haproxy sees it UP
before the next one goes. The report must equal an undisturbed run's and no step may take longer
than 1 s.
"""
import sys

import cluster as C


def scenario(tools, args):
    with C.Cluster(tools, replicas=3) as c:
        baseline = c.baseline()
        sim = c.start_sim("run")
        for i, replica in enumerate(c.replicas[:3]):
            t = c.wait_sim_time(sim, 100 + 200 * i)
            C.log("t = %.1f s: the session is on %s; restarting %s"
                  % (t, c.owner().name, replica.name))
            replica.stop()
            replica.start()
            c.wait_servers_up([replica.name])
            C.log("%s restarted" % replica.name)
        c.finish_sim(sim)
        C.compare_with_baseline(tools, sim.report, baseline)


if __name__ == "__main__":
    sys.exit(C.main(scenario, __doc__.splitlines()[0]))

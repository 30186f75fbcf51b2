#!/usr/bin/python3
"""ship_load against three replicas behind haproxy, one memory-only server and one store server.

    bench/cluster_load.py --build_dir=build [--sessions=1000] [--rate_hz=10] [--duration_s=30]
    (scripts/cluster_load.sh runs it on build/)

Not a test (too heavy for CI): a measurement. Three set-ups, each with the same ship_load run
(--sessions x --rate_hz, --mode, --warmup_s):
  cluster  redis-server (AOF, appendfsync always), three ship_server replicas with
           --session_store, haproxy in front (tests/cluster/cluster.py); ship_load --server=haproxy
  memory   one ship_server, memory only; ship_load --server=it
  store    one ship_server with --session_store on its own redis-server; ship_load --server=it
For each it prints ship_load's errors and latency (p50/p99 from the scheduled time, and the round
trip from the send), and CPU per step: utime + stime of every ship_server (and of redis-server and
haproxy, apart) from /proc/<pid>/stat before and after the ship_load run, divided by the steps
ship_load made. --report_json writes all of it.
"""
import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests",
                                "cluster"))
import cluster as C  # noqa: E402

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def run_load(args, tools, target, name, procs, workdir):
    """ship_load on `target`; CPU of `procs` ({group: [Proc]}) over the run."""
    report = os.path.join(workdir, "load_%s.json" % name)
    argv = [tools.ship_load, "--server=" + target, "--sessions=%d" % args.sessions,
            "--rate_hz=%g" % args.rate_hz, "--duration_s=%g" % args.duration_s,
            "--warmup_s=%g" % args.warmup_s, "--mode=" + args.mode,
            "--channels=%d" % args.channels, "--report_json=" + report]
    before = {g: sum(p.cpu_ticks() for p in ps) for g, ps in procs.items()}
    C.log("%s: %s" % (name, " ".join(argv)))
    out = subprocess.run(argv, capture_output=True, text=True)
    after = {g: sum(p.cpu_ticks() for p in ps) for g, ps in procs.items()}
    print(out.stdout, end="")
    if out.returncode != 0:
        print(out.stderr[-3000:], end="")
    with open(report) as f:
        r = json.load(f)
    steps = r["run"]["steps_total"]
    cpu = {g: (after[g] - before[g]) * TICK_S for g in procs}
    result = {
        "setup": name, "exit": out.returncode, "steps_total": steps,
        "steps_per_s": r["steps_per_s"], "errors": r["errors"],
        "error_total": r["run"]["error_total"], "latency_us": r["latency_us"],
        "rtt_us": r["run"]["rtt_us"],
        "cpu_s": cpu,
        "cpu_us_per_step": {g: (1e6 * s / steps if steps else None) for g, s in cpu.items()},
    }
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build_dir", default="build")
    parser.add_argument("--sessions", type=int, default=1000)
    parser.add_argument("--rate_hz", type=float, default=10)
    parser.add_argument("--duration_s", type=float, default=30)
    parser.add_argument("--warmup_s", type=float, default=5)
    parser.add_argument("--mode", default="stream", choices=["stream", "unary"])
    parser.add_argument("--channels", type=int, default=16,
                        help="ship_load's TCP connections (haproxy allows 100 streams on each)")
    parser.add_argument("--setups", default="cluster,memory,store")
    parser.add_argument("--server_flags", default="",
                        help="extra ship_server flags, space-separated (e.g. --threads=8)")
    parser.add_argument("--report_json")
    args = parser.parse_args()
    b = args.build_dir
    tools = C.Tools(os.path.join(b, "server", "ship_server"), os.path.join(b, "sim", "ship_sim"),
                    ship_load=os.path.join(b, "bench", "ship_load"))
    missing = tools.missing_engines()
    if missing:
        print("cluster_load: %s not installed" % " and ".join(missing))
        return 1
    # Sessions live as long as the run; the default cap is 1000 a server.
    flags = ["--max_sessions=%d" % max(1000, 2 * args.sessions)] + args.server_flags.split()
    results = []
    for setup in args.setups.split(","):
        if setup == "cluster":
            with C.Cluster(tools, replicas=3, server_flags=flags) as c:
                procs = {"ship_server": [r.proc for r in c.running()],
                         "redis-server": [c.redis.proc], "haproxy": [c.haproxy]}
                results.append(run_load(args, tools, c.address, setup, procs, c.dir))
        elif setup in ("memory", "store"):
            with C.Cluster(tools, replicas=1, store=(setup == "store"), server_flags=flags) as c:
                r1 = c.replicas[0]
                procs = {"ship_server": [r1.proc]}
                if setup == "store":
                    procs["redis-server"] = [c.redis.proc]
                results.append(run_load(args, tools, r1.addr, setup, procs, c.dir))
        else:
            parser.error("unknown setup " + setup)
    print()
    print("%-8s %9s %7s %10s %10s %10s %10s  %s" % (
        "setup", "steps/s", "errors", "lat p50", "lat p99", "rtt p50", "rtt p99",
        "CPU us/step"))
    for r in results:
        cpu = ", ".join("%s %.1f" % (g, v) for g, v in r["cpu_us_per_step"].items()
                        if v is not None)
        print("%-8s %9.1f %7d %10.1f %10.1f %10.1f %10.1f  %s" % (
            r["setup"], r["steps_per_s"], r["error_total"], r["latency_us"]["p50"],
            r["latency_us"]["p99"], r["rtt_us"]["p50"], r["rtt_us"]["p99"], cpu))
        if r["errors"]:
            print("         errors:", r["errors"])
    if args.report_json:
        with open(args.report_json, "w") as f:
            json.dump({"args": vars(args), "results": results}, f, indent=1)
    return 0 if all(r["exit"] == 0 for r in results) else 1


if __name__ == "__main__":
    start = time.monotonic()
    rc = main()
    print("cluster_load: %.0f s" % (time.monotonic() - start))
    sys.exit(rc)

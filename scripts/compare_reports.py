#!/usr/bin/python3
"""Compares ship_sim reports (--report_json files).

Usage: scripts/compare_reports.py [--skip KEY]... BEFORE AFTER

BEFORE and AFTER are two report files, or two directories whose *.json reports are matched
by name. Both must have the same keys; every number must agree to 1e-9 relative and every
other value exactly. The timing entries (step_time_us*, wall_time_s, rtt_us*) are skipped,
and any key given with --skip (at any depth). Exit status 0 when they agree, 1 otherwise.
This is the check that a change meant to leave behaviour alone (a refactoring) did, and
that the remote and in-process paths give the same numbers.
"""
import argparse
import glob
import json
import os
import sys

TOLERANCE = 1e-9
TIMING = ("step_time_us", "wall_time_s", "rtt_us")


class Comparison:
    def __init__(self, skip):
        self.skip = set(skip)
        self.differences = 0
        self.values = 0
        self.worst = 0.0

    def skipped(self, key):
        return key in self.skip or key.startswith(TIMING)

    def differ(self, path, x, y):
        self.differences += 1
        print("DIFF", path, x, y)

    def walk(self, x, y, path):
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                if self.skipped(k):
                    continue
                if k not in x or k not in y:
                    self.differ(path + "." + k, x.get(k, "<missing>"), y.get(k, "<missing>"))
                else:
                    self.walk(x[k], y[k], path + "." + k)
            return
        self.values += 1
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (x, y))
        if numbers:
            r = 0.0 if x == y else abs(x - y) / max(abs(x), 1e-300)
            self.worst = max(self.worst, r)
            if r > TOLERANCE:
                self.differ(path, x, y)
        elif x != y:
            self.differ(path, x, y)


def pairs(a, b):
    if os.path.isdir(a) and os.path.isdir(b):
        for f in sorted(glob.glob(os.path.join(a, "*.json"))):
            yield f, os.path.join(b, os.path.basename(f))
    else:
        yield a, b


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip", action="append", default=[], help="a key to leave out")
    parser.add_argument("before")
    parser.add_argument("after")
    args = parser.parse_args()
    comparison = Comparison(args.skip)
    reports = 0
    for x, y in pairs(args.before, args.after):
        reports += 1
        if not os.path.exists(y):
            comparison.differ(os.path.basename(x), "report", "<missing>")
            continue
        with open(x) as fx, open(y) as fy:
            comparison.walk(json.load(fx), json.load(fy), os.path.basename(x))
    print(f"{reports} reports, {comparison.differences} differences beyond {TOLERANCE:g} "
          f"relative, worst relative difference {comparison.worst:.3g}")
    return 1 if comparison.differences or reports == 0 else 0


if __name__ == "__main__":
    sys.exit(main())

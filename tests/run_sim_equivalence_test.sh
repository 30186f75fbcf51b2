#!/usr/bin/env bash
# ship_sim --in_process and ship_sim --server (through a real ship_server on
# a free loopback port) must give identical metrics on a scenario: the gRPC
# path must not change a number. Timing fields are excluded.
#   run_sim_equivalence_test.sh SHIP_SERVER SHIP_SIM SCENARIO
set -euo pipefail
server_bin=$1 sim_bin=$2 scenario=$3
work=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT
"$server_bin" --listen=127.0.0.1:0 --port_file="$work/port" 2>"$work/server.log" &
pid=$!
for _ in $(seq 100); do [[ -s "$work/port" ]] && break; sleep 0.1; done
[[ -s "$work/port" ]] || { echo "server did not start"; cat "$work/server.log"; exit 1; }
"$sim_bin" --scenario="$scenario" --server="$(cat "$work/port")" --report_json="$work/remote.json" --quiet
"$sim_bin" --scenario="$scenario" --in_process --report_json="$work/local.json" --quiet
/usr/bin/python3 - "$work/remote.json" "$work/local.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
skip = {"remote", "wall_time_s", "step_time_us", "step_time_us_all", "rtt_us", "rtt_us_all"}
def flat(d, p=""):
    for k, v in d.items():
        if k in skip:
            continue
        if isinstance(v, dict):
            yield from flat(v, p + k + ".")
        else:
            yield p + k, v
fa, fb = dict(flat(a)), dict(flat(b))
assert fa.keys() == fb.keys(), (fa.keys() ^ fb.keys())
bad = [k for k, v in fa.items()
       if isinstance(v, (int, float)) and not isinstance(v, bool)
       and abs(v - fb[k]) > 1e-9 * max(1.0, abs(v))]
assert "rtt_us" in a and "rtt_us" not in b
print("compared %d values, %d differ" % (len(fa), len(bad)))
sys.exit(1 if bad else 0)
PY

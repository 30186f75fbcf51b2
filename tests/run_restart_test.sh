#!/usr/bin/env bash
# A ship_server restart in the middle of the paper scenario driven by
# `ship_sim --server --realtime_factor=100`:
#   graceful  SIGTERM at t ~ 400 s, then a new ship_server on the same port and
#             --state_dir: the report must equal an uninterrupted run's to 1e-9
#             (every metric; timing keys excluded), i.e. the restart is bumpless.
#   kill      kill -9 at t ~ 400 s, then the same: the run must complete
#             (ship_sim reconnects to the same session, which resumes from its
#             last periodic snapshot) with a position RMS within 2x of the
#             uninterrupted run's.
# The moment is taken from the simulated time in ship_sim's --csv log (the
# last complete line), not from wall time, so a loaded machine only delays it.
# In kill mode the servers write snapshots every 0.1 s of wall time: at 100x
# real time the default 1 s would be 100 s of simulated time, more than a
# session accepts between two steps (max_step_gap_s, default 60 s), so the
# resumed session would refuse the client's next step. 0.1 s at 100x loses
# what the default loses in a 10x slower run.
#   run_restart_test.sh SHIP_SERVER SHIP_SIM SCENARIO graceful|kill
set -euo pipefail
server_bin=$1 sim_bin=$2 scenario=$3 mode=$4
restart_at_s=${RESTART_AT_S:-400}
case "$mode" in graceful | kill) ;; *)
  echo "mode must be graceful or kill" >&2
  exit 2
  ;;
esac

work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT

fail() {
  echo "FAIL: $*"
  for f in "$work"/*.log; do
    [[ -f $f ]] && { echo "--- $f"; tail -n 20 "$f"; }
  done
  exit 1
}

# start_server NAME LISTEN [FLAGS...], stop_server PID.
source "$(dirname "$0")/testing/server.sh"

# Simulated time of the last complete line of a ship_sim CSV (0 if none).
sim_time() {
  [[ -s $1 ]] || { echo 0; return; }
  tail -c 4096 "$1" | awk -F, 'NF >= 2 && $1 ~ /^[0-9.]+$/ {t = $1} END {print t + 0}'
}

# 1. The uninterrupted run (its own server, not paced: pacing changes no number).
start_server base 127.0.0.1:0
"$sim_bin" --scenario="$scenario" --server="$server_addr" --report_json="$work/base.json" \
  --quiet 2>>"$work/sim_base.log" || fail "uninterrupted ship_sim failed"
stop_server "$server_pid"

# 2. The same run, paced, with a restart in the middle.
state="$work/state"
persist=(--state_dir="$state")
[[ $mode == kill ]] && persist+=(--snapshot_interval_s="${KILL_SNAPSHOT_INTERVAL_S:-0.1}")
start_server first 127.0.0.1:0 "${persist[@]}"
first_pid=$server_pid
addr=$server_addr
"$sim_bin" --scenario="$scenario" --server="$addr" --realtime_factor=100 --reconnect_s=120 \
  --csv="$work/run.csv" --report_json="$work/run.json" --quiet 2>>"$work/sim.log" &
sim_pid=$!
pids+=("$sim_pid")
for _ in $(seq 6000); do
  t=$(sim_time "$work/run.csv")
  awk -v t="$t" -v at="$restart_at_s" 'BEGIN {exit !(t >= at)}' && break
  kill -0 "$sim_pid" 2>/dev/null || fail "ship_sim ended before t = $restart_at_s s"
  sleep 0.02
done
t=$(sim_time "$work/run.csv")
awk -v t="$t" -v at="$restart_at_s" 'BEGIN {exit !(t >= at)}' || fail "ship_sim never reached t = $restart_at_s s"
kill -0 "$sim_pid" 2>/dev/null || fail "ship_sim finished before the restart"
echo "restart ($mode) at simulated t = $t s"
if [[ $mode == graceful ]]; then
  stop_server "$first_pid"
else
  kill -KILL "$first_pid"
  wait "$first_pid" 2>/dev/null || true
fi
ls "$state"/*.snapshot >/dev/null 2>&1 || fail "no snapshot in the state directory"
start_server second "$addr" "${persist[@]}"
grep -q '"msg":"sessions restored".*"restored":1,' "$work/second.log" || fail "the session was not restored"
wait "$sim_pid" || fail "ship_sim did not complete across the restart (status $?)"
stop_server "$server_pid"

/usr/bin/python3 - "$work/run.json" "$work/base.json" "$mode" <<'PY'
import json, sys
run, base = (json.load(open(p)) for p in sys.argv[1:3])
mode = sys.argv[3]
if mode == "kill":
    r, b = run["position_rms_m"], base["position_rms_m"]
    print("position_rms_m: %.6g after kill -9, %.6g uninterrupted (ratio %.3f)" % (r, b, r / b))
    assert run["steps"] == base["steps"], (run["steps"], base["steps"])
    sys.exit(0 if r <= 2 * b else 1)
skip = {"wall_time_s", "step_time_us", "step_time_us_all", "rtt_us", "rtt_us_all"}
def flat(d, p=""):
    for k, v in d.items():
        if k in skip:
            continue
        if isinstance(v, dict):
            yield from flat(v, p + k + ".")
        else:
            yield p + k, v
fa, fb = dict(flat(run)), dict(flat(base))
assert fa.keys() == fb.keys(), (fa.keys() ^ fb.keys())
bad = [k for k, v in fa.items()
       if isinstance(v, (int, float)) and not isinstance(v, bool)
       and abs(v - fb[k]) > 1e-9 * max(1.0, abs(v))]
bad += [k for k, v in fa.items() if not isinstance(v, (int, float)) and v != fb[k]]
for k in bad:
    print("differs: %s: %r vs %r" % (k, fa[k], fb[k]))
print("compared %d values, %d differ" % (len(fa), len(bad)))
sys.exit(1 if bad else 0)
PY

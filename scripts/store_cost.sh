#!/usr/bin/env bash
# What the shared session store costs per step: ship_load against one
# ship_server without and with --session_store (a local redis-server, AOF with
# appendfsync always, as deploy/ runs it), interleaved, ROUNDS rounds each.
# Prints, per run, steps/s, errors, the step latency p50/p99, the server's CPU
# per step and (with the store) redis-server's CPU per step.
#
#   scripts/store_cost.sh [BUILD_DIR] [SESSIONS] [RATE_HZ] [DURATION_S] [ROUNDS]
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$here/build}"
sessions="${2:-1000}"
rate="${3:-10}"
duration="${4:-20}"
rounds="${5:-2}"
py=/usr/bin/python3
command -v redis-server >/dev/null || { echo "store_cost: redis-server is not installed" >&2; exit 2; }

work="$(mktemp -d)"
port="$($py -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')"
redis-server --port "$port" --bind 127.0.0.1 --dir "$work" --save '' --appendonly yes \
  --appendfsync always --daemonize no --logfile "$work/redis.log" &
redis_pid=$!
trap 'kill $redis_pid 2>/dev/null || true; wait $redis_pid 2>/dev/null || true; rm -rf "$work"' EXIT
for _ in $(seq 50); do redis-cli -p "$port" ping >/dev/null 2>&1 && break; sleep 0.1; done

cpu_of() {  # utime+stime of a pid, seconds
  $py -c "import os,sys; f=open('/proc/%s/stat'%sys.argv[1]).read().rsplit(')',1)[1].split(); print((int(f[11])+int(f[12]))/os.sysconf('SC_CLK_TCK'))" "$1"
}

run() {  # name, extra server args
  local name="$1" args="$2" r0 r1
  r0="$(cpu_of $redis_pid)"
  "$build/bench/ship_load" --spawn_server="$build/server/ship_server" \
    --spawn_server_args="$args" --sessions="$sessions" --rate_hz="$rate" \
    --duration_s="$duration" --warmup_s=3 --mode=stream --report_json="$work/$name.json" >/dev/null
  r1="$(cpu_of $redis_pid)"
  $py - "$work/$name.json" "$name" "$r0" "$r1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); name = sys.argv[2]
errs = r.get("errors", {}); nerr = sum(errs.values()) if isinstance(errs, dict) else int(errs)
run = r["run"]; steps = run["steps_total"]; redis_cpu = float(sys.argv[4]) - float(sys.argv[3])
lat = r.get("latency_us") or r.get("rtt_us") or {}
print("%-10s steps/s %8.0f  errors %d  p50 %7.0f us  p99 %7.0f us  server %6.1f us/step  redis %6.1f us/step" % (
    name, r.get("steps_per_s", 0), nerr, lat.get("p50", float("nan")),
    lat.get("p99", float("nan")), run.get("server_cpu_us_per_step") or float("nan"),
    1e6 * redis_cpu / steps if steps else float("nan")))
PY
}

for i in $(seq "$rounds"); do
  run "memory_$i" ""
  run "store_$i" "--session_store=redis://127.0.0.1:$port"
done

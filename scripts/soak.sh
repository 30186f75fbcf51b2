#!/usr/bin/env bash
# Soak test: 1,000 sessions stepped at 10 Hz over Control
# streams for 10 minutes against a Release ship_server, with zero errors and
# flat memory. Not part of the default test run.
#
#   scripts/soak.sh                       # the full run (about 11 minutes)
#   SOAK_DURATION_S=30 scripts/soak.sh    # a quick check
#
# Environment:
#   BUILD_DIR        build directory with ship_server and ship_load (default: build-bench
#                    if it has them, else build); should be a Release build
#   OUT_DIR          where the report goes (default out/soak)
#   SOAK_DURATION_S  stepping phase, s (default 600)
#   SOAK_WARMUP_S    initial part not measured, s (default: a tenth of the run, 5..60)
#   SOAK_SESSIONS    sessions (default 1000); SOAK_RATE_HZ steps/s each (default 10)
#   SOAK_PERSIST     1 (default): the server runs with --state_dir (snapshots every
#                    second, as deployed); 0: sessions in memory only
#   SOAK_MAX_RSS_GROWTH_PCT  allowed RSS growth from the end of the warm-up to the end
#                    (default 5)
#
# The server is started on 127.0.0.1 port 0 and stopped (SIGTERM) by its pid.
# Output: $OUT_DIR/soak.json (ship_load's report), soak_summary.json, server.log,
# load.log. Exit status 0 when there were no errors and RSS stayed flat.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
if [[ -n ${BUILD_DIR:-} ]]; then
  BUILD=$BUILD_DIR
elif [[ -x $ROOT/build-bench/server/ship_server && -x $ROOT/build-bench/bench/ship_load ]]; then
  BUILD=$ROOT/build-bench
else
  BUILD=$ROOT/build
fi
OUT=${OUT_DIR:-$ROOT/out/soak}
DURATION=${SOAK_DURATION_S:-600}
SESSIONS=${SOAK_SESSIONS:-1000}
RATE=${SOAK_RATE_HZ:-10}
PERSIST=${SOAK_PERSIST:-1}
MAX_GROWTH=${SOAK_MAX_RSS_GROWTH_PCT:-5}
WARMUP=${SOAK_WARMUP_S:-$(/usr/bin/python3 -c "print(min(60, max(5, $DURATION / 10)))")}
SERVER=$BUILD/server/ship_server
LOAD=$BUILD/bench/ship_load

for b in "$SERVER" "$LOAD"; do
  [[ -x $b ]] || { echo "soak: $b missing (build it: ninja -C $BUILD ship_server ship_load)" >&2; exit 1; }
done
build_type=$(sed -n 's/^CMAKE_BUILD_TYPE:STRING=//p' "$BUILD/CMakeCache.txt" 2>/dev/null || true)
[[ $build_type == Release ]] || echo "soak: warning: $BUILD is a '${build_type:-unknown}' build, not Release" >&2

mkdir -p "$OUT"
rm -rf "$OUT/state" "$OUT/port"
server_args=(--listen=127.0.0.1:0 --port_file="$OUT/port" --max_sessions=$((SESSIONS + 100))
  --max_streams=$((SESSIONS + 100)) --idle_timeout_s=0)
[[ $PERSIST == 1 ]] && server_args+=(--state_dir="$OUT/state")

"$SERVER" "${server_args[@]}" 2>"$OUT/server.log" &
server_pid=$!
trap 'kill -KILL "$server_pid" 2>/dev/null || true' EXIT
for _ in $(seq 300); do
  [[ -s $OUT/port ]] && break
  kill -0 "$server_pid" 2>/dev/null || { echo "soak: ship_server exited" >&2; cat "$OUT/server.log" >&2; exit 1; }
  sleep 0.1
done
[[ -s $OUT/port ]] || { echo "soak: ship_server did not start" >&2; exit 1; }
addr=$(cat "$OUT/port")

echo "soak: $SESSIONS sessions x $RATE Hz for $DURATION s (warm-up $WARMUP s), stream mode," \
  "server $SERVER (${build_type:-?}), state_dir $([[ $PERSIST == 1 ]] && echo on || echo off)"
load_status=0
"$LOAD" --server="$addr" --server_pid="$server_pid" --sessions="$SESSIONS" --rate_hz="$RATE" \
  --duration_s="$DURATION" --warmup_s="$WARMUP" --mode=stream \
  --report_json="$OUT/soak.json" >"$OUT/load.log" 2>&1 || load_status=$?

kill -TERM "$server_pid"
server_status=0
wait "$server_pid" || server_status=$?
trap - EXIT

[[ -s $OUT/soak.json ]] || { echo "soak: ship_load wrote no report (status $load_status)" >&2; cat "$OUT/load.log" >&2; exit 1; }

/usr/bin/python3 - "$OUT/soak.json" "$OUT/soak_summary.json" "$MAX_GROWTH" "$load_status" \
  "$server_status" "$PERSIST" <<'PY'
import json, sys
report, summary_path = json.load(open(sys.argv[1])), sys.argv[2]
max_growth, load_status, server_status = float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
persist = sys.argv[6] == "1"
run = report["run"]
rss = report.get("server_rss_kib") or {}
warm = run.get("rss_after_warmup_kib", -1)
end = rss.get("end", -1)
series = run.get("rss_series_kib_1hz", [])
# Least-squares slope of RSS over the measured part (after the warm-up), KiB/min.
tail = series[int(run["warmup_s"]):] if len(series) > int(run["warmup_s"]) + 2 else series
slope = 0.0
if len(tail) >= 3:
    n = len(tail)
    mx, my = (n - 1) / 2, sum(tail) / n
    sxx = sum((i - mx) ** 2 for i in range(n))
    slope = 60 * sum((i - mx) * (y - my) for i, y in enumerate(tail)) / sxx
growth = 100.0 * (end - warm) / warm if warm > 0 and end > 0 else float("nan")
errors = run.get("error_total", sum(report.get("errors", {}).values()))
ok = (errors == 0 and load_status == 0 and server_status == 0
      and run["sessions_created"] == run["sessions"] and growth == growth and growth <= max_growth)
summary = {
    "ok": ok, "sessions": run["sessions"], "sessions_created": run["sessions_created"],
    "rate_hz": run["rate_hz"], "duration_s": run["duration_s"], "warmup_s": run["warmup_s"],
    "state_dir": persist, "steps_measured": run["steps_measured"],
    "steps_per_s": report["steps_per_s"], "target_steps_per_s": run["target_steps_per_s"],
    "errors": report.get("errors", {}), "error_total": errors,
    "latency_us": report["latency_us"], "server_cpu_s": report.get("server_cpu_s"),
    "rss_kib": {"before_create": run.get("rss_before_create_kib"),
                "after_create": run.get("rss_after_create_kib"), "after_warmup": warm,
                "end": end, "max": rss.get("max"), "after_close": run.get("rss_after_close_kib")},
    "rss_growth_after_warmup_pct": growth, "rss_slope_kib_per_min": slope,
    "ship_load_status": load_status, "ship_server_status": server_status,
}
json.dump(summary, open(summary_path, "w"), indent=2)
lat = report["latency_us"]
print("  steps      %d measured, %.1f steps/s (target %.0f)" % (
    run["steps_measured"], report["steps_per_s"], run["target_steps_per_s"]))
print("  errors     %d %s" % (errors, json.dumps(report.get("errors", {}))))
print("  latency    p50 %.0f us  p99 %.0f us  p999 %.0f us  max %.0f us" % (
    lat["p50"], lat["p99"], lat["p999"], lat["max"]))
print("  server RSS before create %s KiB, after create %s, after warm-up %s, end %s (max %s)" % (
    run.get("rss_before_create_kib"), run.get("rss_after_create_kib"), warm, end, rss.get("max")))
print("  RSS flat?  %+.2f %% from warm-up to end (limit %g %%), slope %+.1f KiB/min" % (
    growth, max_growth, slope))
print("  exit       ship_load %d, ship_server %d" % (load_status, server_status))
print("soak: %s" % ("PASS" if ok else "FAIL"))
sys.exit(0 if ok else 1)
PY

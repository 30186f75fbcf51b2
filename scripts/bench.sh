#!/usr/bin/env bash
# Runs the benchmark set (docs/performance.md) and writes JSON, console logs and a
# summary (tables, ratios, fitted exponents) under out/bench/.
#
#   scripts/bench.sh [all|micro|load|sim|summary]
#
# Environment:
#   BUILD_DIR          build directory (default build-bench; configured Release and
#                      built here if the binaries are missing)
#   OUT_DIR            output directory (default out/bench)
#   BENCH_REPETITIONS  repetitions of the core micro-benchmarks (default 5; medians)
#   BENCH_MIN_TIME     --benchmark_min_time per run, s (default 0.5)
#   LOAD_DURATION_S    length of the 1,000-session run, s (default 60)
#   LONG_DURATION_S    > 0: also a flat-RSS run of this length, s (e.g. 600), of 1,000
#                      stream sessions at LONG_RATE_HZ each (default 1: 1,000 steps/s)
#   SHORT_DURATION_S   length of the other ship_load runs, s (default 10; sweeps 2x)
#
# Every server is started by ship_load (--spawn_server) or by this script on
# 127.0.0.1 port 0, and stopped by its pid at the end of its run.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build-bench}
OUT=${OUT_DIR:-$ROOT/out/bench}
REPS=${BENCH_REPETITIONS:-5}
MIN_TIME=${BENCH_MIN_TIME:-0.5}
LOAD_S=${LOAD_DURATION_S:-60}
LONG_S=${LONG_DURATION_S:-0}
LONG_RATE=${LONG_RATE_HZ:-1}
SHORT_S=${SHORT_DURATION_S:-10}
SWEEP_S=$((2 * SHORT_S))
SECTION=${1:-all}
PY=/usr/bin/python3
SCENARIO=$ROOT/sim/scenarios/paper.textproto

BENCH=$BUILD/bench/ship_bench
LOAD=$BUILD/bench/ship_load
SERVER=$BUILD/server/ship_server
SIM=$BUILD/sim/ship_sim

case "$SECTION" in all|micro|load|sim|summary) ;; *)
  echo "usage: $0 [all|micro|load|sim|summary]" >&2; exit 2 ;;
esac

mkdir -p "$OUT"

if [[ $SECTION != summary ]]; then
  # Bring the binaries up to date (a no-op when they are); configure first if needed.
  if [[ ! -f $BUILD/build.ninja ]]; then
    cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
  fi
  if ! ninja -C "$BUILD" -j2 ship_bench ship_load ship_server ship_sim >"$OUT/build.log" 2>&1; then
    echo "!! build failed (see $OUT/build.log)" >&2
    for b in "$BENCH" "$LOAD" "$SERVER" "$SIM"; do
      [[ -x $b ]] || { echo "!! $b missing" >&2; exit 1; }
    done
    echo "!! continuing with the existing binaries" >&2
  fi
fi

load_avg() { cut -d' ' -f1-3 /proc/loadavg; }

machine() {
  local model
  model=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')
  cat >"$OUT/machine.json" <<EOF
{"date": "$(date -u +%Y-%m-%dT%H:%M:%SZ)", "nproc": $(nproc), "cpu_model": "$model",
 "mhz": "$(grep -m1 'cpu MHz' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')",
 "kernel": "$(uname -r)", "mem_total_kib": $(awk '/MemTotal/ {print $2}' /proc/meminfo),
 "load_avg_start": "$(load_avg)",
 "git": "$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)$(git -C "$ROOT" diff --quiet 2>/dev/null || echo '+dirty')",
 "compiler": "$(c++ --version | head -1)", "build_type": "$(grep -m1 CMAKE_BUILD_TYPE:STRING "$BUILD/CMakeCache.txt" | cut -d= -f2)"}
EOF
  echo "== machine: $(nproc) x $model, load $(load_avg)"
}

micro() {
  echo "== ship_bench core set (${REPS} repetitions, medians), load $(load_avg)"
  "$BENCH" --benchmark_min_time="$MIN_TIME" --benchmark_repetitions="$REPS" \
    --benchmark_report_aggregates_only=true \
    --benchmark_filter='^BM_(ControllerStep(FullNc)?/(ltv|paper)/20|SessionStep/ltv/20|PredictionBuild/(ltv|paper)/20|QpSolve/.*|GaSolve/.*|EkfUpdate|DirectObserverUpdate|Step(Request|Reply)(Serialize|Parse)|SteadyClockNow|PacedSocketPingPong/.*)$' \
    --benchmark_out="$OUT/ship_bench_core.json" --benchmark_out_format=json \
    --benchmark_color=false | tee "$OUT/ship_bench_core.txt"
  echo "== ship_bench scaling in N (1 run each), load $(load_avg)"
  "$BENCH" --benchmark_min_time="$MIN_TIME" \
    --benchmark_filter='^BM_(ControllerStep|ControllerStepFullNc|PredictionBuild)/(ltv|paper)/[0-9]+$' \
    --benchmark_out="$OUT/ship_bench_scaling.json" --benchmark_out_format=json \
    --benchmark_color=false | tee "$OUT/ship_bench_scaling.txt"
}

# run NAME ship_load-flags...: one ship_load run against a server of its own.
run() {
  local name=$1
  shift
  echo "-- $name: $* (load $(load_avg))"
  if ! "$LOAD" --spawn_server="$SERVER" --spawn_server_args="--max_sessions=2000" \
      --scenario="$SCENARIO" --report_json="$OUT/load_$name.json" "$@" \
      >"$OUT/load_$name.txt" 2>"$OUT/load_$name.log"; then
    echo "   (ship_load exit $?: errors counted, see $OUT/load_$name.txt)"
  fi
  grep -E 'steps_per_s|latency_us|errors|server_cpu|server_rss' "$OUT/load_$name.txt" | sed 's/^/   /'
}

load() {
  echo "== ship_load"
  # The summary reads every load_*.json: none may be left from an earlier run.
  rm -f "$OUT"/load_*.json "$OUT"/load_*.txt "$OUT"/load_*.log
  local short=(--duration_s="$SHORT_S" --warmup_s=1)
  local sweep=(--duration_s="$SWEEP_S" --warmup_s=2)
  # One session: one client thread (a second, idle, CompletionQueue thread
  # takes part in gRPC's polling and adds a cross-thread hand-off per reply).
  run rtt_stream_r0 --sessions=1 --rate_hz=0 "${short[@]}" --mode=stream --threads=1
  run rtt_unary_r0 --sessions=1 --rate_hz=0 "${short[@]}" --mode=unary --threads=1
  run rtt_stream_100hz --sessions=1 --rate_hz=100 "${short[@]}" --mode=stream --threads=1
  run rtt_unary_100hz --sessions=1 --rate_hz=100 "${short[@]}" --mode=unary --threads=1
  for s in 10 100 300; do
    run "sessions_${s}x10_stream" --sessions=$s --rate_hz=10 "${sweep[@]}" --mode=stream
  done
  run sessions_1000x10_stream --sessions=1000 --rate_hz=10 --duration_s="$LOAD_S" --warmup_s=5 \
    --mode=stream
  run sessions_1000x10_stream_t1 --sessions=1000 --rate_hz=10 --duration_s="$LOAD_S" --warmup_s=5 \
    --mode=stream --threads=1
  run sessions_1000x10_unary --sessions=1000 --rate_hz=10 "${sweep[@]}" --mode=unary
  for s in 1 4 16 64; do
    run "max_stream_${s}" --sessions=$s --rate_hz=0 "${short[@]}" --mode=stream
  done
  run max_stream_16_t1 --sessions=16 --rate_hz=0 "${short[@]}" --mode=stream --threads=1
  run max_unary_16 --sessions=16 --rate_hz=0 "${short[@]}" --mode=unary
  run idle_1000 --sessions=1000 --idle --duration_s="$SHORT_S"
  if [[ $LONG_S != 0 ]]; then
    run "long_1000_stream" --sessions=1000 --rate_hz="$LONG_RATE" --duration_s="$LONG_S" \
      --warmup_s=10 --mode=stream
  fi
}

sim() {
  echo "== ship_sim in-process vs remote (paper scenario), load $(load_avg)"
  "$SIM" --scenario="$SCENARIO" --in_process --report_json="$OUT/sim_inprocess.json" --quiet
  local port_file=$OUT/sim_server.port
  rm -f "$port_file"
  "$SERVER" --listen=127.0.0.1:0 --port_file="$port_file" 2>"$OUT/sim_server.log" &
  local pid=$!
  for _ in $(seq 100); do [[ -s $port_file ]] && break; sleep 0.1; done
  "$SIM" --scenario="$SCENARIO" --server="$(cat "$port_file")" \
    --report_json="$OUT/sim_remote.json" --quiet || echo "   ship_sim --server failed"
  kill -TERM "$pid"
  wait "$pid" || true
}

summary() {
  "$PY" - "$OUT" <<'EOF'
import json, math, os, sys
import numpy as np

out = sys.argv[1]

def load(name):
    p = os.path.join(out, name)
    return json.load(open(p)) if os.path.exists(p) else None

def bench_rows(doc, aggregate="median"):
    rows = {}
    if not doc:
        return rows
    for b in doc["benchmarks"]:
        if b.get("run_type") == "aggregate":
            if b.get("aggregate_name") != aggregate:
                continue
            name = b["run_name"]
        else:
            name = b["name"]
        rows[name] = b
    return rows

def us(b, key):
    scale = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}[b["time_unit"]]
    return b[key] * scale

def fit(xs, ys):
    xs, ys = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    k, _ = np.polyfit(xs, ys, 1)
    return k

lines = []
m = load("machine.json")
if m:
    lines.append(f"Machine: {m['nproc']} x {m['cpu_model']} ({m['mhz']} MHz), kernel {m['kernel']}, "
                 f"git {m['git']}, {m['build_type']}, load average at start {m['load_avg_start']}, {m['date']}")
    lines.append("")
core = bench_rows(load("ship_bench_core.json"))
scal = bench_rows(load("ship_bench_scaling.json"))
summary = {}

if core:
    lines.append("| benchmark | real median (us) | CPU median (us) | per-iteration p50 / p99 (us) | notes |")
    lines.append("|---|---|---|---|---|")
    for name, b in core.items():
        notes = []
        for k in ("qp_iter", "iter", "active", "gap_rel_mean", "gap_rel_max", "du0_max_kN", "ga_better",
                  "bytes", "replay_mismatch"):
            if k in b:
                notes.append(f"{k}={b[k]:.3g}")
        p = f"{b['p50_us']:.2f} / {b['p99_us']:.2f}" if "p50_us" in b else ""
        lines.append(f"| {name} | {us(b, 'real_time'):.3f} | {us(b, 'cpu_time'):.3f} | {p} | {' '.join(notes)} |")
        summary[name] = {"real_us": us(b, "real_time"), "cpu_us": us(b, "cpu_time"),
                         "p50_us": b.get("p50_us"), "p99_us": b.get("p99_us")}
    lines.append("")
    def cpu(n): return us(core[n], "cpu_time") if n in core else float("nan")
    ratios = {
        "paper/ltv controller step (N=20)": cpu("BM_ControllerStep/paper/20") / cpu("BM_ControllerStep/ltv/20"),
        "GA/QP hot (Nc=5)": cpu("BM_GaSolve/20") / cpu("BM_QpSolve/hot/20"),
        "GA/QP hot (Nc=1)": cpu("BM_GaSolve/20/nc1") / cpu("BM_QpSolve/hot/20/nc1"),
        "GA/QP hot (Nc=5, start)": cpu("BM_GaSolve/20/start") / cpu("BM_QpSolve/hot/20/start"),
        "QP cold/hot (Nc=5, start)": cpu("BM_QpSolve/cold/20/start") / cpu("BM_QpSolve/hot/20/start"),
        "Session/controller step": cpu("BM_SessionStep/ltv/20") / cpu("BM_ControllerStep/ltv/20"),
    }
    summary["ratios"] = ratios
    lines.append("| ratio (CPU medians, one run) | value |")
    lines.append("|---|---|")
    for k, v in ratios.items():
        lines.append(f"| {k} | {v:.3g} |")
    lines.append("")

if scal:
    lines.append("| N | " + " | ".join(f"{f}/{m} CPU (us)" for f in ("ControllerStep", "ControllerStepFullNc", "PredictionBuild") for m in ("ltv", "paper")) + " |")
    lines.append("|---|" + "---|" * 6)
    ns = sorted({int(k.rsplit("/", 1)[1]) for k in scal})
    for n in ns:
        cells = []
        for f in ("ControllerStep", "ControllerStepFullNc", "PredictionBuild"):
            for mo in ("ltv", "paper"):
                b = scal.get(f"BM_{f}/{mo}/{n}")
                cells.append(f"{us(b, 'cpu_time'):.2f}" if b else "")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("| family | fitted exponent k (cost ~ N^k, log-log least squares over N) |")
    lines.append("|---|---|")
    fits = {}
    for f in ("ControllerStep", "ControllerStepFullNc", "PredictionBuild"):
        for mo in ("ltv", "paper"):
            pts = [(n, us(scal[f"BM_{f}/{mo}/{n}"], "cpu_time")) for n in ns if f"BM_{f}/{mo}/{n}" in scal]
            if len(pts) >= 2:
                k = fit(*zip(*pts))
                fits[f"{f}/{mo}"] = k
                big = [(n, t) for n, t in pts if n >= 20]
                kb = fit(*zip(*big)) if len(big) >= 2 else float("nan")
                fits[f"{f}/{mo} (N>=20)"] = kb
                lines.append(f"| {f}/{mo} | {k:.2f} (N >= 20: {kb:.2f}) |")
    summary["fits_n"] = fits
    lines.append("")

loads = {}
for f in sorted(os.listdir(out)):
    if f.startswith("load_") and f.endswith(".json"):
        loads[f[5:-5]] = json.load(open(os.path.join(out, f)))
if loads:
    lines.append("| run | steps/s | latency p50 / p99 / p99.9 / max (us) | rtt p50 / p99 (us) | errors | server CPU (s) | CPU/step (us) | ctx switches/step | RSS start / after warm-up / end / max (KiB) |")
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for name, r in loads.items():
        l = r["latency_us"]; run = r["run"]; rss = r["server_rss_kib"] or {}
        rtt = run.get("rtt_us", {})
        lines.append(f"| {name} | {r['steps_per_s']:.0f} | {l['p50']:.0f} / {l['p99']:.0f} / {l['p999']:.0f} / {l['max']:.0f} | "
                     f"{rtt.get('p50', 0):.0f} / {rtt.get('p99', 0):.0f} | {r['errors'] or 0} | {r['server_cpu_s']} | "
                     f"{run.get('server_cpu_us_per_step')} | {run.get('server_ctx_switches_per_step')} | "
                     f"{rss.get('start')} / {run.get('rss_after_warmup_kib')} / {rss.get('end')} / {rss.get('max')} |")
    lines.append("")
    for name, r in loads.items():
        series = r["run"].get("rss_series_kib_1hz") or []
        warm = int(math.ceil(r["run"].get("warmup_s", 0)))
        tail = series[warm:]
        if len(tail) >= 20 and not r["run"].get("idle"):
            slope = np.polyfit(np.arange(len(tail)), np.asarray(tail, float), 1)[0] * 60
            lines.append(f"RSS flatness, {name}: {tail[0]} KiB after the warm-up, {tail[-1]} KiB at the end "
                         f"({len(tail)} s): {100 * (tail[-1] - tail[0]) / tail[0]:+.1f} %, trend {slope:+.0f} KiB/min")
            summary.setdefault("rss_flatness", {})[name] = {"after_warmup_kib": tail[0], "end_kib": tail[-1],
                                                           "trend_kib_per_min": slope, "seconds": len(tail)}
    if "idle_1000" in loads:
        run = loads["idle_1000"]["run"]
        lines.append(f"Idle sessions: RSS {run['rss_before_create_kib']} -> {run['rss_after_create_kib']} KiB for "
                     f"{run['sessions_created']} sessions = {run['rss_per_session_kib']:.1f} KiB/session")
        summary["rss_per_idle_session_kib"] = run["rss_per_session_kib"]
    pts = []
    for s in (10, 100, 300, 1000):
        r = loads.get(f"sessions_{s}x10_stream")
        if r and r["server_cpu_s"]:
            pts.append((s, r["server_cpu_s"] / r["run"]["duration_s"], r["latency_us"]["p99"]))
    if len(pts) >= 2:
        k_cpu = fit([p[0] for p in pts], [p[1] for p in pts])
        k_p99 = fit([p[0] for p in pts], [p[2] for p in pts])
        summary["fits_sessions"] = {"server_cpu": k_cpu, "p99": k_p99}
        lines.append(f"Sessions at 10 Hz (stream): server CPU ~ S^{k_cpu:.2f}, latency p99 ~ S^{k_p99:.2f} "
                     f"(S = {', '.join(str(p[0]) for p in pts)})")
    def ratio(a, b, key):
        if a in loads and b in loads:
            return key(loads[a]) / key(loads[b])
    p50 = lambda r: r["latency_us"]["p50"]
    summary["ratios_service"] = {
        "unary/stream rtt p50 (rate 0)": ratio("rtt_unary_r0", "rtt_stream_r0", p50),
        "stream/unary max steps/s (16 sessions)": ratio("max_stream_16", "max_unary_16", lambda r: r["steps_per_s"]),
    }
    for k, v in summary["ratios_service"].items():
        if v is not None:
            lines.append(f"{k}: {v:.3g}")
    lines.append("")

sim_in, sim_re = load("sim_inprocess.json"), load("sim_remote.json")
if sim_in and sim_re:
    st_in, st_re, rtt = sim_in["step_time_us"], sim_re["step_time_us"], sim_re.get("rtt_us", {})
    lines.append(f"ship_sim paper scenario: in-process step p50 {st_in['p50']:.1f} us; remote: server step p50 "
                 f"{st_re['p50']:.1f} us, round trip p50 {rtt.get('p50', float('nan')):.1f} / p99 "
                 f"{rtt.get('p99', float('nan')):.1f} us; remote/in-process = {rtt.get('p50', float('nan')) / st_in['p50']:.3g}")
    summary["sim"] = {"inprocess_step_p50_us": st_in["p50"], "remote_step_p50_us": st_re["p50"],
                      "remote_rtt_p50_us": rtt.get("p50"), "remote_rtt_p99_us": rtt.get("p99")}

open(os.path.join(out, "summary.md"), "w").write("\n".join(lines) + "\n")
json.dump(summary, open(os.path.join(out, "summary.json"), "w"), indent=1, default=str)
print("\n".join(lines))
EOF
}

case "$SECTION" in
  all) machine; micro; load; sim; summary ;;
  micro) machine; micro; summary ;;
  load) machine; load; summary ;;
  sim) machine; sim; summary ;;
  summary) summary ;;
esac
echo "== load average at the end: $(load_avg); results in $OUT"

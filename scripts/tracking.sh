#!/usr/bin/env bash
# Runs every scenario with every controller in-process and prints the
# tracking table of docs/tracking.md (markdown). Reports and plots go to
# out/tracking/. Usage: scripts/tracking.sh [BUILD_DIR]
# With DOCS_PLOTS=1 the paper scenario's plots of each controller are copied
# to docs/img/paper/<run>/ (the figures docs/tracking.md shows).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${1:-build}
SIM=$BUILD_DIR/sim/ship_sim
OUT=out/tracking
mkdir -p "$OUT"
PY=/usr/bin/python3

row() {  # name scenario args...
  local name=$1 scenario=$2
  shift 2
  local tag="${scenario}_${name}"  # runs of one name on several scenarios must not collide
  local json="$OUT/${tag}.json"
  if ! "$SIM" --scenario="sim/scenarios/${scenario}.textproto" --in_process --quiet \
      --report_json="$json" --plot_dir="$OUT/plots/${tag}" "$@" >/dev/null 2>"$OUT/${tag}.err"; then
    echo "| $scenario | $name | failed: $(tail -1 "$OUT/${tag}.err") |"
    return
  fi
  "$PY" - "$json" "$scenario" "$name" "$*" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
de, dr = r["disturbance_rms_error"], r["disturbance_rms"]
pct = lambda c: 100.0 * de[c] / dr[c] if dr[c] > 0 else float("nan")
print("| %s | %s | `%s` | %.3f | %.3f | %.2f | %d | %.1f %% / %.1f %% | %.1f |" % (
    sys.argv[2], sys.argv[3], sys.argv[4] or "(scenario)", r["position_rms_m"], r["position_max_m"],
    r["heading_rms_deg"], r["bound_violations"], pct("surge_n"), pct("yaw_nm"),
    r["step_time_us"]["p50"]))
PY
}

echo "| scenario | run | ship_sim flags | pos RMS m | pos max m | hdg RMS deg | bound viol. | d_hat err surge / yaw | step p50 us |"
echo "|---|---|---|---|---|---|---|---|---|"
row ltv_direct paper
row ltv_ekf paper --observer=ekf
row paper_qp paper --controller=paper
row paper_qp_nc1 paper --controller=paper --control_horizon=1
row paper_ga_nc1 paper --controller=paper --solver=ga --control_horizon=1
row paper_jacobian_qp paper --controller=paper_jacobian
row paper_jacobian_ga_nc1 paper --controller=paper_jacobian --solver=ga --control_horizon=1
row los_pid paper --controller=los_pid
row ltv_ekf paper_noisy
row ltv_direct paper_noisy --observer=direct
row paper_qp paper_noisy --controller=paper --observer=direct
row los_pid paper_noisy --controller=los_pid
row ltv_ekf current_mismatch
row paper_qp current_mismatch --controller=paper --observer=direct
row los_pid current_mismatch --controller=los_pid
row ltv_direct gnss_outliers
row ltv_ekf gnss_outliers --observer=ekf
row los_pid gnss_outliers --controller=los_pid

if [[ ${DOCS_PLOTS:-0} == 1 ]]; then
  for run in ltv_direct ltv_ekf paper_qp paper_ga_nc1 los_pid; do
    mkdir -p "docs/img/paper/$run"
    cp "$OUT/plots/paper_$run/"*.png "docs/img/paper/$run/"
  done
fi

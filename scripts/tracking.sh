#!/usr/bin/env bash
# Runs every scenario with every controller in-process and prints the
# tracking tables of docs/tracking.md (markdown). Reports and plots go to
# out/tracking/. Usage: scripts/tracking.sh [BUILD_DIR]
# With DOCS_PLOTS=1 the paper scenario's plots of each controller are copied
# to docs/img/paper/<run>/ (the figures docs/tracking.md shows).
# TABLES=scenarios prints only the first table, TABLES=vessels only the
# vessel x scenario x controller table ("Vessels"; it runs a weight grid per
# scenario, a few minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${1:-build}
SIM=$BUILD_DIR/sim/ship_sim
OUT=out/tracking
mkdir -p "$OUT"
PY=/usr/bin/python3
TABLES=${TABLES:-all}
case $TABLES in
  all | scenarios | vessels) ;;
  *) echo "TABLES must be all, scenarios or vessels, got '$TABLES'" >&2; exit 2 ;;
esac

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

if [[ $TABLES != vessels ]]; then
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
    for run in ltv_direct ltv_ekf paper_qp paper_ga_nc1 paper_jacobian_qp paper_jacobian_ga_nc1 los_pid; do
      mkdir -p "docs/img/paper/$run"
      cp "$OUT/plots/paper_$run/"*.png "docs/img/paper/$run/"
    done
  fi
fi

[[ $TABLES == scenarios ]] && exit 0
[[ $TABLES == all ]] && echo
# The vessel table: each profile of sim/vessels flown on its scenarios
# (--vessel=, so the hull is the profile's) with `ltv` and the defaults
# sized by the vessel (direct observer and EKF), `ltv` tuned (the best
# point of a grid of weights around the defaults, with the scenario's own
# observer) and LOS+PID (the scenario's gains).
"$PY" - "$SIM" "$OUT/vessels" <<'PY'
import json, os, re, subprocess, sys
sim, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
VESSELS = [("paper", ["paper", "paper_noisy"]),
           ("otter", ["otter_circle", "otter_noisy"]),
           ("supply", ["supply_circle", "supply_noisy"])]
# Grid: q.x = q.y and r.surge, r.yaw each at the default x these factors
# (q.psi at its default, 100).
FACTORS = [0.01, 0.1, 1, 10, 100]

def run(vessel, scenario, tag, flags):
    json_path = os.path.join(out, "%s_%s.json" % (scenario, tag))
    cmd = [sim, "--scenario=sim/scenarios/%s.textproto" % scenario,
           "--vessel=sim/vessels/%s.textproto" % vessel, "--in_process", "--quiet",
           "--report_json=" + json_path] + flags
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if p.returncode != 0:
        lines = p.stderr.strip().splitlines()
        return None, lines[-1] if lines else "exit %d" % p.returncode
    return json.load(open(json_path)), None

def weights_text(q, rs, ry):
    return "mpc { q { x: %.3g y: %.3g psi: 100 } r { surge: %.3g yaw: %.3g } }" % (q, q, rs, ry)

def flags_text(flags):
    return " ".join(f if "=" not in f or " " not in f else
                    "%s='%s'" % tuple(f.split("=", 1)) for f in flags) or "(scenario)"

def row(vessel, length, scenario, name, flags, r, err):
    if r is None:
        return "| %s | %s | %s | `%s` | failed: %s |" % (vessel, scenario, name, flags_text(flags), err)
    de, dr = r["disturbance_rms_error"], r["disturbance_rms"]
    pct = lambda c: 100.0 * de[c] / dr[c] if dr[c] > 0 else float("nan")
    return "| %s | %s | %s | `%s` | %.4f | %.3f %% | %.4f | %.2f | %d | %.1f %% / %.1f %% |" % (
        vessel, scenario, name, flags_text(flags), r["position_rms_m"],
        100.0 * r["position_rms_m"] / length, r["position_max_m"], r["heading_rms_deg"],
        r["bound_violations"], pct("surge_n"), pct("yaw_nm"))

print("| vessel | scenario | run | ship_sim flags (with `--vessel=sim/vessels/VESSEL.textproto`) "
      "| pos RMS m | pos RMS / L | pos max m | hdg RMS deg | bound viol. | d_hat err surge / yaw |")
print("|---|---|---|---|---|---|---|---|---|---|")
for vessel, scenarios in VESSELS:
    text = open("sim/vessels/%s.textproto" % vessel).read()
    length = float(re.search(r"^length_m:\s*([0-9.eE+-]+)", text, re.M).group(1))
    for scenario in scenarios:
        rows = []
        for name, flags in [("ltv_direct", ["--observer=direct"]), ("ltv_ekf", ["--observer=ekf"])]:
            r, err = run(vessel, scenario, name, flags)
            rows.append(row(vessel, length, scenario, name, flags, r, err))
        base, err = run(vessel, scenario, "defaults", [])
        best = None
        if base is not None:
            mpc = base["effective_config"]["mpc"]
            q0, rs0, ry0 = mpc["q"]["x"], mpc["r"]["surge"], mpc["r"]["yaw"]
            for fq in FACTORS:
                for fs in FACTORS:
                    for fy in FACTORS:
                        flags = ["--controller_config=" + weights_text(q0 * fq, rs0 * fs, ry0 * fy)]
                        r, _ = run(vessel, scenario, "grid", flags)
                        if r is None or r["bound_violations"] or r["fallbacks"]:
                            continue
                        if best is None or r["position_rms_m"] < best[0]["position_rms_m"]:
                            best = (r, flags)
        if best is None:
            rows.append(row(vessel, length, scenario, "ltv_tuned", [], None, err or "no grid point ran"))
        else:
            rows.append(row(vessel, length, scenario, "ltv_tuned", best[1], best[0], None))
        r, err = run(vessel, scenario, "los_pid", ["--controller=los_pid"])
        rows.append(row(vessel, length, scenario, "los_pid", ["--controller=los_pid"], r, err))
        print("\n".join(rows), flush=True)
PY

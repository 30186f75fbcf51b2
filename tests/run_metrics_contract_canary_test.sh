#!/bin/bash
# tests/check_metrics_contract.py must catch what it is for: each fault planted in a copy of the
# dashboard, the alert rules or a real scrape (those tests/run_metrics_contract_test.sh kept in
# SCRAPE_DIR) must make it fail with that fault's message; the unchanged copies must pass.
#   run_metrics_contract_canary_test.sh SOURCE_DIR SCRAPE_DIR
set -euo pipefail
usage="usage: run_metrics_contract_canary_test.sh SOURCE_DIR SCRAPE_DIR"
src=${1:?$usage} scrapes=${2:?$usage}
check=$src/tests/check_metrics_contract.py
promtool=$(command -v promtool || true)
[[ -n $promtool ]] || { echo "SKIP: no promtool (apt-get install prometheus)"; exit 77; }
for f in at_start after_steps; do
  [[ -s $scrapes/$f.txt ]] || { echo "no $scrapes/$f.txt (run metrics_contract first)"; exit 1; }
done
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

fresh() {
  rm -rf "$tmp/t"
  mkdir -p "$tmp/t"
  cp "$src/deploy/grafana/shipctl.json" "$src/deploy/prometheus/alerts.yml" \
    "$scrapes/at_start.txt" "$scrapes/after_steps.txt" "$tmp/t/"
}
run() {
  /usr/bin/python3 "$check" --promtool "$promtool" --scrape "$tmp/t/at_start.txt" \
    --scrape "$tmp/t/after_steps.txt" --dashboard "$tmp/t/shipctl.json" \
    --rules "$tmp/t/alerts.yml" >"$tmp/out" 2>&1
}

fresh
run || { echo "the unchanged files fail the check:"; cat "$tmp/out"; exit 1; }

# shellcheck source=testing/canary.sh
source "$src/tests/testing/canary.sh"
t=$tmp/t

plant dashboard-unknown-metric "panel 'Sessions and streams': shipctl_open_streamz is not a metric ship_server exports" \
  sed -i 's/shipctl_open_streams/shipctl_open_streamz/' "$t/shipctl.json"
plant dashboard-suffix-of-a-gauge "shipctl_active_sessions_bucket is not a metric ship_server exports" \
  sed -i 's/shipctl_active_sessions{/shipctl_active_sessions_bucket{/' "$t/shipctl.json"
plant dashboard-variable "variable 'job': shipctl_build_infos is not a metric" \
  sed -i 's/label_values(shipctl_build_info,/label_values(shipctl_build_infos,/' "$t/shipctl.json"
edit_json() {  # FILE PYTHON: runs PYTHON on the parsed FILE as `d`, writes it back
  /usr/bin/python3 -c 'import json, sys
d = json.load(open(sys.argv[1])); exec(sys.argv[2]); json.dump(d, open(sys.argv[1], "w"))' "$@"
}
plant dashboard-datasource "panel 'Steps/s': datasource is not \${DS_PROMETHEUS}" \
  edit_json "$t/shipctl.json" '[p for p in d["panels"] if p["title"] == "Steps/s"][0]["datasource"]["uid"] = "prometheus"'
plant rule-unknown-metric "rule ShipctlStoreDown: shipctl_store_upp is not a metric ship_server exports" \
  sed -i 's/shipctl_store_up == 0/shipctl_store_upp == 0/' "$t/alerts.yml"
plant rule-block-scalar "rule ShipctlStepTimeHigh: shipctl_step_seconds_bucket is not a metric" \
  sed -i 's/shipctl_step_duration_seconds_bucket/shipctl_step_seconds_bucket/' "$t/alerts.yml"
plant rule-no-for "rule ShipctlSolverFallbacks: no for" \
  sed -i '0,/^        for: 10m$/{/^        for: 10m$/d}' "$t/alerts.yml"
plant rule-no-severity "rule ShipctlReplicaDown: no severity" \
  sed -i '/alert: ShipctlReplicaDown/,$ {/severity:/d}' "$t/alerts.yml"
plant scrape-nan "process_threads{} is NaN" \
  sed -i 's/^process_threads .*/process_threads NaN/' "$t/after_steps.txt"
plant scrape-library-series "exposer_scrapes_total is not a shipctl_ or process_ series" \
  sed -i '$a # HELP exposer_scrapes_total Number of times metrics were scraped\n# TYPE exposer_scrapes_total counter\nexposer_scrapes_total 3' "$t/at_start.txt"
plant scrape-no-build-info "at_start.txt: 0 shipctl_build_info samples, want 1" \
  sed -i '/^shipctl_build_info/d' "$t/at_start.txt"
plant scrape-no-process-metric "at_start.txt: no process_open_fds" \
  sed -i '/^process_open_fds /d' "$t/at_start.txt"
plant scrape-promtool-lint "promtool check metrics failed" \
  sed -i 's/shipctl_sessions_reaped_total/shipctl_sessions_reaped/' "$t/at_start.txt"
echo "all $canaries canaries caught"

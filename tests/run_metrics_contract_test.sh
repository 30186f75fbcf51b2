#!/usr/bin/env bash
# ship_server's /metrics against deploy/: `promtool check rules` on the alert rules and `promtool
# check config` on deploy/prometheus/prometheus.yml, then a real ship_server on loopback with a
# session store (a redis-server on a free loopback port, so that the store series exist) and
# --metrics_listen=127.0.0.1:0, scraped right after start and again after ship_sim --server drove
# a 20 s cut of the paper scenario through it. Both scrapes go to tests/check_metrics_contract.py
# (promtool check metrics, no NaN, no library-internal series, build info and process metrics,
# every metric the dashboard and the rules query exported).
# The scrapes are kept in OUT_DIR for tests/run_metrics_contract_canary_test.sh.
# Skipped (77) without promtool (Debian package prometheus) or redis-server.
#   run_metrics_contract_test.sh SOURCE_DIR SHIP_SERVER SHIP_SIM OUT_DIR
set -euo pipefail
usage="usage: run_metrics_contract_test.sh SOURCE_DIR SHIP_SERVER SHIP_SIM OUT_DIR"
src=${1:?$usage} server_bin=${2:?$usage} sim_bin=${3:?$usage} out=${4:?$usage}
promtool=$(command -v promtool || true)
redis=$(command -v redis-server || true)
[[ -n $promtool ]] || { echo "SKIP: no promtool (apt-get install prometheus)"; exit 77; }
[[ -n $redis ]] || { echo "SKIP: no redis-server"; exit 77; }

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
  for f in "$work"/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 20 "$f"; }; done
  exit 1
}

"$promtool" check rules "$src/deploy/prometheus/alerts.yml" || fail "promtool check rules"
"$promtool" check config "$src/deploy/prometheus/prometheus.yml" || fail "promtool check config"

# redis-server has no port 0: take a free port from the kernel, then give it to redis.
redis_port=$(/usr/bin/python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$redis" --bind 127.0.0.1 --port "$redis_port" --save "" --appendonly no --dir "$work" \
  >"$work/redis.log" 2>&1 &
pids+=($!)
for _ in $(seq 200); do
  grep -q "Ready to accept connections" "$work/redis.log" 2>/dev/null && break
  sleep 0.05
done
grep -q "Ready to accept connections" "$work/redis.log" || fail "redis-server did not start"

source "$(dirname "$0")/testing/server.sh"
start_server server 127.0.0.1:0 --metrics_listen=127.0.0.1:0 \
  --session_store="redis://127.0.0.1:$redis_port"
# The bound metrics address is in the log (JSON lines): {"msg":"metrics endpoint","url":"http://HOST:PORT/metrics"}.
metrics_url=$(sed -n 's|.*"msg":"metrics endpoint","url":"\(http://[^"]*/metrics\)".*|\1|p' "$work/server.log")
[[ -n $metrics_url ]] || fail "ship_server did not say where its metrics are"

scrape() {
  /usr/bin/python3 -c 'import sys, urllib.request
with urllib.request.urlopen(sys.argv[1], timeout=10) as r:
    sys.stdout.write(r.read().decode())' "$metrics_url" >"$1" || fail "GET $metrics_url"
}
scrape "$work/at_start.txt"

sed 's/^duration_s: .*/duration_s: 20/; s/^metrics_start_s: .*/metrics_start_s: 0/' \
  "$src/sim/scenarios/paper.textproto" >"$work/short.textproto"
"$sim_bin" --scenario="$work/short.textproto" --server="$server_addr" --quiet \
  2>"$work/sim.log" || fail "ship_sim --server failed"
scrape "$work/after_steps.txt"
grep -q '^shipctl_steps_total{.*code="OK".*} [1-9]' "$work/after_steps.txt" ||
  fail "no OK steps counted after ship_sim: $(grep shipctl_steps_total "$work/after_steps.txt")"

mkdir -p "$out"
rm -f "$out"/*.txt
cp "$work/at_start.txt" "$work/after_steps.txt" "$out/"
/usr/bin/python3 "$src/tests/check_metrics_contract.py" --promtool "$promtool" \
  --scrape "$work/at_start.txt" --scrape "$work/after_steps.txt" \
  --dashboard "$src/deploy/grafana/shipctl.json" --rules "$src/deploy/prometheus/alerts.yml"

#!/usr/bin/env bash
# ship_sim --in_process and ship_sim --server (through a real ship_server on
# a free loopback port) must give identical metrics on a scenario: the gRPC
# path must not change a number. Timing fields are excluded.
#   run_sim_equivalence_test.sh SHIP_SERVER SHIP_SIM SCENARIO
set -euo pipefail
server_bin=$1 sim_bin=$2 scenario=$3
work=$(mktemp -d)
pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
source "$(dirname "$0")/testing/server.sh"
start_server server 127.0.0.1:0
"$sim_bin" --scenario="$scenario" --server="$server_addr" --report_json="$work/remote.json" --quiet
"$sim_bin" --scenario="$scenario" --in_process --report_json="$work/local.json" --quiet
# The remote run also measures round trips; the in-process one cannot.
grep -q '"rtt_us"' "$work/remote.json" || { echo "the remote report has no rtt_us"; exit 1; }
if grep -q '"rtt_us"' "$work/local.json"; then echo "the in-process report has rtt_us"; exit 1; fi
/usr/bin/python3 "$(dirname "$0")/../scripts/compare_reports.py" --skip remote \
  "$work/remote.json" "$work/local.json"

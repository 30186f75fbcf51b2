#!/usr/bin/env bash
# Every client against a real ship_server with TLS, mTLS and bearer tokens on
# a free loopback port: ship_client (health open, no token -> UNAUTHENTICATED,
# plaintext -> UNAVAILABLE, create/list/close with tokens, admin close),
# ship_load, ship_sim --server and the Python example (with the shipctl package
# of the venv the test python_package_install made; without it the Python part
# is skipped, and fails under CI=true). Certificates come from
# scripts/gen-certs.sh at test time.
#   run_secure_clients_test.sh SHIP_SERVER SHIP_CLIENT SHIP_LOAD SHIP_SIM PYTHON_VENV SOURCE_DIR \
#       SHIP_HEALTH_PROBE
set -euo pipefail
server_bin=$1 client_bin=$2 load_bin=$3 sim_bin=$4 venv=$5 source_dir=$6 probe_bin=$7

work=$(mktemp -d)
pid=""
cleanup() {
  if [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null; then
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
  fi
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  echo "--- server log" >&2
  cat "$work/server.log" >&2 || true
  exit 1
}

certs=$work/certs
"$source_dir/scripts/gen-certs.sh" "$certs" alice 2>/dev/null
alice_token=alice-token-$(openssl rand -hex 12)
ops_token=ops-token-$(openssl rand -hex 12)
printf '# test tokens\n%s alice\n%s ops admin\n' "$alice_token" "$ops_token" >"$work/tokens.txt"
chmod 600 "$work/tokens.txt"  # ship_server refuses a tokens file others can read

"$server_bin" --listen=127.0.0.1:0 --port_file="$work/port" \
  --tls_cert="$certs/server.pem" --tls_key="$certs/server.key" \
  --tls_client_ca="$certs/ca.pem" --tokens_file="$work/tokens.txt" 2>"$work/server.log" &
pid=$!
for _ in $(seq 200); do [[ -s "$work/port" ]] && break; sleep 0.1; done
[[ -s "$work/port" ]] || fail "server did not start"
addr=$(tr -d '[:space:]' <"$work/port")
grep -q '"transport":"mTLS","authentication":"bearer tokens"' "$work/server.log" || fail "server log does not say mTLS + tokens"

tls=(--tls_ca="$certs/ca.pem" --tls_cert="$certs/client-alice.pem"
  --tls_key="$certs/client-alice.key" --tls_server_name=localhost)
client() { "$client_bin" --server="$addr" --timeout_s=10 "$@"; }

# Health needs no token (probes).
[[ $(client "${tls[@]}" health) == SERVING ]] || fail "health over mTLS"
# The health probe (Docker HEALTHCHECK, exec probes) over mTLS; plaintext to the TLS port fails.
[[ $("$probe_bin" --server="$addr" "${tls[@]}") == SERVING ]] || fail "ship_health_probe over mTLS"
if "$probe_bin" --server="$addr" --timeout_s=1 >/dev/null; then fail "plaintext probe succeeded"; fi
echo "ship_health_probe: ok"

# No token / plaintext / no client certificate.
if client "${tls[@]}" list 2>"$work/err"; then fail "list without a token succeeded"; fi
grep -q UNAUTHENTICATED "$work/err" || fail "no token: $(cat "$work/err")"
if client --token="$alice_token" list 2>"$work/err"; then fail "plaintext list succeeded"; fi
grep -q UNAVAILABLE "$work/err" || fail "plaintext: $(cat "$work/err")"
if client --token="$alice_token" --tls_ca="$certs/ca.pem" --tls_server_name=localhost list \
  2>"$work/err"; then fail "list without a client certificate succeeded"; fi
grep -q UNAVAILABLE "$work/err" || fail "no client cert: $(cat "$work/err")"

# With a token: create, list (owner alice), admin closes it.
scenario=$source_dir/sim/scenarios/paper.textproto
client "${tls[@]}" --token="$alice_token" create --scenario="$scenario" >"$work/created" ||
  fail "create"
id=$(sed -n 's/^session_id: "\([0-9a-f]*\)"$/\1/p' "$work/created")
[[ ${#id} -eq 32 ]] || fail "no session id in: $(head -3 "$work/created")"
client "${tls[@]}" --token="$alice_token" list >"$work/list" || fail "list"
grep -q "$id" "$work/list" || fail "own session not listed"
grep -q 'owner: "alice"' "$work/list" || fail "owner not alice"
client "${tls[@]}" --token="$ops_token" close --session="$id" || fail "admin close"
client "${tls[@]}" --token="$alice_token" list >"$work/list" || fail "list after close"
if grep -q "$id" "$work/list"; then fail "closed session still listed"; fi
echo "ship_client: ok"

# 3 s: under TSan on a loaded machine the mTLS handshakes alone took most of 1 s (0 steps measured).
"$load_bin" --server="$addr" "${tls[@]}" --token="$alice_token" --sessions=2 --rate_hz=20 \
  --duration_s=3 --mode=stream --report_json="$work/load.json" >"$work/load.out" 2>&1 ||
  { cat "$work/load.out" >&2; fail "ship_load"; }
echo "ship_load: ok"

"$sim_bin" --scenario="$scenario" --server="$addr" "${tls[@]}" --token="$alice_token" \
  --report_json="$work/sim.json" --quiet >"$work/sim.out" 2>&1 ||
  { cat "$work/sim.out" >&2; fail "ship_sim --server"; }
[[ -s "$work/sim.json" ]] || fail "ship_sim wrote no report"
echo "ship_sim: ok"

python=$venv/bin/python
example=$source_dir/client/python/examples/paper_plant.py
if [[ ! -x "$python" ]]; then
  [[ "${CI:-}" == true ]] && fail "no shipctl venv at $venv (python_package_install)"
  echo "python: skipped (no shipctl venv at $venv)"
else
  "$python" "$example" \
    --server="$addr" --duration_s=10 --token="$alice_token" --tls_ca="$certs/ca.pem" \
    --tls_cert="$certs/client-alice.pem" --tls_key="$certs/client-alice.key" \
    --tls_server_name=localhost >"$work/py.out" 2>&1 || { cat "$work/py.out" >&2; fail "python"; }
  grep -Eq '^position_error_m: rms=[0-9.]+ ' "$work/py.out" || fail "python printed no errors"
  if "$python" "$example" --server="$addr" --duration_s=1 \
    --tls_ca="$certs/ca.pem" --tls_cert="$certs/client-alice.pem" \
    --tls_key="$certs/client-alice.key" --tls_server_name=localhost >"$work/py.out" 2>&1; then
    fail "python without a token succeeded"
  fi
  grep -q UNAUTHENTICATED "$work/py.out" || fail "python no token: $(cat "$work/py.out")"
  echo "python: ok"
fi
echo PASS

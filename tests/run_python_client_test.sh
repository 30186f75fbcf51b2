#!/bin/bash
# Runs client/python/examples/paper_plant.py against a real ship_server on a
# free loopback port, then stops the server (always, via the trap). The shipctl
# package comes from the venv python_package_install made
# (tests/run_shipctl_python.sh runs this script and sets SHIPCTL_PYTHON).
#   run_shipctl_python.sh VENV run_python_client_test.sh SHIP_SERVER SOURCE_DIR [example args...]
set -euo pipefail

server_bin=$1
source_dir=$2
shift 2
python=${SHIPCTL_PYTHON:?run by tests/run_shipctl_python.sh}

work=$(mktemp -d)
server_pid=""
cleanup() {
  if [[ -n "$server_pid" ]] && kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$server_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

"$server_bin" --listen=127.0.0.1:0 --port_file="$work/port" >"$work/server.log" 2>&1 &
server_pid=$!

# Wait (up to 20 s) for the port file; it may hold PORT or HOST:PORT.
port=""
for _ in $(seq 200); do
  if [[ -s "$work/port" ]]; then
    port=$(tr -d '[:space:]' <"$work/port")
    port=${port##*:}
    [[ "$port" =~ ^[0-9]+$ ]] && break
    port=""
  fi
  if ! kill -0 "$server_pid" 2>/dev/null; then
    echo "ship_server exited early:" >&2
    cat "$work/server.log" >&2
    exit 1
  fi
  sleep 0.1
done
if [[ -z "$port" ]]; then
  echo "ship_server did not write its port file within 20 s:" >&2
  cat "$work/server.log" >&2
  exit 1
fi

status=0
"$python" "$source_dir/client/python/examples/paper_plant.py" \
  --server="127.0.0.1:$port" "$@" >"$work/out.txt" 2>&1 || status=$?
cat "$work/out.txt"
if [[ $status -ne 0 ]]; then
  echo "paper_plant.py exited with $status; server log:" >&2
  cat "$work/server.log" >&2
  exit 1
fi
# The errors must have been printed, as finite numbers.
grep -Eq '^position_error_m: rms=[0-9.]+ final=[0-9.]+ max=[0-9.]+$' "$work/out.txt"
grep -Eq '^heading_error_deg: rms=[0-9.]+ final=[0-9.]+ max=[0-9.]+$' "$work/out.txt"
echo "PASS"

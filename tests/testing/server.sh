# Sourced by the shell tests that run a real ship_server on a free loopback port. The caller sets
# server_bin (the binary) and work (its temporary directory), and may define fail (else: print,
# exit 1); it kills what is left in ${pids[@]} on exit.
#   start_server NAME LISTEN [FLAGS...]   runs $server_bin --listen=LISTEN --port_file=$work/NAME.port
#                                         FLAGS, stderr appended to $work/NAME.log; waits (30 s) for
#                                         the port file; sets server_pid and server_addr, adds the pid
#                                         to pids
#   stop_server PID                       SIGTERM, then wait: fails unless it exits 0
declare -F fail >/dev/null || fail() {
  echo "FAIL: $*" >&2
  exit 1
}
start_server() {
  local name=$1 listen=$2
  shift 2
  rm -f "$work/$name.port"
  "$server_bin" --listen="$listen" --port_file="$work/$name.port" "$@" 2>>"$work/$name.log" &
  server_pid=$!
  pids+=("$server_pid")
  for _ in $(seq 600); do
    [[ -s "$work/$name.port" ]] && break
    kill -0 "$server_pid" 2>/dev/null || { cat "$work/$name.log" >&2; fail "ship_server $name exited at start"; }
    sleep 0.05
  done
  [[ -s "$work/$name.port" ]] || { cat "$work/$name.log" >&2; fail "ship_server $name did not start"; }
  server_addr=$(tr -d '[:space:]' <"$work/$name.port")
}
stop_server() {
  kill -TERM "$1"
  wait "$1" || fail "ship_server (pid $1) exited with status $?"
}

#!/usr/bin/env bash
# The runtime-image test without Docker.
#
# Builds a Debian bookworm root filesystem with mmdebstrap from deploy/runtime-packages.txt (the
# list deploy/Dockerfile installs), adds the non-root user and the project's binaries as the
# Dockerfile does, and checks in a chroot that:
#   - every binary's shared libraries resolve (ldd: the runtime package list is complete),
#   - ship_server starts as the non-root user (uid 10001) on a free loopback port,
#   - ship_health_probe reports SERVING,
#   - ship_client can create a session from the paper scenario and step it,
#   - ship_sim runs the paper scenario against it (as deploy/docker-compose.yml does),
#   - SIGTERM drains the server and it exits 0.
#
#   scripts/image-test.sh             # binaries from build/ (built if missing)
#   BUILD_DIR=build-x scripts/image-test.sh
#
# Needs root, mmdebstrap, unshare and apt's package mirror. Without them it says so and exits 0,
# except under CI=true, where a missing prerequisite is a failure. The rootfs tarball is cached in
# ${SHIPCTL_CACHE_DIR:-~/.cache/shipctl} (keyed by the package list and mirrors, rebuilt weekly).
set -euo pipefail
cd "$(dirname "$0")/.."
SRC_DIR=$PWD
BUILD_DIR=${BUILD_DIR:-build}
[[ "$BUILD_DIR" = /* ]] || BUILD_DIR="$SRC_DIR/$BUILD_DIR"
SHIPCTL_UID=10001
BINARIES=(ship_server ship_health_probe ship_client ship_sim ship_identify)
SCENARIO=sim/scenarios/paper.textproto
DRAIN_DEADLINE_S=5

t_start=$SECONDS
log() { printf 'image-test [%3ds]: %s\n' "$((SECONDS - t_start))" "$*"; }
fail() {
  printf 'image-test: FAIL: %s\n' "$*" >&2
  exit 1
}
skip() {
  if [[ "${CI:-}" == "true" ]]; then fail "$* (not skipped under CI=true)"; fi
  printf 'image-test: SKIPPED: %s\n' "$*" >&2
  exit 0
}

# --- prerequisites -------------------------------------------------------------------------------
[[ $(id -u) -eq 0 ]] || skip "needs root (mmdebstrap --mode=root, chroot, mount)"
for tool in mmdebstrap unshare chroot apt-cache apt-config; do
  command -v "$tool" >/dev/null || skip "'$tool' is not installed (scripts/install-deps.sh)"
done
[[ -f "$SCENARIO" ]] || skip "$SCENARIO does not exist yet"

# Run the rest in a private mount namespace: the /proc and /sys mounted into the chroot vanish with
# it, whatever happens to this script.
if [[ -z "${SHIPCTL_IMAGE_TEST_NS:-}" ]]; then
  unshare --mount true 2>/dev/null || skip "cannot create a mount namespace (unshare --mount)"
  SHIPCTL_IMAGE_TEST_NS=1 exec unshare --mount --propagation private -- \
    bash "$SRC_DIR/scripts/image-test.sh" "$@"
fi

# --- mirrors: the Debian bookworm sources apt already uses on this machine ----------------------
# `apt-cache policy` lists each configured index, followed by its release line, whatever the
# sources format (.list or deb822) is. Keep Debian's bookworm* suites.
mapfile -t mirrors < <(apt-cache policy | awk '
  $1 ~ /^[0-9]+$/ && $2 ~ /^[a-z+]+:\/\// && $NF == "Packages" { uri = $2; dist = $3; next }
  uri != "" && $1 == "release" {
    if ($0 ~ /o=Debian,/ && $0 ~ /n=bookworm(-updates|-security)?,/) {
      n = split(dist, parts, "/"); comp = parts[n]; suite = substr(dist, 1, length(dist) - length(comp) - 1)
      print "deb " uri " " suite " " comp
    }
    uri = ""
  }' | sort -u)
((${#mirrors[@]} > 0)) ||
  skip "apt has no Debian bookworm source configured (apt-get update?); cannot build the rootfs"

# apt settings of this machine that the rootfs build needs as well (e.g. a snapshot mirror whose
# Release files have expired, or a proxy).
aptopts=()
for key in Acquire::Check-Valid-Until Acquire::Check-Date Acquire::http::Proxy Acquire::https::Proxy; do
  value=$(apt-config dump "$key" | awk -v k="$key" '$1 == k { v = $2; gsub(/[";]/, "", v); print v }')
  if [[ -n "$value" ]]; then aptopts+=("--aptopt=$key \"$value\""); fi
done

packages=$(sed -e 's/#.*//' deploy/runtime-packages.txt | tr -s ' \t\n' '\n' | sed '/^$/d' | sort -u)
[[ -n "$packages" ]] || fail "deploy/runtime-packages.txt lists no package"

# --- the rootfs tarball (cached) -----------------------------------------------------------------
cache_dir=${SHIPCTL_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/shipctl}
mkdir -p "$cache_dir"
key=$(printf '%s\n' "v2 minbase uid=$SHIPCTL_UID" "$packages" "${mirrors[@]}" "${aptopts[@]}" |
  sha256sum | cut -c1-16)
tarball="$cache_dir/rootfs-bookworm-$key.tar"
if [[ -f "$tarball" && -n $(find "$tarball" -mtime -7) ]]; then
  log "rootfs: cached $tarball"
else
  log "rootfs: mmdebstrap bookworm minbase + $(echo $packages) from ${#mirrors[@]} apt source(s)"
  rm -f "$cache_dir"/rootfs-bookworm-*.tar "$cache_dir"/rootfs-bookworm-*.tar.tmp
  # Like debian:bookworm-slim: no docs, man pages or locales; the user as in deploy/Dockerfile.
  if ! mmdebstrap --mode=root --variant=minbase --format=tar \
    --include="$(echo $packages | tr ' ' ',')" "${aptopts[@]}" \
    --aptopt='Acquire::Languages "none"' --dpkgopt=force-unsafe-io \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/doc/*' \
    --dpkgopt='path-include=/usr/share/doc/*/copyright' --dpkgopt='path-exclude=/usr/share/locale/*' \
    --customize-hook="chroot \"\$1\" groupadd --gid $SHIPCTL_UID shipctl" \
    --customize-hook="chroot \"\$1\" useradd --uid $SHIPCTL_UID --gid $SHIPCTL_UID --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin shipctl" \
    bookworm "$tarball.tmp" "${mirrors[@]}" >"$cache_dir/mmdebstrap.log" 2>&1; then
    tail -20 "$cache_dir/mmdebstrap.log" >&2
    rm -f "$tarball.tmp"
    # No route to the mirror is a missing prerequisite; anything else is a real failure.
    if grep -qiE 'Could not resolve|Failed to fetch|Temporary failure|Unable to connect' \
      "$cache_dir/mmdebstrap.log"; then
      skip "mmdebstrap could not reach the package mirror"
    fi
    fail "mmdebstrap failed (log: $cache_dir/mmdebstrap.log)"
  fi
  mv "$tarball.tmp" "$tarball"
  log "rootfs: built $(du -h "$tarball" | cut -f1)"
fi

# --- the project's binaries ----------------------------------------------------------------------
if [[ ! -f "$BUILD_DIR/CMakeCache.txt" ]]; then
  scripts/install-deps.sh --build
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-RelWithDebInfo}" >/dev/null
fi
log "build: ${BINARIES[*]} in $BUILD_DIR"
cmake --build "$BUILD_DIR" -j "$(nproc)" --target "${BINARIES[@]}" >/dev/null ||
  fail "building ${BINARIES[*]} failed (cmake --build $BUILD_DIR --target ${BINARIES[*]})"

# --- the "image" ---------------------------------------------------------------------------------
work=$(mktemp -d "${TMPDIR:-/tmp}/shipctl-image-test.XXXXXX")
root="$work/rootfs"
server_pid=""
cleanup() {
  local rc=$?
  if [[ -n "$server_pid" ]] && kill -0 "$server_pid" 2>/dev/null; then
    kill -KILL "$server_pid" 2>/dev/null || true
  fi
  umount "$root/sys" 2>/dev/null || true
  umount "$root/proc" 2>/dev/null || true
  if grep -q " $root/" /proc/self/mountinfo; then
    echo "image-test: $root still has mounts; not removing $work" >&2
  else
    rm -rf "$work"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mkdir "$root"
tar -C "$root" -xf "$tarball"
# What deploy/Dockerfile installs: the runtime component, under /usr/local.
DESTDIR="$root" cmake --install "$BUILD_DIR" --prefix /usr/local --component runtime >/dev/null ||
  fail "cmake --install $BUILD_DIR --component runtime failed"
for b in "${BINARIES[@]}"; do
  [[ -x "$root/usr/local/bin/$b" ]] || fail "$b was not installed by cmake --install"
done
[[ -f "$root/usr/local/share/shipctl/scenarios/paper.textproto" ]] ||
  fail "the scenarios were not installed by cmake --install"
mount -t proc proc "$root/proc"
mount -t sysfs -o ro sysfs "$root/sys"

as_user() { chroot --userspec="$SHIPCTL_UID:$SHIPCTL_UID" "$root" "$@"; }

# 1. Every library resolves inside the image.
for b in "${BINARIES[@]}"; do
  if ! out=$(chroot "$root" ldd "/usr/local/bin/$b" 2>&1) || grep -q 'not found' <<<"$out"; then
    printf '%s\n' "$out" | grep -E 'not found|error' >&2 || true
    fail "$b: missing shared libraries in the image: add their packages to deploy/runtime-packages.txt"
  fi
done
log "ldd: all libraries of ${BINARIES[*]} resolve"

# 2. ship_server as the non-root user on a free loopback port.
# chroot execs ship_server in place, so $! is the server's pid (a shell function would add a
# subshell in between).
chroot --userspec="$SHIPCTL_UID:$SHIPCTL_UID" "$root" /usr/local/bin/ship_server \
  --listen=127.0.0.1:0 --port_file=/tmp/ship_server.port --drain_deadline_s="$DRAIN_DEADLINE_S" \
  >"$work/server.log" 2>&1 &
server_pid=$!
server_log() { sed 's/^/  ship_server| /' "$work/server.log" >&2; }
for _ in $(seq 1 300); do
  [[ -s "$root/tmp/ship_server.port" ]] && break
  kill -0 "$server_pid" 2>/dev/null || { server_log; fail "ship_server exited during start-up"; }
  sleep 0.1
done
[[ -s "$root/tmp/ship_server.port" ]] || { server_log; fail "ship_server wrote no --port_file in 30 s"; }
addr=$(tr -d '[:space:]' <"$root/tmp/ship_server.port")
uid=$(awk '/^Uid:/ { print $2 }' "/proc/$server_pid/status")
[[ "$uid" == "$SHIPCTL_UID" ]] || fail "ship_server runs as uid $uid, not $SHIPCTL_UID"
log "ship_server: pid $server_pid, uid $uid, listening on $addr"

# 3. The health probe (as the HEALTHCHECK runs it).
serving=0
for _ in $(seq 1 50); do
  if as_user /usr/local/bin/ship_health_probe --server="$addr" >/dev/null 2>&1; then
    serving=1
    break
  fi
  sleep 0.2
done
((serving)) || { server_log; fail "ship_health_probe --server=$addr never reported SERVING"; }
log "ship_health_probe: SERVING"

# 4. A client creates a session from the paper scenario and steps it.
client() { as_user /usr/local/bin/ship_client --server="$addr" "$@"; }
created=$(client create --scenario=/usr/local/share/shipctl/scenarios/paper.textproto 2>&1) ||
  { printf '%s\n' "$created" >&2; fail "ship_client create failed"; }
session=$(sed -n -E 's/.*session[_ ]?id"?[[:space:]]*[:=][[:space:]]*"?([A-Za-z0-9._:-]+).*/\1/Ip' \
  <<<"$created" | head -1)
[[ -n "$session" ]] || { printf '%s\n' "$created" >&2; fail "no session id in ship_client create's output"; }
stepped=$(client step --session="$session" --seq=1 --t=0 --x=0 --y=0 --psi=0 2>&1) ||
  { printf '%s\n' "$stepped" >&2; fail "ship_client step failed"; }
grep -q 'applied' <<<"$stepped" || { printf '%s\n' "$stepped" >&2; fail "step reply has no applied input"; }
log "ship_client: session $session created and stepped"

# 5. The simulator against the server, as the compose file runs it (no plots: no Python here).
if ! sim_out=$(as_user /usr/local/bin/ship_sim --server="$addr" \
  --scenario=/usr/local/share/shipctl/scenarios/paper.textproto \
  --report_json=/tmp/paper_report.json --csv=/tmp/paper.csv --quiet 2>&1); then
  printf '%s\n' "$sim_out" >&2
  fail "ship_sim --server=$addr failed in the image"
fi
[[ -s "$root/tmp/paper_report.json" ]] || fail "ship_sim wrote no report"
log "ship_sim: paper scenario run against the server"

# 6. SIGTERM drains and the server exits 0.
kill -TERM "$server_pid"
deadline=$((SECONDS + DRAIN_DEADLINE_S + 15))
while kill -0 "$server_pid" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.1; done
if kill -0 "$server_pid" 2>/dev/null; then
  server_log
  fail "ship_server still running $((DRAIN_DEADLINE_S + 15)) s after SIGTERM"
fi
rc=0
wait "$server_pid" || rc=$?
server_pid=""
((rc == 0)) || { server_log; fail "ship_server exited $rc after SIGTERM (want 0)"; }
log "ship_server: SIGTERM -> drained, exit 0"
log "PASS (runtime image: $(echo $packages))"

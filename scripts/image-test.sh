#!/usr/bin/env bash
# The runtime-image test without Docker, and the Debian package's installation test.
#
# Both start from one Debian bookworm minbase root filesystem built with mmdebstrap (no docs, as
# debian:bookworm-slim; apt's package lists kept), each in a copy of its own.
#
# A. The image. Installs deploy/runtime-packages.txt with apt-get, the non-root user and the
# project's binaries as deploy/Dockerfile does (cmake --install --component runtime, /usr/local),
# and checks in a chroot that:
#   - every binary's shared libraries resolve (ldd: the runtime package list is complete),
#   - ship_server starts as the non-root user (uid 10001) on a free loopback port,
#   - ship_health_probe reports SERVING,
#   - ship_client can create a session from the paper scenario and step it,
#   - ship_sim runs the paper scenario against it (as deploy/docker-compose.yml does),
#   - SIGTERM drains the server and it exits 0.
#
# B. The package. Builds shipctl_<version>_amd64.deb with cpack (deploy/debian/cpack.cmake) and
# installs it with apt-get into the bare minbase (none of the runtime libraries), so apt must
# resolve every library from the package's Depends. Then checks the
# system user, the unit and its conffile, runs the unit's ExecStart as systemd would (systemd
# cannot run in a chroot: emulated below), probes it, runs ship_sim against it, stops it with
# SIGTERM (exit 0, the open session snapshotted in the state directory), and removes and purges
# the package.
#
#   scripts/image-test.sh             # binaries from build/ (built if missing)
#   BUILD_DIR=build-x scripts/image-test.sh
#
# Needs root, mmdebstrap, unshare, dpkg-shlibdeps and apt's package mirror (for apt-get in the
# chroots too). Without them it says so and exits 0, except under CI=true, where a missing
# prerequisite is a failure. The rootfs tarball is cached in ${SHIPCTL_CACHE_DIR:-~/.cache/shipctl}
# (keyed by the mirrors, rebuilt weekly), with the .debs apt-get downloads in the chroots.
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
for tool in mmdebstrap unshare chroot apt-cache apt-config cpack dpkg-deb dpkg-shlibdeps; do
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
# minbase (+ ca-certificates where a mirror is https), like debian:bookworm-slim without docs, man
# pages or locales, with apt's package lists kept (compressed) so that apt-get in the chroots
# resolves packages from the mirrors without downloading them all again.
cache_dir=${SHIPCTL_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/shipctl}
mkdir -p "$cache_dir"
base_include=()
if printf '%s\n' "${mirrors[@]}" | grep -q ' https://'; then base_include=(--include=ca-certificates); fi
key=$(printf '%s\n' "v3 minbase slim lists" "${base_include[@]}" "${mirrors[@]}" "${aptopts[@]}" |
  sha256sum | cut -c1-16)
tarball="$cache_dir/minbase-bookworm-$key.tar"
if [[ -f "$tarball" && -n $(find "$tarball" -mtime -7) ]]; then
  log "rootfs: cached $tarball"
else
  log "rootfs: mmdebstrap bookworm minbase${base_include[*]:+ + ca-certificates} from ${#mirrors[@]} apt source(s)"
  # Also the tarballs of earlier versions of this script (rootfs-bookworm-*: the image's packages).
  rm -f "$cache_dir"/minbase-bookworm-*.tar "$cache_dir"/minbase-bookworm-*.tar.tmp \
    "$cache_dir"/rootfs-bookworm-*.tar
  if ! mmdebstrap --mode=root --variant=minbase --format=tar "${base_include[@]}" "${aptopts[@]}" \
    --aptopt='Acquire::Languages "none"' --aptopt='Acquire::GzipIndexes "true"' \
    --skip=cleanup/apt/lists --dpkgopt=force-unsafe-io \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/doc/*' \
    --dpkgopt='path-include=/usr/share/doc/*/copyright' --dpkgopt='path-exclude=/usr/share/locale/*' \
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

# --- the project's binaries and the package ------------------------------------------------------
if [[ ! -f "$BUILD_DIR/CMakeCache.txt" ]]; then
  scripts/install-deps.sh --build
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-RelWithDebInfo}" >/dev/null
fi
log "build: ${BINARIES[*]} in $BUILD_DIR"
cmake --build "$BUILD_DIR" -j "$(nproc)" --target "${BINARIES[@]}" >/dev/null ||
  fail "building ${BINARIES[*]} failed (cmake --build $BUILD_DIR --target ${BINARIES[*]})"

work=$(mktemp -d "${TMPDIR:-/tmp}/shipctl-image-test.XXXXXX")
server_pid=""
cleanup() {
  local rc=$?
  if [[ -n "$server_pid" ]] && kill -0 "$server_pid" 2>/dev/null; then
    kill -KILL "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  # Every mount under $work, the deepest first.
  awk -v w="$work/" 'index($5, w) == 1 { print $5 }' /proc/self/mountinfo | sort -r |
    while read -r m; do umount "$m" 2>/dev/null || umount -l "$m" 2>/dev/null || true; done
  if grep -q " $work/" /proc/self/mountinfo; then
    echo "image-test: $work still has mounts; not removing it" >&2
  else
    rm -rf "$work"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# cpack (not the `package` target, which would build every target first): the runtime binaries
# just built, stripped, in the package deploy/debian/cpack.cmake describes.
version=$(sed -n -E 's/^project\(shipctl VERSION ([0-9.]+).*/\1/p' CMakeLists.txt)
[[ -n "$version" ]] || fail "no project(shipctl VERSION ...) in CMakeLists.txt"
deb_name="shipctl_${version}_amd64.deb"
(cd "$BUILD_DIR" && cpack -G DEB -B "$work/pkg") >"$work/cpack.log" 2>&1 ||
  { tail -20 "$work/cpack.log" >&2; fail "cpack -G DEB failed"; }
deb="$work/pkg/$deb_name"
[[ -f "$deb" ]] || { ls "$work/pkg" >&2; fail "cpack wrote no $deb_name"; }
log "cpack: $deb_name, $(du -h "$deb" | cut -f1); $(dpkg-deb -f "$deb" Depends)"

# --- the server checks both parts share ----------------------------------------------------------
server_log() { sed 's/^/  ship_server| /' "$work/server.log" >&2; }

# wait_for_port_file FILE: prints the address ship_server (pid $server_pid) wrote there.
wait_for_port_file() {
  for _ in $(seq 1 300); do
    [[ -s "$1" ]] && break
    kill -0 "$server_pid" 2>/dev/null || { server_log; fail "ship_server exited during start-up"; }
    sleep 0.1
  done
  [[ -s "$1" ]] || { server_log; fail "ship_server wrote no --port_file in 30 s"; }
  tr -d '[:space:]' <"$1"
}

# wait_serving ROOT USER PROBE ADDR: the health probe (as the HEALTHCHECK runs it) says SERVING.
wait_serving() {
  for _ in $(seq 1 50); do
    if chroot --userspec="$2:$2" "$1" "$3" --server="$4" >/dev/null 2>&1; then return 0; fi
    sleep 0.2
  done
  server_log
  fail "$3 --server=$4 never reported SERVING"
}

# stop_server: SIGTERM drains the server and it exits 0.
stop_server() {
  kill -TERM "$server_pid"
  local deadline=$((SECONDS + DRAIN_DEADLINE_S + 15)) rc=0
  while kill -0 "$server_pid" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.1; done
  if kill -0 "$server_pid" 2>/dev/null; then
    server_log
    fail "ship_server still running $((DRAIN_DEADLINE_S + 15)) s after SIGTERM"
  fi
  wait "$server_pid" || rc=$?
  server_pid=""
  ((rc == 0)) || { server_log; fail "ship_server exited $rc after SIGTERM (want 0)"; }
}

# new_root DIR: a copy of the rootfs with /proc, /sys, the host's DNS, apt's download cache (kept
# across runs) and fresh package lists.
mkdir -p "$cache_dir/archives/partial"
new_root() {
  mkdir "$1"
  tar -C "$1" -xf "$tarball"
  cp -L /etc/resolv.conf "$1/etc/resolv.conf" 2>/dev/null || true
  mount -t proc proc "$1/proc"
  mount -t sysfs -o ro sysfs "$1/sys"
  mount --bind "$cache_dir/archives" "$1/var/cache/apt/archives"
  chroot "$1" apt-get update >"$work/apt.log" 2>&1 || { tail -20 "$work/apt.log" >&2; fail "apt-get update failed in $1"; }
}
# apt_install ROOT ARGS...: apt-get install -y --no-install-recommends ARGS in ROOT.
apt_install() {
  local r=$1
  shift
  if ! chroot "$r" env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
    "$@" >>"$work/apt.log" 2>&1; then
    tail -30 "$work/apt.log" >&2
    if grep -qiE 'Could not resolve|Temporary failure|Unable to connect' "$work/apt.log"; then
      skip "apt-get in the chroot could not reach the package mirror"
    fi
    fail "apt-get install $* failed"
  fi
  chroot "$r" apt-get autoclean >/dev/null 2>&1 || true
}

# ==== A. the image: what deploy/Dockerfile installs =============================================
root="$work/image"
new_root "$root"
# shellcheck disable=SC2086 # one package a word
apt_install "$root" $packages
chroot "$root" groupadd --gid "$SHIPCTL_UID" shipctl
chroot "$root" useradd --uid "$SHIPCTL_UID" --gid "$SHIPCTL_UID" --no-create-home \
  --home-dir /nonexistent --shell /usr/sbin/nologin shipctl
log "A image: $(echo $packages) installed, user shipctl ($SHIPCTL_UID)"
DESTDIR="$root" cmake --install "$BUILD_DIR" --prefix /usr/local --component runtime >/dev/null ||
  fail "cmake --install $BUILD_DIR --component runtime failed"
for b in "${BINARIES[@]}"; do
  [[ -x "$root/usr/local/bin/$b" ]] || fail "$b was not installed by cmake --install"
done
[[ -f "$root/usr/local/share/shipctl/scenarios/paper.textproto" ]] ||
  fail "the scenarios were not installed by cmake --install"

as_user() { chroot --userspec="$SHIPCTL_UID:$SHIPCTL_UID" "$root" "$@"; }

# 1. Every library resolves inside the image.
for b in "${BINARIES[@]}"; do
  if ! out=$(chroot "$root" ldd "/usr/local/bin/$b" 2>&1) || grep -q 'not found' <<<"$out"; then
    printf '%s\n' "$out" | grep -E 'not found|error' >&2 || true
    fail "$b: missing shared libraries in the image: add their packages to deploy/runtime-packages.txt"
  fi
done
log "A ldd: all libraries of ${BINARIES[*]} resolve"

# 2. ship_server as the non-root user on a free loopback port.
# chroot execs ship_server in place, so $! is the server's pid (a shell function would add a
# subshell in between).
chroot --userspec="$SHIPCTL_UID:$SHIPCTL_UID" "$root" /usr/local/bin/ship_server \
  --listen=127.0.0.1:0 --port_file=/tmp/ship_server.port --drain_deadline_s="$DRAIN_DEADLINE_S" \
  >"$work/server.log" 2>&1 &
server_pid=$!
addr=$(wait_for_port_file "$root/tmp/ship_server.port")
uid=$(awk '/^Uid:/ { print $2 }' "/proc/$server_pid/status")
[[ "$uid" == "$SHIPCTL_UID" ]] || fail "ship_server runs as uid $uid, not $SHIPCTL_UID"
log "A ship_server: pid $server_pid, uid $uid, listening on $addr"

# 3. The health probe (as the HEALTHCHECK runs it).
wait_serving "$root" "$SHIPCTL_UID" /usr/local/bin/ship_health_probe "$addr"
log "A ship_health_probe: SERVING"

# 4. A client creates a session from the paper scenario and steps it.
client() { as_user /usr/local/bin/ship_client --server="$addr" "$@"; }
created=$(client create --scenario=/usr/local/share/shipctl/scenarios/paper.textproto 2>&1) ||
  { printf '%s\n' "$created" >&2; fail "ship_client create failed"; }
session_id() {
  sed -n -E 's/.*session[_ ]?id"?[[:space:]]*[:=][[:space:]]*"?([A-Za-z0-9._:-]+).*/\1/Ip' <<<"$1" |
    head -1
}
session=$(session_id "$created")
[[ -n "$session" ]] || { printf '%s\n' "$created" >&2; fail "no session id in ship_client create's output"; }
stepped=$(client step --session="$session" --seq=1 --t=0 --x=0 --y=0 --psi=0 2>&1) ||
  { printf '%s\n' "$stepped" >&2; fail "ship_client step failed"; }
grep -q 'applied' <<<"$stepped" || { printf '%s\n' "$stepped" >&2; fail "step reply has no applied input"; }
log "A ship_client: session $session created and stepped"

# 5. The simulator against the server, as the compose file runs it (no plots: no Python here).
if ! sim_out=$(as_user /usr/local/bin/ship_sim --server="$addr" \
  --scenario=/usr/local/share/shipctl/scenarios/paper.textproto \
  --report_json=/tmp/paper_report.json --csv=/tmp/paper.csv --quiet 2>&1); then
  printf '%s\n' "$sim_out" >&2
  fail "ship_sim --server=$addr failed in the image"
fi
[[ -s "$root/tmp/paper_report.json" ]] || fail "ship_sim wrote no report"
log "A ship_sim: paper scenario run against the server"

# 6. SIGTERM drains and the server exits 0.
stop_server
log "A ship_server: SIGTERM -> drained, exit 0"

# ==== B. the Debian package, installed with apt on a bare system ================================
broot="$work/bare"
new_root "$broot"
in_bare() { chroot "$broot" env DEBIAN_FRONTEND=noninteractive "$@"; }
bare_installed() { in_bare dpkg-query -W -f='${db:Status-Status}' "$1" 2>/dev/null | grep -qx installed; }
# The system must lack what the package has to bring in, or the check proves nothing.
for p in libgrpc++1.51 libprotobuf32 libabsl20220623; do
  ! bare_installed "$p" || fail "the bare rootfs already has $p"
done

# 1. apt-get installs the .deb and everything its Depends name.
cp "$deb" "$broot/tmp/$deb_name"
chmod 644 "$broot/tmp/$deb_name"
apt_install "$broot" "/tmp/$deb_name"
bare_installed shipctl || fail "apt-get install left shipctl not installed"
log "B apt-get install: $deb_name and $(grep -cE '^Setting up ' "$work/apt.log") package(s) set up"
for b in "${BINARIES[@]}"; do
  if ! out=$(chroot "$broot" ldd "/usr/bin/$b" 2>&1) || grep -q 'not found' <<<"$out"; then
    printf '%s\n' "$out" | grep -E 'not found|error' >&2 || true
    fail "/usr/bin/$b: libraries apt did not install: Depends of $deb_name is incomplete"
  fi
done
chroot "$broot" /usr/bin/ship_identify --version >/dev/null || fail "ship_identify --version failed"
[[ -f "$broot/usr/share/shipctl/scenarios/paper.textproto" ]] || fail "$deb_name has no scenarios"
[[ -f "$broot/usr/share/doc/shipctl/copyright" ]] || fail "$deb_name has no copyright file"

# 2. The user, the unit and its settings file (a conffile); nothing was started.
IFS=: read -r _ _ svc_uid _ _ svc_home svc_shell < <(in_bare getent passwd shipctl) ||
  fail "postinst created no user shipctl"
((svc_uid < 1000)) || fail "shipctl is uid $svc_uid, not a system user"
[[ "$svc_shell" == /usr/sbin/nologin && "$svc_home" == /nonexistent ]] ||
  fail "user shipctl: shell $svc_shell, home $svc_home (want /usr/sbin/nologin, /nonexistent)"
unit=/usr/lib/systemd/system/ship_server.service
[[ -f "$broot$unit" ]] || fail "$deb_name installed no $unit"
[[ -f "$broot/etc/default/shipctl" ]] || fail "$deb_name installed no /etc/default/shipctl"
in_bare dpkg-query -W -f='${Conffiles}' shipctl | grep -q '^ /etc/default/shipctl ' ||
  fail "/etc/default/shipctl is not a conffile"
if [[ -x "$broot/usr/bin/deb-systemd-helper" ]]; then
  [[ -L "$broot/etc/systemd/system/multi-user.target.wants/ship_server.service" ]] ||
    fail "postinst did not enable ship_server.service"
fi
for p in /proc/[0-9]*; do
  if [[ $(readlink "$p/root" 2>/dev/null) == "$broot" ]]; then
    fail "a process runs in the chroot after the installation: $(tr '\0' ' ' <"$p/cmdline")"
  fi
done
log "B user shipctl (uid $svc_uid, $svc_shell), $unit and the conffile /etc/default/shipctl; nothing started"

# 3. The unit, run as systemd would. systemd cannot run in a chroot, so this emulates the
# directives the unit uses: Environment= then EnvironmentFile= (later assignments win), ExecStart=
# with ${VAR} (one argument) and $VAR (split at spaces), User=/Group= with NoNewPrivileges= and
# the empty CapabilityBoundingSet= (setpriv), StateDirectory=, WorkingDirectory=, UMask=,
# ProtectSystem=strict (the root read-only but for the state directory), PrivateTmp= and
# ProtectHome= (tmpfs), in a mount namespace of the server's own. Not emulated: the seccomp and
# namespace filters (SystemCallFilter=, RestrictAddressFamilies=, RestrictNamespaces=,
# MemoryDenyWriteExecute=) and the Protect{Kernel*,Clock,ControlGroups,Proc}= settings.
unit_values() {  # KEY: every value of KEY in [Service], in order
  awk -v k="$1" '/^\[/ { s = ($0 == "[Service]") } s && index($0, k "=") == 1 {
    print substr($0, length(k) + 2) }' "$broot$unit"
}
unit_value() { unit_values "$1" | tail -1; }
expect_unit() {
  [[ "$(unit_value "$1")" == "$2" ]] || fail "$unit: $1=$(unit_value "$1"), the emulation expects '$2'"
}
expect_unit User shipctl
expect_unit Group shipctl
expect_unit NoNewPrivileges yes
expect_unit CapabilityBoundingSet ""
expect_unit ProtectSystem strict
expect_unit PrivateTmp yes
expect_unit ProtectHome yes
expect_unit KillSignal SIGTERM
declare -A unit_env=()
set_unit_env() {
  [[ "$1" =~ ^[A-Za-z_][A-Za-z0-9_]*=(.*)$ ]] || fail "$unit: bad assignment '$1'"
  local value=${1#*=}
  if [[ "$value" =~ ^\"(.*)\"$ || "$value" =~ ^\'(.*)\'$ ]]; then value=${BASH_REMATCH[1]}; fi
  unit_env[${1%%=*}]=$value
}
while read -r -a assignments; do
  for a in "${assignments[@]}"; do set_unit_env "$a"; done
done < <(unit_values Environment)
env_file=$(unit_value EnvironmentFile)
# The stop timeout covers the default drain, and the settings file's commented defaults are the
# unit's.
timeout_stop=$(unit_value TimeoutStopSec)
drain_default=${unit_env[SHIPCTL_DRAIN_DEADLINE_S]:-}
[[ "$timeout_stop" =~ ^[0-9]+$ && "$drain_default" =~ ^[0-9]+$ ]] && ((timeout_stop > drain_default)) ||
  fail "$unit: TimeoutStopSec=$timeout_stop must exceed the drain deadline ($drain_default s)"
while IFS= read -r line; do
  [[ "$line" =~ ^#(SHIPCTL_[A-Z_]+)=(.*)$ ]] || continue
  [[ "${unit_env[${BASH_REMATCH[1]}]-unset}" == "${BASH_REMATCH[2]}" ]] ||
    fail "/etc/default/shipctl: '$line', but the unit's default is '${unit_env[${BASH_REMATCH[1]}]-unset}'"
done <"$broot${env_file#-}"
# Where this machine has systemd's units and systemd-analyze, the unit must verify cleanly (its
# targets exist, ExecStart is executable, no unknown directive: those only warn).
if command -v systemd-analyze >/dev/null && [[ -f /lib/systemd/system/multi-user.target ]]; then
  vroot="$work/verify"
  mkdir -p "$vroot/usr/lib/systemd/system" "$vroot/usr/bin"
  cp -a /lib/systemd/system/. "$vroot/usr/lib/systemd/system/"
  cp "$broot$unit" "$vroot$unit"
  cp "$broot/usr/bin/ship_server" "$vroot/usr/bin/"
  if ! out=$(systemd-analyze verify --root="$vroot" "$unit" 2>&1) || [[ -n "$out" ]]; then
    printf '%s\n' "$out" >&2
    fail "systemd-analyze verify $unit"
  fi
  log "B systemd-analyze verify $unit: clean"
else
  log "B systemd-analyze or systemd's units missing on this machine: $unit not verified"
fi

# The administrator's settings, as /etc/default/shipctl's comments describe: a free loopback port
# announced in the state directory (/tmp is the server's own), a drain deadline that fits this
# test; the state directory stays the default, /var/lib/shipctl.
cat >>"$broot${env_file#-}" <<SETTINGS
SHIPCTL_LISTEN=127.0.0.1:0
SHIPCTL_METRICS_LISTEN=127.0.0.1:0
SHIPCTL_DRAIN_DEADLINE_S=$DRAIN_DEADLINE_S
SHIPCTL_OPTS="--port_file=/var/lib/shipctl/ship_server.port"
SETTINGS
if [[ -f "$broot${env_file#-}" ]]; then
  while IFS= read -r line; do
    [[ "$line" =~ ^[[:space:]]*([A-Za-z_][A-Za-z0-9_]*=.*)$ ]] && set_unit_env "${BASH_REMATCH[1]}"
  done <"$broot${env_file#-}"
elif [[ "$env_file" != -* ]]; then
  fail "$unit: EnvironmentFile $env_file does not exist"
fi
read -r -a exec_words <<<"$(unit_value ExecStart)"
argv=()
for w in "${exec_words[@]}"; do
  if [[ "$w" =~ ^\$([A-Za-z_][A-Za-z0-9_]*)$ ]]; then
    read -r -a split <<<"${unit_env[${BASH_REMATCH[1]}]:-}"
    argv+=("${split[@]}")
    continue
  fi
  for name in "${!unit_env[@]}"; do w=${w//"\${$name}"/"${unit_env[$name]}"}; done
  [[ "$w" != *'$'* ]] || fail "$unit: ExecStart word '$w' names a variable the unit does not set"
  argv+=("$w")
done
env_args=()
for name in "${!unit_env[@]}"; do env_args+=("$name=${unit_env[$name]}"); done
state_dir=/var/lib/$(unit_value StateDirectory)
install -d -m "$(unit_value StateDirectoryMode)" "$broot$state_dir"
chroot "$broot" chown shipctl:shipctl "$state_dir"
port_file="$broot$state_dir/ship_server.port"
log "B ExecStart as $(unit_value User): ${argv[*]}"

# unshare, sh, chroot, sh, env and setpriv each exec the next, so $! is the server's pid.
unshare --mount --propagation private -- /bin/sh -ec '
  r=$1 state=$2
  shift 2
  mount --rbind "$r" "$r"
  mount --bind "$r$state" "$r$state"
  mount -t tmpfs -o mode=1777,nosuid,nodev tmpfs "$r/tmp"
  for d in home root; do mount -t tmpfs -o ro,mode=000 tmpfs "$r/$d"; done
  mount -o remount,bind,ro "$r"
  exec chroot "$r" "$@"' sh "$broot" "$state_dir" \
  /bin/sh -c 'cd "$1" && umask "$2" && shift 2 && exec "$@"' sh \
  "$(unit_value WorkingDirectory)" "$(unit_value UMask)" \
  /usr/bin/env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
  HOME="$svc_home" USER=shipctl LOGNAME=shipctl SHELL="$svc_shell" STATE_DIRECTORY="$state_dir" \
  "${env_args[@]}" \
  /usr/bin/setpriv --reuid=shipctl --regid=shipctl --init-groups --no-new-privs \
  --bounding-set=-all --inh-caps=-all -- "${argv[@]}" >"$work/server.log" 2>&1 &
server_pid=$!
addr=$(wait_for_port_file "$port_file")
status=$(cat "/proc/$server_pid/status")
uid=$(awk '/^Uid:/ { print $2 }' <<<"$status")
[[ "$uid" == "$svc_uid" ]] || fail "the unit's ship_server runs as uid $uid, not shipctl's $svc_uid"
grep -qE '^NoNewPrivs:[[:space:]]+1$' <<<"$status" || fail "ship_server runs without NoNewPrivs"
grep -qE '^CapBnd:[[:space:]]+0+$' <<<"$status" || fail "ship_server's capability bounding set is not empty"
log "B ship_server: pid $server_pid, uid $uid (shipctl), no capabilities, listening on $addr"

wait_serving "$broot" shipctl /usr/bin/ship_health_probe "$addr"
log "B ship_health_probe: SERVING"

# 4. A session left open (snapshotted at the drain) and a ship_sim run from the package's scenarios.
created=$(chroot --userspec=shipctl:shipctl "$broot" /usr/bin/ship_client --server="$addr" create \
  --scenario=/usr/share/shipctl/scenarios/paper.textproto 2>&1) ||
  { printf '%s\n' "$created" >&2; fail "ship_client create failed"; }
session=$(session_id "$created")
[[ -n "$session" ]] || { printf '%s\n' "$created" >&2; fail "no session id in ship_client create's output"; }
if ! sim_out=$(chroot --userspec=shipctl:shipctl "$broot" /usr/bin/ship_sim --server="$addr" \
  --scenario=/usr/share/shipctl/scenarios/paper.textproto \
  --report_json=/tmp/paper_report.json --quiet 2>&1); then
  printf '%s\n' "$sim_out" >&2
  fail "ship_sim --server=$addr failed against the unit's server"
fi
[[ -s "$broot/tmp/paper_report.json" ]] || fail "ship_sim wrote no report"
log "B ship_sim: paper scenario from /usr/share/shipctl/scenarios run against the server"

# 5. SIGTERM (KillSignal=) drains, exits 0 and leaves the open session in the state directory.
stop_server
snapshot="$broot$state_dir/$session.snapshot"
[[ -s "$snapshot" ]] || { ls -la "$broot$state_dir" >&2; fail "no snapshot of session $session in $state_dir"; }
[[ $(stat -c %u "$snapshot") == "$svc_uid" ]] || fail "$snapshot is not owned by shipctl"
log "B ship_server: SIGTERM -> drained, exit 0; session $session snapshotted in $state_dir"

# 6. Removal keeps the conffile and the user; purge removes both files and the state.
in_bare apt-get remove -y shipctl >>"$work/apt.log" 2>&1 || { tail -20 "$work/apt.log" >&2; fail "apt-get remove shipctl failed"; }
for f in /usr/bin/ship_server "$unit"; do
  [[ ! -e "$broot$f" ]] || fail "apt-get remove left $f"
done
[[ -f "$broot/etc/default/shipctl" ]] || fail "apt-get remove deleted the conffile /etc/default/shipctl"
in_bare apt-get purge -y shipctl >>"$work/apt.log" 2>&1 || { tail -20 "$work/apt.log" >&2; fail "apt-get purge shipctl failed"; }
for f in /etc/default/shipctl "$state_dir"; do
  [[ ! -e "$broot$f" ]] || fail "apt-get purge left $f"
done
in_bare getent passwd shipctl >/dev/null || fail "removing the package removed the user shipctl"
log "B apt-get remove, purge: files gone, user shipctl kept"
log "PASS (runtime image: $(echo $packages); $deb_name installed with apt on minbase)"

#!/usr/bin/env bash
# The installed package is usable by another project: `cmake --install` of this
# build into a fresh prefix, then examples/client (a separate CMake project:
# find_package(shipctl), shipctl::client) configured and built against that
# prefix alone, and run against the installed ship_server on a free loopback port.
#   run_install_consumer_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$2
work=$(mktemp -d)
pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
prefix=$work/prefix
cmake --install "$build" --prefix "$prefix" >"$work/install.log" || { cat "$work/install.log"; exit 1; }
for f in bin/ship_server bin/ship_sim bin/ship_client include/shipctl/client/ship_control_client.h \
    include/shipctl/shipctl/v1/control_service.grpc.pb.h lib/cmake/shipctl/shipctlConfig.cmake \
    share/shipctl/proto/shipctl/v1/control_service.proto share/shipctl/scenarios/paper.textproto; do
  [[ -e $prefix/$f ]] || { echo "not installed: $f"; exit 1; }
done
# Nothing outside the prefix (the Debian package's /etc/default/shipctl is cpack's alone).
outside=$(grep -v "^$prefix/" "$build/install_manifest.txt" || true)
[[ -z $outside ]] || { echo "installed outside --prefix $prefix:"; echo "$outside"; exit 1; }
# The consumer sees the install prefix only (not this build tree).
cmake -S "$src/examples/client" -B "$work/consumer" -G Ninja -DCMAKE_PREFIX_PATH="$prefix" \
  -DCMAKE_BUILD_TYPE=Release >"$work/configure.log" 2>&1 || { cat "$work/configure.log"; exit 1; }
cmake --build "$work/consumer" >"$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
if grep -q -- "-I$build\|-I$src" "$work/consumer/build.ninja"; then
  echo "the consumer reached into the source or build tree"; exit 1
fi
server_bin=$prefix/bin/ship_server
source "$src/tests/testing/server.sh"
start_server server 127.0.0.1:0
out=$("$work/consumer/example_client" "$server_addr")
echo "$out"
[[ $(grep -c "surge .* N  yaw .* N m" <<<"$out") == 10 ]] || { echo "expected 10 steps"; exit 1; }

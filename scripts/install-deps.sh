#!/usr/bin/env bash
# The single list of Debian packages shipctl needs to build, test and run.
# Used by scripts/test.sh, scripts/demo.sh, .ci/run and deploy/Dockerfile.
# Idempotent: when everything is installed it only runs dpkg-query and exits.
#
#   scripts/install-deps.sh            build + test + runtime packages
#   scripts/install-deps.sh --build    only what the Docker builder stage needs
set -euo pipefail

build_pkgs=(
  build-essential cmake ninja-build pkg-config git
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libabsl-dev libeigen3-dev prometheus-cpp-dev libcivetweb-dev libhiredis-dev libspdlog-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
)
test_pkgs=(
  clang libclang-rt-dev
  python3 python3-grpcio python3-protobuf python3-numpy python3-matplotlib
  # the shipctl Python package: offline venv install and its pytest suite (python_package_*)
  python3-venv python3-pip python3-setuptools python3-wheel python3-pytest
  mmdebstrap tini openssl
  python3-yaml haproxy redis-server
  prometheus  # promtool: tests/run_metrics_contract_test.sh
  chromium    # headless: tests/run_live_view_browser_test.py
)

pkgs=("${build_pkgs[@]}")
if [[ "${1:-}" != "--build" ]]; then
  pkgs+=("${test_pkgs[@]}")
fi

missing=()
for p in "${pkgs[@]}"; do
  status=$(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "installed" ]] || missing+=("$p")
done

if ((${#missing[@]} == 0)); then
  exit 0
fi

echo "install-deps: installing ${missing[*]}" >&2
SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null

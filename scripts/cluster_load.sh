#!/usr/bin/env bash
# Load through haproxy on three replicas sharing a Redis session store, against one memory-only
# ship_server and against one ship_server with the store (bench/cluster_load.py): ship_load's
# errors and p50/p99, and server CPU per step. Not part of CI (heavy).
#   scripts/cluster_load.sh                    # 1000 sessions x 10 Hz, 30 s each, on build/
#   BUILD_DIR=build-x scripts/cluster_load.sh --sessions=200 --mode=unary
#   scripts/cluster_load.sh --server_flags=--threads=16
# With the store a step waits for Redis's fsync (appendfsync always): without --threads, stream
# steps run on gRPC's few threads and a replica tops out near 1/fsync-time steps a second.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
cmake --build "$BUILD_DIR" --target ship_server ship_sim ship_load >/dev/null
exec /usr/bin/python3 bench/cluster_load.py --build_dir="$BUILD_DIR" "$@"

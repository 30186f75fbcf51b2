#!/bin/bash
# The build's layering, checked from the sources (CTest layers_are_respected):
#   control/   the math: Eigen, absl (status, strings, types) and the C++ standard library
#              without its I/O headers; nothing from any other layer, no protobuf, no gRPC.
#   config/    + protobuf messages of the API (shipctl/v1/*.pb.h); no gRPC, no session/, server/.
#   session/   + config/; no gRPC, no server/.
#   sim/, bench/  never server/.
# Usage: tests/check_layers.sh SOURCE_DIR. Prints each violation; exit 1 if there is one.
set -uo pipefail
root=${1:?usage: check_layers.sh SOURCE_DIR}
cd "$root" || exit 2
violations=0
report() { echo "layer violation: $1: $2"; violations=$((violations + 1)); }

# Standard headers that do I/O (or spawn it): not for control/.
io_std='iostream|fstream|sstream|istream|ostream|iomanip|cstdio|stdio\.h|filesystem|syncstream|print|thread|future'
grpc='grpcpp/|grpc/|\.grpc\.pb\.h'

# includes FILE: one "line:header" per #include (quotes or angle brackets kept).
includes() { grep -nE '^\s*#\s*include' "$1" | sed -E 's/^([0-9]+):\s*#\s*include\s*/\1:/'; }

check_dir() {  # check_dir DIR RULE
  local dir=$1 rule=$2 f line header
  [[ -d $dir ]] || return 0
  while IFS= read -r -d '' f; do
    while IFS= read -r line; do
      header=${line#*:}
      case $rule in
        control)
          if [[ $header == \"* ]]; then
            [[ $header =~ ^\"(control/|absl/(status|strings|types|base|numeric|container|algorithm|meta|utility)/) ]] ||
              report "$f:${line%%:*}" "control/ includes $header (only control/, Eigen, absl and the standard library)"
          elif [[ $header =~ ^\<($io_std)\> ]]; then
            report "$f:${line%%:*}" "control/ includes the I/O header $header"
          elif [[ $header =~ ^\<(google/|grpc|absl/(flags|log|debugging)) ]]; then
            report "$f:${line%%:*}" "control/ includes $header"
          fi ;;
        config)
          [[ $header =~ $grpc|\"(session|server|sim|bench|client)/ ]] &&
            report "$f:${line%%:*}" "config/ includes $header (no gRPC and no layer above it)" ;;
        session)
          [[ $header =~ $grpc|\"(server|sim|bench|client)/ ]] &&
            report "$f:${line%%:*}" "session/ includes $header (no gRPC and no layer above it)" ;;
        no_server)
          [[ $header =~ \"server/ ]] && report "$f:${line%%:*}" "$dir/ includes $header (never server/)" ;;
      esac
    done < <(includes "$f")
  done < <(find "$dir" -type f \( -name '*.h' -o -name '*.cc' \) -print0)
}

check_dir control control
check_dir config config
check_dir session session
check_dir sim no_server
check_dir bench no_server

if ((violations > 0)); then
  echo "$violations layer violation(s)"
  exit 1
fi
echo "layers respected"

#!/bin/bash
# The layer check must catch what it is for: a tree with one violation of each rule
# must fail with exactly those violations, and the same tree without them must pass.
set -euo pipefail
check=${1:?usage: run_layers_canary_test.sh CHECK_LAYERS_SH}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp"/{control,config,session,sim,bench}
printf '#include <cmath>\n#include "absl/status/status.h"\n#include <Eigen/Core>\n' >"$tmp/control/ok.h"
printf '#include "shipctl/v1/types.pb.h"\n#include "control/ok.h"\n' >"$tmp/config/ok.cc"
printf '#include "config/ok.h"\n' >"$tmp/session/ok.cc"
printf '#include "control/ok.h"\n#include "config/ok.h"\n' >"$tmp/sim/ok.cc"
printf '#include "session/ok.h"\n' >"$tmp/bench/ok.cc"
out=$("$check" "$tmp") || { echo "a clean tree failed: $out"; exit 1; }

printf '#include <fstream>\n' >"$tmp/control/io.cc"
printf '#include "shipctl/v1/types.pb.h"\n' >"$tmp/control/proto.h"
printf '#include <grpcpp/grpcpp.h>\n' >"$tmp/config/rpc.cc"
printf '#include "server/service/session_manager.h"\n' >"$tmp/session/up.cc"
printf '#include "server/service/session_manager.h"\n' >"$tmp/sim/up.cc"
printf '  #  include "server/session/session.h"\n' >"$tmp/bench/up.h"
if out=$("$check" "$tmp"); then echo "violations passed: $out"; exit 1; fi
n=$(grep -c '^layer violation' <<<"$out")
[[ $n -eq 6 ]] || { echo "expected 6 violations, got $n:"; echo "$out"; exit 1; }
echo "the layer check catches all 6 planted violations"

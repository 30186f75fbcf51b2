#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz, clang + ASan + UBSan + LeakSanitizer) in build-fuzz/
# and runs each for a bounded time over a copy of its seed corpus (tests/fuzz/README.md).
#
#   scripts/fuzz.sh                        every target, FUZZ_SECONDS (60) each
#   FUZZ_SECONDS=600 scripts/fuzz.sh step_fuzzer
#   scripts/fuzz.sh --repro FILE...        run a saved input once per file (no fuzzing)
#   scripts/fuzz.sh --write-seeds          regenerate corpus/step/ and scenario.dict
#
# Exits non-zero when a target crashes, leaks, times out (-timeout=10), exceeds its memory
# (-rss_limit_mb=2048) or any sanitizer reports; the input that did it is kept under
# build-fuzz/fuzz-run/<target>/ and the script prints how to reproduce it. Re-runnable: each
# run starts again from the seed corpus in the repo, which it never writes to.
# Env: FUZZ_SECONDS, BUILD_DIR (build-fuzz), FUZZ_JOBS (build parallelism, default nproc).
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$PWD
BUILD_DIR=${BUILD_DIR:-build-fuzz}
FUZZ_SECONDS=${FUZZ_SECONDS:-60}
ALL_TARGETS=(step_fuzzer scenario_fuzzer)

mode=fuzz
targets=()
repro=()
case "${1:-}" in
  --write-seeds) mode=seeds ;;
  --repro)
    mode=repro
    shift
    repro=("$@")
    ((${#repro[@]} > 0)) || { echo "fuzz: --repro needs input files" >&2; exit 2; }
    ;;
  -h | --help)
    sed -n '2,15p' "$0"
    exit 0
    ;;
  *) targets=("$@") ;;
esac
((${#targets[@]} > 0)) || targets=("${ALL_TARGETS[@]}")
for t in "${targets[@]}"; do
  [[ " ${ALL_TARGETS[*]} " == *" $t "* ]] || { echo "fuzz: unknown target $t" >&2; exit 2; }
done

scripts/install-deps.sh
t0=$SECONDS
CC=clang CXX=clang++ cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSHIPCTL_SANITIZE=fuzzer -DSHIPCTL_FUZZ=ON >/dev/null
# Only the fuzz targets and the libraries they link, not the whole project.
build=("${targets[@]}")
[[ $mode == seeds ]] && build=(fuzz_write_seeds)
[[ $mode == repro ]] && build=("${ALL_TARGETS[@]}")
cmake --build "$BUILD_DIR" -j "${FUZZ_JOBS:-$(nproc)}" --target "${build[@]}"
bin=$BUILD_DIR/tests/fuzz
echo "fuzz: configured and built in $((SECONDS - t0)) s"

lsan=""
[[ -f tests/lsan.supp ]] && lsan="suppressions=$SRC/tests/lsan.supp:print_suppressions=0"
export ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:check_initialization_order=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
export LSAN_OPTIONS="$lsan"

if [[ $mode == seeds ]]; then
  # The generated seeds only: step-*.pb are inputs of past findings, kept as regression seeds.
  find tests/fuzz/corpus/step -name '*.pb' ! -name 'step-*.pb' -delete
  "$bin/fuzz_write_seeds" sim/scenarios tests/fuzz/corpus/step tests/fuzz/scenario.dict
  exit 0
fi

if [[ $mode == repro ]]; then
  rc=0
  for f in "${repro[@]}"; do
    # A crashes/ file's name starts with its target (step-..., scenario-...).
    case "$(basename "$f")" in
      scenario*) t=scenario_fuzzer ;;
      *) t=step_fuzzer ;;
    esac
    echo "fuzz: $t $f"
    SHIPCTL_FUZZ_VERBOSE=${SHIPCTL_FUZZ_VERBOSE:-1} "$bin/$t" -timeout=10 -rss_limit_mb=2048 "$f" \
      || rc=1
  done
  exit $rc
fi

run_dir=$BUILD_DIR/fuzz-run
failed=0
summaries=()
for t in "${targets[@]}"; do
  seeds=tests/fuzz/corpus/${t%_fuzzer}
  dir=$run_dir/$t
  rm -rf "$dir"
  mkdir -p "$dir/corpus"
  cp "$seeds"/* "$dir/corpus/"
  seed_count=$(find "$seeds" -type f | wc -l)
  extra=()
  [[ -f tests/fuzz/${t%_fuzzer}.dict ]] && extra+=("-dict=tests/fuzz/${t%_fuzzer}.dict")
  echo "fuzz: $t for ${FUZZ_SECONDS} s (log: $dir/log)"
  rc=0
  "$bin/$t" -max_total_time="$FUZZ_SECONDS" -timeout=10 -rss_limit_mb=2048 -detect_leaks=1 \
    -print_final_stats=1 -artifact_prefix="$dir/" "${extra[@]}" "$dir/corpus" >"$dir/log" 2>&1 ||
    rc=$?
  execs=$(sed -nE 's/^stat::number_of_executed_units: *([0-9]+).*/\1/p' "$dir/log" | tail -1)
  corpus=$(find "$dir/corpus" -type f | wc -l)
  artifacts=$(find "$dir" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'leak-*' \
    -o -name 'timeout-*' -o -name 'oom-*' -o -name 'slow-unit-*' \) | sort)
  # A sanitizer report without an artifact (e.g. at exit) fails too.
  report=$(grep -m1 -E '^SUMMARY: |runtime error:|ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)' \
    "$dir/log" || true)
  if ((rc != 0)) || [[ -n "$report" ]] || grep -qE '/(crash|leak|timeout|oom)-' <<<"$artifacts"; then
    failed=1
    line="fuzz: $t FAILED (exit $rc) after ${execs:-?} execs: ${report:-see log}"
    echo "$line"
    grep -m3 -E 'invariant violated|runtime error:|ERROR: ' "$dir/log" | sed 's/^/    /' || true
    for a in $artifacts; do
      echo "    input: $a"
      echo "    reproduce: scripts/fuzz.sh --repro $a   (or $bin/$t $a)"
    done
    echo "    log: $dir/log"
  else
    line="fuzz: $t OK, ${execs:-?} execs in ${FUZZ_SECONDS} s, corpus $seed_count -> $corpus inputs"
    echo "$line"
  fi
  summaries+=("$line")
done

echo
printf '%s\n' "${summaries[@]}"
exit $failed

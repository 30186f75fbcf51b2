# Sourced by the canary tests (tests/run_*_canary_test.sh), which show that a check catches
# what it is for. The caller defines `fresh` (a new copy of the checked files under $tmp) and
# `run` (the check on that copy, its output in $tmp/out), and may set canary_clean to a file
# holding the unchanged copy's output.
#   plant NAME EXPECTED COMMAND...   fresh copy, COMMAND plants the fault, then the check must
#                                    fail saying EXPECTED (grep -F), which canary_clean (if set)
#                                    does not say; counts the canaries caught in $canaries
canaries=0
canary_clean=
plant() {
  local name=$1 expect=$2
  shift 2
  fresh
  "$@"
  if run; then
    echo "canary '$name' passed the check:"; cat "$tmp/out"; exit 1
  fi
  if ! grep -qF -- "$expect" "$tmp/out"; then
    echo "canary '$name': the check failed without saying '$expect':"; cat "$tmp/out"; exit 1
  fi
  if [[ -n $canary_clean ]] && grep -qF -- "$expect" "$canary_clean"; then
    echo "canary '$name': the unchanged copy already says '$expect'"; exit 1
  fi
  canaries=$((canaries + 1))
}

#!/bin/bash
# One command-line check of a shipctl binary:
#   run_cli_check.sh EXPECTED_EXIT STDOUT_REGEX BINARY [ARGS...]
# Runs BINARY ARGS, fails unless it exits EXPECTED_EXIT and (when
# STDOUT_REGEX is not "-") its stdout matches the extended regex.
set -u
expected=$1 regex=$2
shift 2
out=$("$@" 2>/tmp/cli_check_err.$$)
rc=$?
err=$(cat /tmp/cli_check_err.$$)
rm -f /tmp/cli_check_err.$$
if [[ $rc -ne $expected ]]; then
  echo "FAIL: $* exited $rc, expected $expected" >&2
  echo "stdout: $out" >&2
  echo "stderr: $err" >&2
  exit 1
fi
if [[ $regex != - ]] && ! grep -Eq -- "$regex" <<<"$out"; then
  echo "FAIL: stdout of $* does not match /$regex/:" >&2
  echo "$out" >&2
  exit 1
fi
echo "ok: $* -> $rc"

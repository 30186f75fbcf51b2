#!/usr/bin/env bash
# Runs a command with the venv that the test python_package_install made (the shipctl
# package installed in it): `python` as the first word is that venv's interpreter; any other
# command gets it in $SHIPCTL_PYTHON.
#   run_shipctl_python.sh VENV_DIR python ARGS...  |  run_shipctl_python.sh VENV_DIR CMD ARGS...
# No venv: exit 77 (skip: python_package_install skipped for a missing prerequisite), or 1
# under CI=true.
set -euo pipefail
venv=$1
shift
python=$venv/bin/python
if [[ ! -x "$python" ]]; then
  echo "no shipctl venv at $venv (the test python_package_install makes it)" >&2
  [[ "${CI:-}" == true ]] && exit 1
  echo "SKIP"
  exit 77
fi
export SHIPCTL_PYTHON=$python
if [[ "$1" == python ]]; then
  shift
  exec "$python" "$@"
fi
exec "$@"

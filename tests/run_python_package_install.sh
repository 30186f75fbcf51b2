#!/usr/bin/env bash
# Installs the shipctl Python package (client/python) into a fresh venv, offline, the way
# its README says: Debian's python3, `venv --system-site-packages` (grpcio, protobuf,
# setuptools, wheel, numpy, pytest come from Debian's packages), `pip install --no-index
# --no-build-isolation`. No pip configuration is read, no proxy is set and, where this
# user may make one (root, as in CI), pip runs in a network namespace with no network:
# the install cannot reach an index. setuptools builds out of the source tree (its build/
# and egg-info directories go to WORK_DIR). Then checks that the installed package, with
# the stubs it generated, is what imports.
#   run_python_package_install.sh VENV_DIR WORK_DIR SOURCE_DIR
# Exit 77 (skip) when a prerequisite is missing, except under CI=true (then 1).
set -euo pipefail
venv=$(realpath -m "$1") work=$(realpath -m "$2") source_dir=$(realpath "$3")
python=/usr/bin/python3
t0=$SECONDS

rm -rf "$venv" "$work"
missing() {
  echo "missing prerequisite: $1 (scripts/install-deps.sh installs it)" >&2
  [[ "${CI:-}" == true ]] && exit 1
  echo "SKIP"
  exit 77
}
[[ -x $python ]] || missing "/usr/bin/python3"
for module in venv ensurepip setuptools wheel grpc google.protobuf numpy pytest; do
  "$python" -c "import $module" 2>/dev/null ||
    missing "Python module $module (python3-venv, python3-setuptools, python3-wheel, python3-grpcio, python3-protobuf, python3-numpy, python3-pytest)"
done
command -v protoc >/dev/null || missing "protoc (protobuf-compiler)"
command -v grpc_python_plugin >/dev/null || missing "grpc_python_plugin (protobuf-compiler-grpc)"

mkdir -p "$work"
"$python" -m venv --system-site-packages "$venv"
"$venv/bin/python" -m pip --version >/dev/null 2>&1 || missing "pip in a venv (python3-pip, python3-venv)"

# Out-of-tree build: setuptools reads this file besides the package's own configuration.
cat >"$work/setup.cfg" <<CFG
[build]
build_base = $work/build
[egg_info]
egg_base = $work
CFG
offline=()
if unshare --net true 2>/dev/null; then offline=(unshare --net); fi
# No proxy, and no pip setting but ours (PIP_FIND_LINKS and the like of this environment).
unset_env=()
for name in $(compgen -e); do
  [[ $name == PIP_* || ${name,,} == *_proxy ]] && unset_env+=(-u "$name")
done
env "${unset_env[@]}" \
  PIP_CONFIG_FILE=/dev/null PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
  DIST_EXTRA_CONFIG="$work/setup.cfg" \
  "${offline[@]}" "$venv/bin/python" -m pip install --no-index --no-build-isolation \
  --no-cache-dir "$source_dir/client/python" >"$work/pip.log" 2>&1 ||
  { cat "$work/pip.log" >&2; echo "pip install failed" >&2; exit 1; }
echo "pip install: ok (${offline[*]:-network namespace not available}), $(grep -c . "$work/pip.log") lines of log"

# From outside the source tree: the venv's package, its generated stubs, the project's version.
cd "$work"
"$venv/bin/python" - "$source_dir" <<'PY'
import os, re, sys
import shipctl
from shipctl.v1 import control_service_pb2, control_service_pb2_grpc
source = os.path.realpath(sys.argv[1])
where = os.path.realpath(shipctl.__file__)
if where.startswith(os.path.join(source, "client", "python") + os.sep):
    sys.exit("shipctl imported from the checkout: %s" % where)
if not where.startswith(os.path.realpath(sys.prefix) + os.sep):
    sys.exit("shipctl not imported from the venv %s: %s" % (sys.prefix, where))
cmake = open(os.path.join(source, "CMakeLists.txt")).read()
version = re.search(r"project\s*\(\s*shipctl\b[^)]*?\bVERSION\s+([0-9.]+)", cmake).group(1)
if shipctl.__version__ != version:
    sys.exit("shipctl.__version__ %s != CMakeLists.txt's project VERSION %s"
             % (shipctl.__version__, version))
assert hasattr(control_service_pb2_grpc, "ShipControlStub")
print("import: shipctl %s from %s" % (shipctl.__version__, os.path.dirname(where)))
PY
shopt -s nullglob
written=("$source_dir"/client/python/{[b]uild,*.egg-info} "$source_dir"/client/python/shipctl/v1/*_pb2*.py)
if ((${#written[@]} > 0)); then
  echo "the install wrote into the source tree: ${written[*]}" >&2
  exit 1
fi
echo "PASS (venv + install: $((SECONDS - t0)) s)"

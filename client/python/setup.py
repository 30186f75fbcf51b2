"""Build hooks of the shipctl Python package (its metadata is in pyproject.toml).

- The version is the project's, read from project(... VERSION x.y.z ...) in the top-level
  CMakeLists.txt: one source of truth for the C++ binaries and this package.
- build_py generates the shipctl.v1 modules from proto/shipctl/v1/*.proto into the build
  tree: protoc --python_out (*_pb2.py) and, for the files that declare a service,
  grpc_python_plugin (*_pb2_grpc.py). Both are Debian binaries (protobuf-compiler,
  protobuf-compiler-grpc); $PROTOC and $GRPC_PYTHON_PLUGIN override where they are found.
  Nothing generated is checked in.
"""

import os
import pathlib
import re
import shutil
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent.parent
PROTO_ROOT = REPO / "proto"
API_PROTOS = "shipctl/v1"  # the generated imports are `from shipctl.v1 import ...`


def project_version():
    cmake = REPO / "CMakeLists.txt"
    text = cmake.read_text()
    match = re.search(r"project\s*\(\s*shipctl\b[^)]*?\bVERSION\s+([0-9]+(?:\.[0-9]+)*)", text)
    if not match:
        raise RuntimeError("no project(shipctl VERSION x.y.z) in %s" % cmake)
    return match.group(1)


def find_tool(env, name):
    path = os.environ.get(env) or shutil.which(name)
    if not path:
        raise RuntimeError("%s not found (Debian: apt-get install %s), or set $%s" % (
            name, "protobuf-compiler" if name == "protoc" else "protobuf-compiler-grpc", env))
    return path


class BuildPyWithStubs(build_py):
    """build_py, then the shipctl.v1 stubs generated into the build directory."""

    def run(self):
        super().run()
        protos = sorted((PROTO_ROOT / API_PROTOS).glob("*.proto"))
        if not protos:
            raise RuntimeError("no .proto files in %s" % (PROTO_ROOT / API_PROTOS))
        out = pathlib.Path(self.build_lib)
        protoc = find_tool("PROTOC", "protoc")
        names = [p.relative_to(PROTO_ROOT).as_posix() for p in protos]
        self._protoc([protoc, "--proto_path=%s" % PROTO_ROOT, "--python_out=%s" % out] + names)
        services = [n for n, p in zip(names, protos)
                    if re.search(r"^\s*service\s+\w+", p.read_text(), re.MULTILINE)]
        if services:
            plugin = find_tool("GRPC_PYTHON_PLUGIN", "grpc_python_plugin")
            self._protoc([protoc, "--proto_path=%s" % PROTO_ROOT,
                          "--plugin=protoc-gen-grpc_python=%s" % plugin,
                          "--grpc_python_out=%s" % out] + services)

    def _protoc(self, command):
        self.announce("running " + " ".join(command), level=2)
        subprocess.run(command, check=True)


setup(version=project_version(), cmdclass={"build_py": BuildPyWithStubs})

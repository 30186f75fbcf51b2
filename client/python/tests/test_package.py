"""The installed package: its version is the project's, its stubs were generated into it."""

import os
import subprocess

import shipctl
from shipctl.v1 import control_service_pb2, control_service_pb2_grpc


def test_version_is_the_servers(ship_server_bin):
    out = subprocess.run([ship_server_bin, "--version"], capture_output=True, text=True,
                         timeout=30).stdout.split()
    assert out[:2] == ["ship_server", shipctl.__version__]


def test_stubs_are_inside_the_package():
    here = os.path.dirname(shipctl.__file__)
    for module in (control_service_pb2, control_service_pb2_grpc):
        assert os.path.dirname(module.__file__) == os.path.join(here, "v1")
    assert control_service_pb2.DESCRIPTOR.package == "shipctl.v1"
    assert {"ExportSession", "ImportSession", "Control"} <= set(
        control_service_pb2.DESCRIPTOR.services_by_name["ShipControl"].methods_by_name)
    assert shipctl.pb.SessionSnapshot is control_service_pb2.SessionSnapshot


def test_the_installed_package_is_imported_not_the_checkout():
    checkout = os.path.realpath(os.path.join(os.path.dirname(__file__), "..", "shipctl"))
    assert os.path.realpath(os.path.dirname(shipctl.__file__)) != checkout

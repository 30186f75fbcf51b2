"""Fixtures: the built ship_server (--ship_server=PATH or $SHIPCTL_SHIP_SERVER), started
on 127.0.0.1:0 and stopped after the tests that use it."""

import os

import pytest

from shipctl import ShipControlClient
from shipctl_testing import TOKENS, ShipServer


def pytest_addoption(parser):
    parser.addoption("--ship_server", default=os.environ.get("SHIPCTL_SHIP_SERVER"),
                     help="the ship_server binary (default: $SHIPCTL_SHIP_SERVER)")


@pytest.fixture(scope="session")
def ship_server_bin(pytestconfig):
    path = pytestconfig.getoption("ship_server")
    if not path:
        pytest.fail("no ship_server: pass --ship_server=PATH or set SHIPCTL_SHIP_SERVER")
    if not os.access(path, os.X_OK):
        pytest.fail("ship_server %s is not an executable" % path)
    return path


def _serve(ship_server_bin, tmp_path_factory, name, *flags):
    server = ShipServer(ship_server_bin, str(tmp_path_factory.mktemp(name)), *flags)
    server.start()
    return server


@pytest.fixture(scope="module")
def server(ship_server_bin, tmp_path_factory):
    """A plain server shared by a module's tests (each makes sessions of its own)."""
    s = _serve(ship_server_bin, tmp_path_factory, "server")
    yield s
    s.stop()


@pytest.fixture
def client(server):
    with ShipControlClient(server.address, timeout_s=10.0) as c:
        yield c


@pytest.fixture
def persistent_server(ship_server_bin, tmp_path_factory):
    """A server of the test's own with --state_dir, to restart under a client."""
    state = tmp_path_factory.mktemp("state")
    s = _serve(ship_server_bin, tmp_path_factory, "persistent", "--state_dir=%s" % state,
               "--snapshot_interval_s=0.1", "--drain_deadline_s=1")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def auth_server(ship_server_bin, tmp_path_factory):
    """A server with a tokens file: alice and bob, and ops (admin). alice may step 4 times a
    second (the server sheds beyond, with a retry-after hint)."""
    work = tmp_path_factory.mktemp("auth")
    tokens = work / "tokens"
    tokens.write_text("# TOKEN PRINCIPAL [admin]\n%s alice steps_per_s=4\n%s bob\n%s ops admin\n"
                      % (TOKENS["alice"], TOKENS["bob"], TOKENS["ops"]))
    tokens.chmod(0o600)
    s = _serve(ship_server_bin, tmp_path_factory, "auth_server", "--tokens_file=%s" % tokens)
    yield s
    s.stop()

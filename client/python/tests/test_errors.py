"""Bad requests: the server's exact status codes reach the caller as grpc.RpcError, and a
refused request changes nothing."""

import math

import grpc
import pytest

from shipctl import ShipControlClient, pb
from shipctl_testing import create_request, step_request

UNKNOWN_ID = "0123456789abcdef0123456789abcdef"


def code_of(call, *args):
    with pytest.raises(grpc.RpcError) as error:
        call(*args)
    return error.value.code()


@pytest.fixture
def session(client):
    sid = client.create_session(create_request()).session_id
    client.step(step_request(sid, 1))
    client.step(step_request(sid, 2))
    yield sid
    try:
        client.close(sid)
    except grpc.RpcError:
        pass


def test_unknown_session_is_not_found(client):
    assert code_of(client.get, UNKNOWN_ID) == grpc.StatusCode.NOT_FOUND
    assert code_of(client.step, step_request(UNKNOWN_ID, 1)) == grpc.StatusCode.NOT_FOUND
    assert code_of(client.close, UNKNOWN_ID) == grpc.StatusCode.NOT_FOUND
    assert code_of(client.export_session, UNKNOWN_ID) == grpc.StatusCode.NOT_FOUND
    assert code_of(client.update, pb.UpdateSessionRequest(
        session_id=UNKNOWN_ID, bounds=pb.InputBounds(), update_bounds=True)) == \
        grpc.StatusCode.NOT_FOUND


def test_closed_session_is_not_found(client):
    sid = client.create_session(create_request()).session_id
    client.close(sid)
    assert code_of(client.get, sid) == grpc.StatusCode.NOT_FOUND
    assert code_of(client.close, sid) == grpc.StatusCode.NOT_FOUND


def test_nan_pose_is_invalid_argument(client, session):
    request = step_request(session, 3)
    request.pose.x_m = math.nan
    assert code_of(client.step, request) == grpc.StatusCode.INVALID_ARGUMENT
    assert client.get(session).last_seq == 2
    assert client.step(step_request(session, 3)).seq == 3  # the session goes on


def test_time_not_after_the_last_step_is_refused(client, session):
    request = step_request(session, 3)
    request.t_s = step_request(session, 2).t_s  # the same time as seq 2
    assert code_of(client.step, request) == grpc.StatusCode.INVALID_ARGUMENT
    request.t_s -= 1.0  # earlier
    assert code_of(client.step, request) == grpc.StatusCode.INVALID_ARGUMENT
    assert client.get(session).last_seq == 2


def test_older_seq_or_a_changed_repeat_is_failed_precondition(client, session):
    assert code_of(client.step, step_request(session, 1)) == grpc.StatusCode.FAILED_PRECONDITION
    changed = step_request(session, 2)
    changed.pose.y_m += 1.0
    assert code_of(client.step, changed) == grpc.StatusCode.FAILED_PRECONDITION
    assert client.get(session).steps == 2


def test_bad_config_is_invalid_argument(client):
    request = create_request()
    request.config.sample_time_s = -0.5
    assert code_of(client.create_session, request) == grpc.StatusCode.INVALID_ARGUMENT
    request = create_request()
    request.config.ship.m11_kg = 1e5  # the other five left 0
    assert code_of(client.create_session, request) == grpc.StatusCode.INVALID_ARGUMENT


def test_bad_update_is_invalid_argument_and_changes_nothing(client, session):
    before = client.get(session).effective_config
    bad = pb.UpdateSessionRequest(session_id=session, update_weights=True,
                                  mpc=pb.MpcConfig(horizon=3))  # not updatable
    assert code_of(client.update, bad) == grpc.StatusCode.INVALID_ARGUMENT
    assert client.get(session).effective_config == before


def test_no_server_is_unavailable():
    # Port 1: nothing listens there.
    with ShipControlClient("127.0.0.1:1", max_retries=1, initial_backoff_s=0.01,
                           timeout_s=2.0) as client:
        assert code_of(client.list) == grpc.StatusCode.UNAVAILABLE

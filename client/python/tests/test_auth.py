"""A server with bearer tokens: UNAUTHENTICATED without a good one, sessions owned by their
creator, the admin sees all; a principal over its step rate is shed with a retry-after
hint, and the client's retries absorb it."""

import grpc
import pytest


from shipctl import ShipControlClient
from shipctl_testing import TOKENS, create_request, step_request


def code_of(call, *args):
    with pytest.raises(grpc.RpcError) as error:
        call(*args)
    return error.value.code()


@pytest.fixture
def as_user(auth_server):
    clients = []

    def connect(token, **options):
        c = ShipControlClient(auth_server.address, token=token, **options)
        clients.append(c)
        return c
    yield connect
    for c in clients:
        c.close_channel()


def test_no_token_or_a_bad_one_is_unauthenticated(as_user):
    assert code_of(as_user(None).list) == grpc.StatusCode.UNAUTHENTICATED
    assert code_of(as_user("not-a-token").list) == grpc.StatusCode.UNAUTHENTICATED
    assert code_of(as_user("not-a-token").create_session, create_request()) == \
        grpc.StatusCode.UNAUTHENTICATED
    assert as_user(None).health() == "SERVING"  # health needs no token


def test_sessions_belong_to_their_owner(as_user):
    alice, bob, ops = as_user(TOKENS["alice"]), as_user(TOKENS["bob"]), as_user(TOKENS["ops"])
    sid = alice.create_session(create_request()).session_id
    alice.step(step_request(sid, 1))
    assert alice.get(sid).owner == "alice"
    assert code_of(bob.get, sid) == grpc.StatusCode.NOT_FOUND
    assert code_of(bob.step, step_request(sid, 2)) == grpc.StatusCode.NOT_FOUND
    assert code_of(bob.export_session, sid) == grpc.StatusCode.NOT_FOUND
    assert sid not in [s.session_id for s in bob.list()]
    assert sid in [s.session_id for s in ops.list()]

    snapshot = alice.export_session(sid, close_after_export=True)
    assert snapshot.owner == "alice"
    assert code_of(bob.import_session, snapshot) == grpc.StatusCode.PERMISSION_DENIED
    assert ops.import_session(snapshot).owner == "alice"  # an admin may
    ops.close(sid)


def test_step_rate_refusals_are_retried_after_the_servers_hint(as_user):
    # alice may make 4 steps a second; 10 steps in a row are shed and retried.
    patient = as_user(TOKENS["alice"], max_retries=20, max_backoff_s=1.0)
    sid = patient.create_session(create_request()).session_id
    replies = [patient.step(step_request(sid, seq)) for seq in range(1, 11)]
    assert [r.seq for r in replies] == list(range(1, 11))

    # Without retries the refusal surfaces, with the hint in its trailers.
    impatient = as_user(TOKENS["alice"], max_retries=0)
    with pytest.raises(grpc.RpcError) as error:
        for seq in range(11, 31):
            impatient.step(step_request(sid, seq))
    assert error.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert dict(error.value.trailing_metadata()).get("x-shipctl-retry-after-ms")
    patient.close(sid)


def test_a_shed_control_stream_is_reopened_after_the_hint(as_user):
    alice = as_user(TOKENS["alice"], max_backoff_s=1.0, reconnect_window_s=30.0)
    sid = alice.create_session(create_request()).session_id
    with alice.open_stream() as stream:
        replies = [stream.step(step_request(sid, seq)) for seq in range(1, 11)]
        assert stream.streams_opened > 1  # 10 steps at 4 a second: shed, re-opened
    assert [r.seq for r in replies] == list(range(1, 11))
    alice.close(sid)

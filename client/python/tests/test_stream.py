"""The Control stream: open_stream() in lock step, control_stream() over an iterable."""

import grpc
import pytest

from shipctl_testing import create_request, step_request, without_timing


def test_open_stream_steps_in_lock_step_on_one_stream(client):
    sid = client.create_session(create_request()).session_id
    with client.open_stream() as stream:
        replies = [stream.step(step_request(sid, seq)) for seq in range(1, 11)]
        assert stream.streams_opened == 1
    assert [r.seq for r in replies] == list(range(1, 11))
    assert client.get(sid).last_seq == 10
    client.close(sid)


def test_stream_and_unary_steps_agree(client):
    """The same requests give the same replies over the stream and over Step."""
    a = client.create_session(create_request()).session_id
    b = client.create_session(create_request()).session_id
    with client.open_stream() as stream:
        streamed = [stream.step(step_request(a, seq)) for seq in range(1, 6)]
    unary = [client.step(step_request(b, seq)) for seq in range(1, 6)]
    assert [without_timing(r) for r in streamed] == [without_timing(r) for r in unary]
    client.close(a)
    client.close(b)


def test_control_stream_yields_a_reply_per_request(client):
    sid = client.create_session(create_request()).session_id
    replies = list(client.control_stream(step_request(sid, seq) for seq in range(1, 8)))
    assert [r.seq for r in replies] == list(range(1, 8))
    assert list(client.control_stream([])) == []
    client.close(sid)


def test_stream_error_is_raised_and_the_next_step_opens_a_new_stream(client):
    sid = client.create_session(create_request()).session_id
    with client.open_stream() as stream:
        stream.step(step_request(sid, 1))
        with pytest.raises(grpc.RpcError) as error:
            stream.step(step_request("0" * 32, 2))
        assert error.value.code() == grpc.StatusCode.NOT_FOUND
        assert stream.step(step_request(sid, 2)).seq == 2
        assert stream.streams_opened == 2


def test_control_stream_error_ends_the_generator(client):
    sid = client.create_session(create_request()).session_id
    requests = [step_request(sid, 1), step_request(sid, 2), step_request(sid, 1)]
    with pytest.raises(grpc.RpcError) as error:
        list(client.control_stream(requests))
    assert error.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert client.get(sid).last_seq == 2  # the rejected request changed nothing
    client.close(sid)

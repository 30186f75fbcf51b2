"""Which calls are retried, and how often: the client against stub methods that fail as a
server would (no server needed)."""

import grpc
import pytest

from shipctl import RETRY_AFTER_HEADER, ShipControlClient, pb, retry_hint_s
from shipctl_testing import step_request


class FakeError(grpc.RpcError):
    def __init__(self, code, trailers=()):
        super().__init__()
        self._code, self._trailers = code, tuple(trailers)

    def code(self):
        return self._code

    def details(self):
        return "fake " + self._code.name

    def trailing_metadata(self):
        return self._trailers


class FailingMethod:
    """Fails ``failures`` times with ``error``, then returns ``result``."""

    def __init__(self, error, failures=1000, result=None):
        self.error, self.failures, self.result, self.calls = error, failures, result, 0

    def __call__(self, request, timeout=None, metadata=None):
        self.calls += 1
        self.metadata = metadata
        if self.calls <= self.failures:
            raise self.error
        return self.result


@pytest.fixture
def client():
    # Nothing listens on port 1; every call below goes to a fake method.
    c = ShipControlClient("127.0.0.1:1", max_retries=3, initial_backoff_s=0.001,
                          max_backoff_s=0.002)
    yield c
    c.close_channel()


def fake(client, name, method):
    setattr(client._stub, name, method)
    return method


UNAVAILABLE = FakeError(grpc.StatusCode.UNAVAILABLE)


@pytest.mark.parametrize("name, call", [
    ("Step", lambda c: c.step(step_request("a" * 32, 1))),
    ("GetSession", lambda c: c.get("a" * 32)),
    ("ListSessions", lambda c: c.list()),
    ("ExportSession", lambda c: c.export_session("a" * 32)),
])
def test_idempotent_calls_are_retried_max_retries_times(client, name, call):
    method = fake(client, name, FailingMethod(UNAVAILABLE))
    with pytest.raises(grpc.RpcError) as error:
        call(client)
    assert error.value.code() == grpc.StatusCode.UNAVAILABLE
    assert method.calls == 4  # max_retries + 1


@pytest.mark.parametrize("name, call", [
    ("CreateSession", lambda c: c.create_session(pb.CreateSessionRequest())),
    ("UpdateSession", lambda c: c.update(pb.UpdateSessionRequest(session_id="a" * 32))),
    ("CloseSession", lambda c: c.close("a" * 32)),
    ("ExportSession", lambda c: c.export_session("a" * 32, close_after_export=True)),
    ("ImportSession", lambda c: c.import_session(pb.SessionSnapshot(session_id="a" * 32))),
])
def test_other_calls_are_tried_once(client, name, call):
    method = fake(client, name, FailingMethod(UNAVAILABLE))
    with pytest.raises(grpc.RpcError):
        call(client)
    assert method.calls == 1


@pytest.mark.parametrize("code", [grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.NOT_FOUND,
                                  grpc.StatusCode.FAILED_PRECONDITION,
                                  grpc.StatusCode.RESOURCE_EXHAUSTED])
def test_errors_other_than_unavailable_are_not_retried(client, code):
    method = fake(client, "Step", FailingMethod(FakeError(code)))
    with pytest.raises(grpc.RpcError) as error:
        client.step(step_request("a" * 32, 1))
    assert error.value.code() == code
    assert method.calls == 1


def test_a_retry_succeeds_and_carries_the_session_header(client):
    reply = pb.StepReply(seq=1)
    method = fake(client, "Step", FailingMethod(UNAVAILABLE, failures=2, result=reply))
    assert client.step(step_request("b" * 32, 1)) is reply
    assert method.calls == 3
    assert ("x-shipctl-session", "b" * 32) in method.metadata


def test_shed_step_is_retried_after_the_hint(client):
    shed = FakeError(grpc.StatusCode.RESOURCE_EXHAUSTED, [(RETRY_AFTER_HEADER, "1")])
    method = fake(client, "Step", FailingMethod(shed, failures=2, result=pb.StepReply(seq=1)))
    assert client.step(step_request("a" * 32, 1)).seq == 1
    assert method.calls == 3


def test_retry_hint(client):
    def hint(code, value):
        return retry_hint_s(FakeError(code, [(RETRY_AFTER_HEADER, value)]), 2.0)
    assert hint(grpc.StatusCode.RESOURCE_EXHAUSTED, "250") == 0.25
    assert hint(grpc.StatusCode.RESOURCE_EXHAUSTED, "60000") == 2.0  # capped
    assert hint(grpc.StatusCode.RESOURCE_EXHAUSTED, "soon") is None
    assert hint(grpc.StatusCode.RESOURCE_EXHAUSTED, "-1") is None
    assert hint(grpc.StatusCode.UNAVAILABLE, "250") is None
    assert retry_hint_s(FakeError(grpc.StatusCode.RESOURCE_EXHAUSTED), 2.0) is None


def test_token_goes_in_the_authorization_header():
    with ShipControlClient("127.0.0.1:1", token="s3cret") as c:
        assert c.metadata() == (("authorization", "Bearer s3cret"),)
        assert c.metadata("abc") == (("authorization", "Bearer s3cret"),
                                     ("x-shipctl-session", "abc"))


def test_bad_tls_options_are_refused():
    with pytest.raises(ValueError, match="go together"):
        ShipControlClient("127.0.0.1:1", tls_ca_file="ca.pem", tls_cert_file="c.pem")
    with pytest.raises(ValueError, match="needs tls_ca_file"):
        ShipControlClient("127.0.0.1:1", tls_server_name="localhost")

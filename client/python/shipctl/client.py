"""Client of the shipctl.v1.ShipControl gRPC service.

The message and service modules are ``shipctl.v1.*_pb2`` / ``*_pb2_grpc``, generated from
``proto/shipctl/v1/*.proto`` when the package is built (setup.py). Runtime: grpcio and
protobuf (Debian's python3-grpcio and python3-protobuf).

Example::

    from shipctl import ShipControlClient, pb

    with ShipControlClient("127.0.0.1:50051") as client:
        created = client.create_session(pb.CreateSessionRequest(...))
        with client.open_stream() as stream:
            reply = stream.step(pb.StepRequest(session_id=created.session_id, seq=1, t_s=0.0,
                                               pose=pb.Pose(x_m=0, y_m=0, psi_rad=0)))
"""

import itertools
import queue
import random
import time

import grpc

from shipctl.v1 import (control_service_pb2, control_service_pb2_grpc, controller_pb2,
                        path_pb2, snapshot_pb2, types_pb2)


class _Messages:
    """All shipctl.v1 message and enum names in one namespace: pb.Pose, pb.StepRequest..."""

    def __init__(self, *modules):
        for module in modules:
            for name in dir(module):
                if not name.startswith("_"):
                    setattr(self, name, getattr(module, name))


pb = _Messages(types_pb2, path_pb2, controller_pb2, snapshot_pb2, control_service_pb2)

# Metadata header naming the session a call is about, so that a proxy can route
# by consistent hashing on it (deploy/README.md). A routing hint only: the
# server goes by the request's session_id.
SESSION_HEADER = "x-shipctl-session"
# Trailing metadata on a RESOURCE_EXHAUSTED worth retrying (the server shed the
# call, or the principal is over its step rate): the server's hint, in ms, of
# how long to wait. Such a refusal is retried like UNAVAILABLE, after
# max(back-off, min(hint, max_backoff_s)); one without it (the session limit,
# a message too large) is raised as it is.
RETRY_AFTER_HEADER = "x-shipctl-retry-after-ms"

_HEALTH_CHECK = "/grpc.health.v1.Health/Check"
_HEALTH_STATUS = {0: "UNKNOWN", 1: "SERVING", 2: "NOT_SERVING", 3: "SERVICE_UNKNOWN"}


def _varint(n):
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _encode_health_request(service):
    # grpc.health.v1.HealthCheckRequest {string service = 1;}, by hand: Debian
    # has no grpcio-health-checking package.
    data = service.encode("utf-8")
    return b"" if not data else b"\x0a" + _varint(len(data)) + data


def _decode_health_response(data):
    # grpc.health.v1.HealthCheckResponse {ServingStatus status = 1;}
    i, status = 0, 0
    while i < len(data):
        key, i = _read_varint(data, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _read_varint(data, i)
            if field == 1:
                status = value
        elif wire == 2:
            length, i = _read_varint(data, i)
            i += length
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        else:
            raise ValueError("malformed HealthCheckResponse")
    return _HEALTH_STATUS.get(status, "UNKNOWN")


def _read_varint(data, i):
    shift, value = 0, 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, i
        shift += 7


# A failed call that may be sent again (idempotent calls only): the server was
# unreachable, or it cancelled the call (a draining server cancels the calls
# that reach it after its drain began). Calls cancelled here (an abandoned
# stream, a closed channel) are not retried: see ShipControlClient._retriable.
_RETRIABLE = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED)


def failure_text(error):
    """One line for a call that failed for good: "CODE: details" of a grpc.RpcError, or
    "UNAVAILABLE: ..." of the ConnectionError a client raises when its reconnect window ran
    out. What a scripted client prints after "ERROR " before it exits 1."""
    if isinstance(error, grpc.RpcError):
        return "%s: %s" % (error.code().name, error.details())
    return "UNAVAILABLE: %s" % error


def retry_hint_s(error, cap_s):
    """The server's retry hint (RETRY_AFTER_HEADER) of a RESOURCE_EXHAUSTED error, in s,
    capped at ``cap_s``; None when the error is not such a refusal."""
    if error.code() != grpc.StatusCode.RESOURCE_EXHAUSTED:
        return None
    try:
        trailers = error.trailing_metadata() or ()
    except AttributeError:  # an error that is not a call's
        return None
    for key, value in trailers:
        if key == RETRY_AFTER_HEADER:
            try:
                ms = int(value)
            except ValueError:
                return None
            return min(ms / 1000.0, cap_s) if ms >= 0 else None
    return None


class ShipControlClient:
    """Client of one ship_server.

    Unary calls have a deadline of ``timeout_s``; idempotent ones (step, get,
    list, health, export_session without close_after_export) are retried on
    UNAVAILABLE (or CANCELLED by the server, or RESOURCE_EXHAUSTED with the
    server's RETRY_AFTER_HEADER) up to ``max_retries`` times with exponential
    back-off. Errors are raised as ``grpc.RpcError`` (``.code()``,
    ``.details()``), with the server's status codes.

    Security: ``token`` is sent as ``authorization: Bearer <token>`` on every
    call; ``tls_ca_file`` (PEM roots) switches to TLS, ``tls_cert_file`` +
    ``tls_key_file`` add a client certificate (mTLS), ``tls_server_name``
    overrides the name expected in the server's certificate. Calls about a
    session carry ``SESSION_HEADER``.
    """

    def __init__(self, target, token=None, tls_ca_file=None, timeout_s=5.0, max_retries=5,
                 initial_backoff_s=0.05, max_backoff_s=2.0, reconnect_window_s=30.0,
                 tls_cert_file=None, tls_key_file=None, tls_server_name=None):
        self.target = target
        self._closed = False
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.initial_backoff_s = initial_backoff_s
        self.max_backoff_s = max_backoff_s
        self.reconnect_window_s = reconnect_window_s
        self._metadata = (("authorization", "Bearer " + token),) if token else ()
        options = [
            ("grpc.enable_retries", 0),  # retries are ours, for idempotent calls only
            ("grpc.keepalive_time_ms", 60000),
            ("grpc.keepalive_timeout_ms", 20000),
            ("grpc.initial_reconnect_backoff_ms", max(1, int(initial_backoff_s * 1000))),
            ("grpc.min_reconnect_backoff_ms", max(1, int(initial_backoff_s * 1000))),
            ("grpc.max_reconnect_backoff_ms", max(1, int(max_backoff_s * 1000))),
            ("grpc.max_receive_message_length", 16 << 20),
            ("grpc.max_send_message_length", 16 << 20),
        ]
        if bool(tls_cert_file) != bool(tls_key_file):
            raise ValueError("tls_cert_file and tls_key_file go together")
        if not tls_ca_file and (tls_cert_file or tls_server_name):
            raise ValueError("a client certificate or tls_server_name needs tls_ca_file (TLS)")
        if tls_ca_file:
            def read(path):
                with open(path, "rb") as f:
                    return f.read()
            credentials = grpc.ssl_channel_credentials(
                root_certificates=read(tls_ca_file),
                private_key=read(tls_key_file) if tls_key_file else None,
                certificate_chain=read(tls_cert_file) if tls_cert_file else None)
            if tls_server_name:
                options.append(("grpc.ssl_target_name_override", tls_server_name))
            self._channel = grpc.secure_channel(target, credentials, options=options)
        else:
            self._channel = grpc.insecure_channel(target, options=options)
        self._stub = control_service_pb2_grpc.ShipControlStub(self._channel)
        self._health = self._channel.unary_unary(
            _HEALTH_CHECK, request_serializer=_encode_health_request,
            response_deserializer=_decode_health_response)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close_channel()

    def close_channel(self):
        self._closed = True
        self._channel.close()

    def _retriable(self, error):
        # A closed channel cancels its calls locally; that is not the server's.
        return error.code() in _RETRIABLE and not self._closed

    def wait_for_ready(self, timeout_s=10.0):
        """Blocks until the channel is connected; grpc.FutureTimeoutError otherwise."""
        grpc.channel_ready_future(self._channel).result(timeout=timeout_s)

    def backoff_s(self, attempt):
        """Back-off before retry number ``attempt`` (0-based), with +-20% jitter."""
        return min(self.initial_backoff_s * 2 ** attempt, self.max_backoff_s) * \
            random.uniform(0.8, 1.2)

    def _pause(self, seconds):
        """Waits ``seconds`` (a back-off) while watching the channel's connectivity. grpcio
        polls a reconnecting channel's sockets only while something watches the channel
        (else every 5 s, on its backup poller): after a bare sleep the channel could still
        be unconnected seconds after the server came back."""
        def watch(state):
            pass  # being subscribed is what has the channel polled

        self._channel.subscribe(watch, try_to_connect=False)
        try:
            time.sleep(seconds)
        finally:
            self._channel.unsubscribe(watch)

    def metadata(self, session_id=None):
        """The call metadata: the token, and the session header if ``session_id``."""
        if not session_id:
            return self._metadata
        return self._metadata + ((SESSION_HEADER, session_id),)

    def _call(self, method, request, idempotent, session_id=None):
        attempts = self.max_retries + 1 if idempotent else 1
        metadata = self.metadata(session_id)
        for attempt in range(attempts):
            try:
                return method(request, timeout=self.timeout_s, metadata=metadata)
            except grpc.RpcError as e:
                hint_s = retry_hint_s(e, self.max_backoff_s)
                if not (self._retriable(e) or hint_s is not None) or attempt + 1 == attempts:
                    raise
            self._pause(max(self.backoff_s(attempt), hint_s or 0.0))

    # --- unary RPCs ---

    def create_session(self, request):
        """CreateSessionRequest -> CreateSessionResponse. Not retried."""
        return self._call(self._stub.CreateSession, request, idempotent=False)

    def step(self, request):
        """StepRequest -> StepReply. Retried (idempotent on seq)."""
        return self._call(self._stub.Step, request, idempotent=True,
                          session_id=request.session_id)

    def get(self, session_id):
        """-> SessionInfo."""
        return self._call(self._stub.GetSession,
                          pb.GetSessionRequest(session_id=session_id), idempotent=True,
                          session_id=session_id)

    def list(self):
        """-> list of SessionInfo, every page (the server pages large lists)."""
        sessions, token = [], ""
        while True:
            page = self._call(self._stub.ListSessions, pb.ListSessionsRequest(page_token=token),
                              idempotent=True)
            sessions.extend(page.sessions)
            token = page.next_page_token
            if not token:
                return sessions

    def update(self, request):
        """UpdateSessionRequest -> SessionInfo. Not retried."""
        return self._call(self._stub.UpdateSession, request, idempotent=False,
                          session_id=request.session_id)

    def close(self, session_id):
        """Closes a session. Not retried."""
        self._call(self._stub.CloseSession, pb.CloseSessionRequest(session_id=session_id),
                   idempotent=False, session_id=session_id)

    def export_session(self, session_id, close_after_export=False):
        """-> SessionSnapshot, the session's complete state (ExportSession). Retried unless
        ``close_after_export``: a retry of an export that closed the session but lost its
        reply would find nothing (NOT_FOUND)."""
        return self._call(self._stub.ExportSession,
                          pb.ExportSessionRequest(session_id=session_id,
                                                  close_after_export=close_after_export),
                          idempotent=not close_after_export, session_id=session_id).snapshot

    def import_session(self, snapshot):
        """Installs a SessionSnapshot under its own id (ImportSession) -> SessionInfo.
        The next step continues the session exactly. Not retried (a second import would be
        ALREADY_EXISTS)."""
        return self._call(self._stub.ImportSession, pb.ImportSessionRequest(snapshot=snapshot),
                          idempotent=False, session_id=snapshot.session_id).session

    def health(self, service=""):
        """grpc.health.v1 Check -> "SERVING", "NOT_SERVING", ...; retried."""
        return self._call(self._health, service, idempotent=True)

    # --- Control stream ---

    def control_stream(self, requests):
        """Generator: sends the StepRequests of the iterable ``requests`` on one Control
        stream and yields the StepReplies as they arrive. No reconnect; errors raise
        grpc.RpcError. For a request that depends on the previous reply, use open_stream().
        The stream is routed by the session of its first request."""
        requests = iter(requests)
        try:
            first = next(requests)
        except StopIteration:
            return
        for reply in self._stub.Control(itertools.chain([first], requests),
                                        metadata=self.metadata(first.session_id)):
            yield reply

    def open_stream(self):
        """A ControlStream: lock-step Step calls on a Control stream that reconnects."""
        return ControlStream(self)


class ControlStream:
    """A Control stream used in lock step (one request, then its reply).

    On a broken stream (UNAVAILABLE, CANCELLED by the server, a step or
    stream the server shed (RESOURCE_EXHAUSTED with RETRY_AFTER_HEADER:
    waiting at least the server's hint), the server ending the stream without
    a reply, or without a status: UNKNOWN, what a proxy gives when the
    replica behind it dies mid-stream) it re-opens the stream with back-off
    and re-sends the same request (Step is idempotent on seq) until
    ``reconnect_window_s`` elapses. Other errors are raised as grpc.RpcError;
    the next step() opens a new stream.
    """

    _END = object()

    def __init__(self, client):
        self._client = client
        self._requests = None
        self._replies = None
        self.streams_opened = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _open(self, session_id):
        requests = queue.Queue()

        def request_iterator():
            while True:
                item = requests.get()
                if item is ControlStream._END:
                    return
                yield item

        self._requests = requests
        # Routed (x-shipctl-session) by the session of the request that opens it.
        self._replies = self._client._stub.Control(request_iterator(),
                                                   metadata=self._client.metadata(session_id))
        self.streams_opened += 1

    def _abandon(self):
        if self._replies is not None:
            self._requests.put(ControlStream._END)
            self._replies.cancel()
        self._requests = self._replies = None

    def step(self, request):
        """StepRequest -> StepReply."""
        give_up = time.monotonic() + self._client.reconnect_window_s
        attempt = 0
        while True:
            if self._replies is None:
                self._open(request.session_id)
            self._requests.put(request)
            hint_s = None
            try:
                return next(self._replies)
            except StopIteration:
                error = None  # the server ended the stream without a reply
            except grpc.RpcError as e:
                hint_s = retry_hint_s(e, self._client.max_backoff_s)
                # ship_server never answers UNKNOWN: the stream ended without a status.
                if not (self._client._retriable(e) or e.code() == grpc.StatusCode.UNKNOWN or
                        hint_s is not None):
                    self._abandon()
                    raise
                error = e
            self._abandon()
            backoff = max(self._client.backoff_s(attempt), hint_s or 0.0)
            attempt += 1
            if time.monotonic() + backoff > give_up:
                if error is not None:
                    raise error
                raise ConnectionError("Control stream ended by the server and not "
                                      "re-established within %.1f s" %
                                      self._client.reconnect_window_s)
            self._client._pause(backoff)

    def close(self):
        """Half-closes the stream and waits for the server to end it."""
        if self._replies is None:
            return
        self._requests.put(ControlStream._END)
        try:
            for _ in self._replies:
                pass
        finally:
            self._requests = self._replies = None

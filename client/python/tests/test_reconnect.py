"""Reconnects: the server restarted on the same port with --state_dir under a client. The
session comes back from its snapshot and the client resumes: a Control stream re-opens and
re-sends, a unary Step is retried. The replies after the restart must equal those of a
session that saw no restart."""

import threading
import time

from shipctl import ShipControlClient
from shipctl_testing import create_request, step_request, without_timing

K = 8  # steps before the restart


def reference_replies(client, steps):
    """The replies of an undisturbed session to the same requests."""
    sid = client.create_session(create_request()).session_id
    replies = [client.step(step_request(sid, seq)) for seq in range(1, steps + 1)]
    client.close(sid)
    return replies


def restart_later(server, delay_s):
    """Stops the server now and starts it again (same port) after delay_s, in a thread."""
    server.stop()
    thread = threading.Thread(target=lambda: (time.sleep(delay_s), server.start()))
    thread.start()
    return thread


def test_stream_resumes_after_a_server_restart(persistent_server):
    with ShipControlClient(persistent_server.address, initial_backoff_s=0.05,
                           max_backoff_s=0.5, reconnect_window_s=20.0) as client:
        sid = client.create_session(create_request()).session_id
        with client.open_stream() as stream:
            before = [stream.step(step_request(sid, seq)) for seq in range(1, K + 1)]
            thread = restart_later(persistent_server, 0.5)
            try:
                # Blocks while the server is down: re-opens the stream until it is back.
                after = [stream.step(step_request(sid, seq)) for seq in range(K + 1, K + 5)]
            finally:
                thread.join()
            assert stream.streams_opened >= 2
        assert persistent_server.starts == 2
        assert [r.seq for r in after] == list(range(K + 1, K + 5))
        assert client.get(sid).last_seq == K + 4
        expected = reference_replies(client, K + 4)
        assert [without_timing(r) for r in before + after] == [without_timing(r) for r in expected]


def test_unary_step_is_retried_across_a_server_restart(persistent_server):
    with ShipControlClient(persistent_server.address, max_retries=40, initial_backoff_s=0.05,
                           max_backoff_s=0.25) as client:
        sid = client.create_session(create_request()).session_id
        for seq in range(1, K + 1):
            client.step(step_request(sid, seq))
        thread = restart_later(persistent_server, 0.5)
        try:
            reply = client.step(step_request(sid, K + 1))  # UNAVAILABLE, retried
        finally:
            thread.join()
        assert reply.seq == K + 1
        assert client.get(sid).steps == K + 1
        expected = reference_replies(client, K + 1)[-1]
        assert without_timing(reply) == without_timing(expected)

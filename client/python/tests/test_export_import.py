"""ExportSession / ImportSession: a session moved by its snapshot continues exactly."""

import grpc
import pytest

from shipctl import ShipControlClient, pb
from shipctl_testing import ShipServer, create_request, step_request, without_timing

K = 12


def test_round_trip_continues_exactly(client):
    sid = client.create_session(create_request(observer=pb.OBSERVER_KIND_EKF)).session_id
    replies = [client.step(step_request(sid, seq)) for seq in range(1, K + 1)]
    snapshot = client.export_session(sid)
    assert snapshot.session_id == sid
    assert (snapshot.last_seq, snapshot.steps, snapshot.has_stepped) == (K, K, True)
    # What the original answers next...
    original_next = [client.step(step_request(sid, seq)) for seq in range(K + 1, K + 4)]
    client.close(sid)

    info = client.import_session(snapshot)
    assert (info.session_id, info.last_seq, info.steps) == (sid, K, K)
    # ...the imported session answers too; a repeat of the last seq is the cached reply.
    assert client.step(step_request(sid, K)) == replies[-1]
    imported_next = [client.step(step_request(sid, seq)) for seq in range(K + 1, K + 4)]
    assert [without_timing(r) for r in imported_next] == \
        [without_timing(r) for r in original_next]
    client.close(sid)


def test_export_with_close_then_import_on_another_server(client, ship_server_bin, tmp_path):
    sid = client.create_session(create_request()).session_id
    for seq in range(1, K + 1):
        client.step(step_request(sid, seq))
    snapshot = client.export_session(sid, close_after_export=True)
    with pytest.raises(grpc.RpcError) as error:
        client.get(sid)
    assert error.value.code() == grpc.StatusCode.NOT_FOUND

    other = ShipServer(ship_server_bin, str(tmp_path)).start()
    try:
        with ShipControlClient(other.address) as moved:
            assert moved.import_session(snapshot).last_seq == K
            reply = moved.step(step_request(sid, K + 1))
            assert reply.seq == K + 1
            # The same id back on the first server, undisturbed, gives the same reply.
            client.import_session(snapshot)
            assert without_timing(client.step(step_request(sid, K + 1))) == \
                without_timing(reply)
            client.close(sid)
    finally:
        other.stop()


def test_import_of_a_live_id_is_already_exists(client):
    sid = client.create_session(create_request()).session_id
    client.step(step_request(sid, 1))
    snapshot = client.export_session(sid)
    with pytest.raises(grpc.RpcError) as error:
        client.import_session(snapshot)
    assert error.value.code() == grpc.StatusCode.ALREADY_EXISTS
    client.close(sid)


def test_import_of_a_bad_snapshot_is_invalid_argument(client):
    sid = client.create_session(create_request()).session_id
    client.step(step_request(sid, 1))
    snapshot = client.export_session(sid)
    client.close(sid)
    snapshot.format_version = 99
    with pytest.raises(grpc.RpcError) as error:
        client.import_session(snapshot)
    assert error.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert sid not in [s.session_id for s in client.list()]

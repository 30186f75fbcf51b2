"""The unary calls against a live ship_server."""

import math

import pytest

from shipctl import pb
from shipctl_testing import create_request, step_request


def test_health_is_serving(client):
    assert client.health() == "SERVING"


def test_create_step_get_list_update_close(client):
    created = client.create_session(create_request(label="unary"))
    sid = created.session_id
    assert len(sid) == 32
    assert created.effective_config.sample_time_s == 0.5
    assert created.effective_config.mpc.horizon > 0  # the server's defaults filled in

    replies = [client.step(step_request(sid, seq)) for seq in (1, 2, 3)]
    assert [r.seq for r in replies] == [1, 2, 3]
    for r in replies:
        assert r.session_id == sid
        assert math.isfinite(r.applied.surge_n) and math.isfinite(r.applied.yaw_nm)
    # 10 m off a line along +x, heading along it: the controller pushes on.
    assert replies[-1].applied.surge_n > 0
    # The reference at t = 1 s: 4 m along the line.
    assert (replies[-1].reference.x_m, replies[-1].reference.y_m) == pytest.approx((4.0, 0.0))

    info = client.get(sid)
    assert (info.session_id, info.label, info.last_seq, info.steps) == (sid, "unary", 3, 3)
    assert info.last_t_s == pytest.approx(1.0)
    assert sid in [s.session_id for s in client.list()]

    weights = pb.MpcConfig(q=pb.OutputWeights(x=2.0, y=3.0, psi=4.0))
    updated = client.update(pb.UpdateSessionRequest(session_id=sid, mpc=weights,
                                                    update_weights=True))
    assert (updated.effective_config.mpc.q.x, updated.effective_config.mpc.q.y,
            updated.effective_config.mpc.q.psi) == (2.0, 3.0, 4.0)
    assert client.get(sid).effective_config.mpc.q.y == 3.0

    client.close(sid)
    assert sid not in [s.session_id for s in client.list()]


def test_step_repeat_of_last_seq_returns_the_cached_reply(client):
    sid = client.create_session(create_request()).session_id
    client.step(step_request(sid, 1))
    second = client.step(step_request(sid, 2))
    assert client.step(step_request(sid, 2)) == second
    assert client.get(sid).steps == 2
    client.close(sid)


def test_list_follows_every_page(client):
    ids = {client.create_session(create_request(label="page%d" % i)).session_id
           for i in range(3)}
    listed = [s.session_id for s in client.list()]
    assert ids <= set(listed)
    assert len(listed) == len(set(listed))
    for sid in ids:
        client.close(sid)

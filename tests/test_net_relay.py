"""The router's relay: the plants' own signed frames, one datagram on loopback, and a
frame too old for a receiver's new signing stream re-signed by the router."""
from __future__ import annotations

import numpy as np

from cosim.net.common import ROUTER_COMPID, ROUTER_SYSID
from cosim.net.router import Router
from cosim.transport.codec import _PLANS, Mavlink2Codec, signing_time_now
from cosim.transport.messages import AgentState, COMPID_CONTROLLER, encode_state

KEY = bytes(range(32))
N = 13


def _router(relay_max: int) -> Router:
    """A Router with only what pack_batch uses (no processes, no sockets)."""
    r = Router.__new__(Router)
    r.n, r.raw, r._relay_max = N, {}, relay_max
    r._relay_codec = Mavlink2Codec(ROUTER_SYSID, ROUTER_COMPID, KEY, link_id=1)
    return r


def _state(j: int, s: int) -> AgentState:
    return AgentState(j, s, s * 20000, np.array([j, 2.0, 100.0]), np.array([30.0, 1, 0]),
                      np.zeros(3))


def test_batch_is_the_plants_frames_unchanged_in_one_datagram_on_loopback():
    plants = [Mavlink2Codec(j + 1, 1, KEY) for j in range(N)]
    states = {j: _state(j, 5) for j in range(N)}
    r = _router(65000)
    r.raw[5] = {j: plants[j].pack(encode_state(states[j])) for j in range(N)}
    frames = dict(r.raw[5])
    out = r.pack_batch(5, states)
    assert out == [b"".join(frames[j] for j in range(N))] and 5 not in r.raw
    # a controller accepts all 13, authenticated, as sent by each plant
    got = Mavlink2Codec(4, COMPID_CONTROLLER, KEY).decode_datagram(out[0])
    assert [(d.sysid, d.msg.uav_id, d.authenticated) for d in got] == \
        [(j + 1, j, True) for j in range(N)]
    # off loopback: datagrams of at most 1400 bytes
    r = _router(1400)
    r.raw[5] = frames
    out = r.pack_batch(5, states)
    assert len(out) == 2 and max(map(len, out)) <= 1400
    assert b"".join(out) == b"".join(frames[j] for j in range(N))


def test_a_missing_or_stale_frame_is_packed_and_signed_by_the_router():
    states = {j: _state(j, 0) for j in range(N)}
    # UAV 0's frame signed 2 min ago (a long start-up; pack itself follows the wall clock,
    # so the frame is made with the codec's fast path directly); the others are missing
    c = Mavlink2Codec(1, 1, KEY)
    c._tx.signing.timestamp = signing_time_now() - 120 * 100_000
    msg = encode_state(states[0])
    stale = c._pack_fast(msg, _PLANS[msg.id])
    r = _router(65000)
    r.raw[0] = {0: stale}
    out = r.pack_batch(0, states)
    got = Mavlink2Codec(4, COMPID_CONTROLLER, KEY).decode_datagram(out[0])
    assert [(d.sysid, d.msg.uav_id, d.authenticated) for d in got] == \
        [(ROUTER_SYSID, j, True) for j in range(N)]
    # the same stale frame straight to a fresh receiver is refused (why it is re-signed)
    rx = Mavlink2Codec(4, COMPID_CONTROLLER, KEY)
    assert rx.decode_datagram(stale) == [] and rx.counters.replayed == 1

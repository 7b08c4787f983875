"""The router's relay: the plants' frames (header, payload, CRC unchanged) re-signed for
each controller with that UAV's key, one datagram on loopback; a state the router filled
in is packed by the router; a frame signed long ago is relayed with a fresh signature."""
from __future__ import annotations

import numpy as np

from cosim.net.common import ROUTER_COMPID, ROUTER_SYSID
from cosim.net.router import RELAY_LINK_ID, Router
from cosim.transport.codec import _PLANS, Mavlink2Codec, signing_time_now
from cosim.transport.keys import derive_uav_keys
from cosim.transport.messages import AgentState, COMPID_CONTROLLER, encode_state

SECRET = bytes(range(32))
N = 13
KEYS = derive_uav_keys(SECRET, N)


def _router(relay_max: int) -> Router:
    """A Router with only what pack_batch uses (no processes, no sockets)."""
    r = Router.__new__(Router)
    r.n, r.raw, r._relay_max, r._keys, r._relay_ts = N, {}, relay_max, KEYS, 0
    r._relay_codec = Mavlink2Codec(ROUTER_SYSID, ROUTER_COMPID, bytes(32),
                                   link_id=RELAY_LINK_ID)
    return r


def _state(j: int, s: int) -> AgentState:
    return AgentState(j, s, s * 20000, np.array([j, 2.0, 100.0]), np.array([30.0, 1, 0]),
                      np.zeros(3))


def test_batch_is_the_plants_frames_re_signed_per_controller_in_one_datagram_on_loopback():
    plants = [Mavlink2Codec(j + 1, 1, KEYS[j]) for j in range(N)]
    states = {j: _state(j, 5) for j in range(N)}
    r = _router(65000)
    r.raw[5] = {j: plants[j].pack(encode_state(states[j])) for j in range(N)}
    frames = dict(r.raw[5])
    out = r.pack_batch(5, states)
    assert sorted(out) == list(range(N)) and 5 not in r.raw
    assert all(len(out[j]) == 1 for j in range(N))
    # the same frames but for the signature (13 bytes), which differs per controller
    for j in range(N):
        got = out[j][0]
        sizes = [len(frames[m]) for m in range(N)]
        ends = np.cumsum(sizes)
        for m, (a, b) in enumerate(zip(ends - sizes, ends)):
            assert got[a:b - 13] == frames[m][:-13]
            assert got[b - 13] == RELAY_LINK_ID
    assert out[3][0] != out[4][0]
    # controller 3 accepts its batch, all 13 authenticated, the plants' ids and bits
    rx = Mavlink2Codec(4, COMPID_CONTROLLER, KEYS[3])
    got = rx.decode_datagram(out[3][0])
    assert [(d.sysid, d.msg.uav_id, d.authenticated) for d in got] == \
        [(j + 1, j, True) for j in range(N)]
    assert [d.msg.x for d in got] == [states[j].pos_enu_m[1] for j in range(N)]
    # ... and none of controller 4's (signed with UAV 4's key)
    assert rx.decode_datagram(out[4][0]) == [] and rx.counters.bad_signature == N
    # off loopback: datagrams of at most 1400 bytes
    r = _router(1400)
    r.raw[5] = frames
    out = r.pack_batch(5, states, [2])
    assert list(out) == [2] and len(out[2]) == 2 and max(map(len, out[2])) <= 1400


def test_a_missing_or_old_frame_is_relayed_with_a_fresh_signature():
    states = {j: _state(j, 0) for j in range(N)}
    # UAV 0's frame signed 2 min ago (a long start-up; pack itself follows the wall clock,
    # so the frame is made with the codec's fast path directly); the others are missing
    c = Mavlink2Codec(1, 1, KEYS[0])
    c._tx.signing.timestamp = signing_time_now() - 120 * 100_000
    msg = encode_state(states[0])
    stale = c._pack_fast(msg, _PLANS[msg.id])
    r = _router(65000)
    r.raw[0] = {0: stale}
    out = r.pack_batch(0, states)
    got = Mavlink2Codec(4, COMPID_CONTROLLER, KEYS[3]).decode_datagram(out[3][0])
    assert [(d.sysid, d.msg.uav_id, d.authenticated) for d in got] == \
        [(1, 0, True)] + [(ROUTER_SYSID, j, True) for j in range(1, N)]
    # the same old frame straight to a fresh receiver is refused (why it is re-signed)
    rx = Mavlink2Codec(1, COMPID_CONTROLLER, KEYS[0])
    assert rx.decode_datagram(stale) == [] and rx.counters.replayed == 1


def test_resign_frames_is_resign_frame_per_frame_and_key():
    """The batch form (each frame's signed part built once) gives resign_frame's bytes."""
    from cosim.transport.codec import resign_frame, resign_frames  # noqa: PLC0415

    frames = [Mavlink2Codec(j + 1, 1, KEYS[j]).pack(encode_state(_state(j, 7)))
              for j in range(N)]
    ts = signing_time_now()
    got = resign_frames(frames, KEYS[:3], RELAY_LINK_ID, ts)
    assert got == [[resign_frame(f, k, RELAY_LINK_ID, ts + m) for m, f in enumerate(frames)]
                   for k in KEYS[:3]]
    unsigned = Mavlink2Codec(1, 1, None).pack(encode_state(_state(0, 7)))
    with np.testing.assert_raises(ValueError):
        resign_frames([unsigned], KEYS[:1], RELAY_LINK_ID, ts)


def test_a_controller_reads_a_batch_as_plain_fields_with_the_same_values_and_counts():
    """``light_states`` (the controllers' links): each COSIM_STATE of a batch as a
    :class:`~cosim.transport.codec.StateFields`, with the values of pymavlink's message to
    the bit, and every other frame, and every drop, as the full decoder has them."""
    from cosim.transport.codec import StateFields
    from cosim.transport.fuzz import FuzzFrames

    plants = [Mavlink2Codec(j + 1, 1, KEYS[j]) for j in range(N)]
    r = _router(65000)
    r.raw[7] = {j: plants[j].pack(encode_state(_state(j, 7))) for j in range(N)}
    (batch,) = r.pack_batch(7, {j: _state(j, 7) for j in range(N)})[3]
    full = Mavlink2Codec(4, COMPID_CONTROLLER, KEYS[3])
    light = Mavlink2Codec(4, COMPID_CONTROLLER, KEYS[3], light_states=True)
    a, b = full.decode_datagram(batch), light.decode_datagram(batch)
    assert len(a) == len(b) == N
    for x, y in zip(a, b):
        assert isinstance(y.msg, StateFields) and y.msg.get_type() == x.msg.get_type()
        assert y.msg.id == x.msg.id and (y.sysid, y.compid, y.frame) == (x.sysid, x.compid,
                                                                          x.frame)
        for name in x.msg.get_fieldnames():
            assert getattr(y.msg, name) == getattr(x.msg, name), name
    fuzz = FuzzFrames(N, seed=3)
    for _ in range(300):
        data = next(fuzz)[1]
        assert len(full.decode_datagram(data)) == len(light.decode_datagram(data))
    assert full.counters.as_dict() == light.counters.as_dict()

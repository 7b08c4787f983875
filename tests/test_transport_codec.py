"""Mavlink2Codec without sockets: framing, counting, and hostile frames with valid CRCs."""
from __future__ import annotations

import numpy as np

from cosim.transport.codec import Mavlink2Codec
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.messages import (COMPID_CONTROLLER, COMPID_PLANT, encode_heartbeat,
                                      encode_setpoint)
from cosim.transport.stamps import StampFilter, Verdict

KEY = bytes(range(32))


def _raw_frame(msgid: int, payload: bytes, sysid: int = 4, compid: int = 191) -> bytes:
    """An unsigned MAVLink 2 frame with a correct CRC for any id and payload."""
    header = bytes((0xFD, len(payload), 0, 0, 0, sysid, compid)) + msgid.to_bytes(3, "little")
    crc = mavlink.x25crc(header[1:] + payload)
    cls = mavlink.mavlink_map.get(msgid)
    if cls is not None:
        crc.accumulate(bytes((cls.crc_extra,)))
    return header + payload + crc.crc.to_bytes(2, "little")


def test_several_frames_and_garbage_in_one_datagram():
    tx = Mavlink2Codec(4, COMPID_CONTROLLER, KEY)
    rx = Mavlink2Codec(4, COMPID_PLANT, KEY)
    sp = encode_setpoint(np.ones(3), 20, 4)
    # packed in wire order: signing timestamps must rise along the stream
    first, hb, cut = tx.pack(sp), tx.pack(encode_heartbeat("controller")), tx.pack(sp)[:30]
    data = b"junk" + first + b"\x00\x01" + hb + cut
    out = rx.decode_datagram(data)
    assert [d.msg.get_type() for d in out] == ["SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT"]
    assert all(d.authenticated and (d.sysid, d.compid) == (4, COMPID_CONTROLLER) for d in out)
    c = rx.counters
    assert (c.not_mavlink_bytes, c.truncated) == (6, 1)


def test_pack_advances_seq_and_signing_timestamp():
    tx = Mavlink2Codec(9, 1, KEY, link_id=3)
    f1, f2 = tx.pack(encode_heartbeat("plant")), tx.pack(encode_heartbeat("plant"))
    assert (f1[4], f2[4]) == (0, 1)
    assert f1[2] & 1 and f1[-13] == 3
    assert int.from_bytes(f2[-12:-6], "little") > int.from_bytes(f1[-12:-6], "little")
    assert (f1[5], f1[6]) == (9, 1)


def test_valid_crc_frames_with_odd_payloads_never_raise():
    """Frames that pass the CRC but carry any length of random payload for any known id."""
    rng = np.random.default_rng(11)
    ids = sorted(mavlink.mavlink_map)
    for accept_unsigned, key in ((False, None), (True, KEY)):
        rx = Mavlink2Codec(4, COMPID_PLANT, key, accept_unsigned)
        n_out = 0
        for _ in range(3000):
            msgid = int(rng.choice(ids)) if rng.random() < 0.9 else int(rng.integers(0, 2**24))
            payload = rng.bytes(int(rng.integers(0, 256)))
            out = rx.decode_datagram(_raw_frame(msgid, payload))
            assert len(out) <= 1 and not any(d.authenticated for d in out)
            n_out += len(out)
        c = rx.counters
        assert n_out + c.unknown_msg + c.wrong_target + c.decode_error == 3000
        assert c.bad_crc == c.unsigned == 0


def test_decode_datagram_survives_non_bytes_input():
    rx = Mavlink2Codec(4, COMPID_PLANT, KEY)
    assert rx.decode_datagram(bytearray(b"\xfd\x09")) == []
    assert rx.decode_datagram(memoryview(b"\xfe")) == []
    assert rx.counters.truncated == 1 and rx.counters.mavlink1 == 1


def test_stamp_filter_verdicts():
    f = StampFilter()
    assert [f.judge("a", s) for s in (1, 1, 0, 5, 3)] == [
        Verdict.FRESH, Verdict.DUPLICATE, Verdict.STALE, Verdict.FRESH, Verdict.STALE]
    assert f.judge("b", 0) is Verdict.FRESH and f.last("a") == 5 and len(f) == 2
    f.reset("a")
    assert f.judge("a", 0) is Verdict.FRESH


#: hostile datagrams of the socket-free fuzz below: bench/fuzz_link.py's count (about 3 s
#: here; the UDP test of tests/test_net_faults.py sends COSIM_FUZZ_COUNT, 2000 by default)
CODEC_FUZZ_COUNT = 100_000


def test_1e5_fuzz_datagrams_none_accepted_by_a_plant_or_the_router():
    """The 10^5 datagrams of ``bench/fuzz_link.py`` (:mod:`cosim.transport.fuzz`, 6 UAVs,
    seed 1) through the codec of plant 0 (its own key) and the router's (a key per
    sender), without sockets: not one message is accepted, each datagram is counted by
    the reason :func:`~cosim.transport.fuzz.predict` gives, and every kind is drawn."""
    import itertools

    from cosim.transport.codec import LinkCounters
    from cosim.transport.fuzz import KINDS, FuzzFrames, predict
    from cosim.transport.keys import derive_uav_keys

    n = 6
    keys = derive_uav_keys(bytes(range(32)), n)
    plant = Mavlink2Codec(1, COMPID_PLANT, keys[0])
    router = Mavlink2Codec(255, 190, bytes(32), rx_keys={j + 1: k for j, k in enumerate(keys)})
    kinds, dropped = dict.fromkeys(KINDS, 0), 0
    for kind, data in itertools.islice(FuzzFrames(n, 1), CODEC_FUZZ_COUNT):
        kinds[kind] += 1
        want, accepted = predict(data)
        assert accepted == 0, kind
        for codec in (plant, router):
            codec.counters = LinkCounters()
            assert codec.decode_datagram(data) == [], kind
            got = {k: v for k in LinkCounters.RX_DROPS if (v := getattr(codec.counters, k))}
            assert got == dict(want), (kind, data.hex())
        dropped += sum(want.values()) > 0
    assert sum(kinds.values()) == CODEC_FUZZ_COUNT and min(kinds.values()) > 0, kinds
    assert dropped == CODEC_FUZZ_COUNT      # every datagram lands in some drop counter

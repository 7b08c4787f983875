"""The codec's fast path equals pymavlink: CRC, packed bytes and decoded messages.

:mod:`cosim.transport.codec` packs and unpacks every message type without arrays
or strings with one precompiled struct call instead of pymavlink's generic
code; here both are run on every such type of the dialect, with random field
values (and all-zero ones, which MAVLink 2 trims to one payload byte), signed
and unsigned, and must agree byte for byte and field for field.
"""
from __future__ import annotations

import random
import struct

import pytest

from cosim.transport import codec as codec_mod
from cosim.transport.codec import Mavlink2Codec, _crc16_stdlib, crc16_mcrf4xx
from cosim.transport.dialect import cosim as mavlink

KEY = bytes(range(32))
RNG = random.Random(4)

_INT_RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-2**15, 2**15 - 1), "H": (0, 2**16 - 1),
               "i": (-2**31, 2**31 - 1), "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1),
               "Q": (0, 2**64 - 1)}


def _value(code: str, zero: bool):
    if zero:
        return 0.0 if code in "fd" else 0
    if code == "f":
        return struct.unpack("<f", struct.pack("<f", RNG.uniform(-1e4, 1e4)))[0]
    if code == "d":
        return RNG.uniform(-1e6, 1e6)
    lo, hi = _INT_RANGES[code]
    return RNG.choice((lo, hi, 0, RNG.randint(lo, hi)))


def _random_message(cls, zero: bool = False):
    fmt = bytes(cls.native_format).decode()[1:]  # wire order, after "<"
    wire = dict(zip(cls.ordered_fieldnames, fmt))
    return cls(*[_value(wire[name], zero) for name in cls.fieldnames])


FAST_TYPES = sorted((cls for mid, cls in mavlink.mavlink_map.items()
                     if codec_mod._PLANS[mid] is not None), key=lambda c: c.id)


def test_the_fast_path_covers_the_cosimulation_messages():
    names = {cls.msgname for cls in FAST_TYPES}
    assert {"COSIM_STATE", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT", "TIMESYNC",
            "LOCAL_POSITION_NED", "ATTITUDE"} <= names
    assert len(FAST_TYPES) > 100


def test_stdlib_crc_equals_pymavlink_x25crc_on_random_frames():
    for n in list(range(0, 40)) + [RNG.randint(40, 300) for _ in range(200)]:
        data = bytes(RNG.getrandbits(8) for _ in range(n))
        ref = mavlink._x25crc_slow(data).crc
        assert _crc16_stdlib(data) == ref == crc16_mcrf4xx(data, 0xFFFF)
        # continuing from an intermediate CRC, as x25crc.accumulate does
        cut = n // 3
        part = mavlink._x25crc_slow(data[:cut]).crc
        assert _crc16_stdlib(data[cut:], part) == ref


def _reference_mav(sysid: int, compid: int, key, seq: int, ts: int, link_id: int):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = ts
    return mav


@pytest.mark.parametrize("key", [KEY, None], ids=["signed", "unsigned"])
def test_fast_pack_gives_pymavlink_bytes_for_every_type(key):
    far = codec_mod.signing_time_now() + 10**9  # ahead of the clock: no wall-clock bump
    for cls in FAST_TYPES:
        for zero in (False, True):
            msg = _random_message(cls, zero)
            c = Mavlink2Codec(7, 191, key, link_id=2)
            c._tx.seq = 200
            if key is not None:
                c._tx.signing.timestamp = far
            ref = msg.pack(_reference_mav(7, 191, key, 200, far, 2))
            got = c.pack(msg)
            assert got == ref, cls.msgname
            if key is not None:
                assert c._tx.signing.timestamp == far + 1


def test_fast_decode_gives_pymavlink_messages_for_every_type():
    tx = Mavlink2Codec(7, 191, KEY, link_id=2)
    rx = Mavlink2Codec(7, 0, KEY, accept_unsigned=True)
    ref_decoder = mavlink.MAVLink(None)
    for cls in FAST_TYPES:
        for zero in (False, True):
            msg = _random_message(cls, zero)
            for name, value in (("target_system", 7), ("target_component", 0)):
                if hasattr(msg, name):  # addressed to rx, so it is not dropped
                    setattr(msg, name, value)
            for d in (Mavlink2Codec(7, 191, None), tx):  # unsigned, then signed
                frame = d.pack(msg)
                out = rx.decode_datagram(frame)
                assert len(out) == 1, cls.msgname
                got, ref = out[0].msg, ref_decoder.decode(bytearray(frame))
                assert type(got) is type(ref)
                assert got.to_dict() == ref.to_dict(), cls.msgname
                for f in cls.fieldnames:
                    assert type(getattr(got, f)) is type(getattr(ref, f))
                h, hr = got.get_header(), ref.get_header()
                assert (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem,
                        h.srcComponent) == (hr.msgId, hr.incompat_flags, hr.compat_flags,
                                            hr.mlen, hr.seq, hr.srcSystem, hr.srcComponent)
                assert (got.get_msgbuf(), got.get_payload(), got.get_crc(), got._signed) == \
                    (ref.get_msgbuf(), ref.get_payload(), ref.get_crc(), ref._signed)
                vg, vr = dict(vars(got)), dict(vars(ref))
                vg.pop("_header"), vr.pop("_header")
                assert vg == vr, cls.msgname  # every attribute

"""Hostile datagrams for a running swarm, and the counters each one must land in.

:class:`FuzzFrames` draws seeded, mutated MAVLink 2 datagrams of the kinds in
:data:`KINDS`, built from the co-simulation's own messages (states, set-points, the
router's tick, heartbeats, the end-of-run command), spoofing any UAV's sysid:

* ``crc_valid``: a payload of random bytes and length under a valid CRC (the frame
  passes framing and the CRC; only its signature can stop it);
* ``bit_flip``: 1-8 bits flipped anywhere in a signed frame;
* ``truncated``: a frame cut short at a random length;
* ``random_msgid``: a random 24-bit message id, under the CRC of that id's CRC_EXTRA when
  the dialect knows it, a random CRC else;
* ``oversize``: 1401-4096 random bytes, larger than any datagram the links build (1400 B)
  and any MAVLink 2 frame (280 B);
* ``garbage``: 1-64 random bytes;
* ``unsigned``, ``forged``: a well-formed message, unsigned or signed with a wrong key.

None can be accepted by a link that holds a key: every frame an attacker without the
keys can make fails a check before the signature, or the signature. The counters of the
receiving link are therefore known in advance: :func:`predict` decodes the datagram
with a codec holding a key of its own, the same code the links run, so the check that
stops a frame is the same (a link with per-sender keys, the router, rejects a frame of a
sender it has no key for as ``bad_signature`` too, as a wrong key). Socket-free.
"""
from __future__ import annotations

import hashlib
import random
from collections import Counter
from collections.abc import Iterator

import numpy as np

from cosim.transport.codec import LinkCounters, Mavlink2Codec, crc16_mcrf4xx
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.messages import (
    COMPID_CONTROLLER,
    COMPID_PLANT,
    AgentState,
    encode_end_of_run,
    encode_heartbeat,
    encode_setpoint,
    encode_state,
    encode_timesync_request,
    sysid_for_uav,
)

__all__ = ["KINDS", "FuzzFrames", "predict"]

KINDS = ("crc_valid", "bit_flip", "truncated", "random_msgid", "oversize", "garbage",
         "unsigned", "forged")
_HEADER = 10
_SIG = 13


class FuzzFrames:
    """Seeded hostile datagrams for a swarm of ``n`` UAVs (sysids 1..n spoofed, and others).

    ``next()`` gives ``(kind, datagram)``; the same seed gives the same sequence.
    """

    def __init__(self, n: int, seed: int) -> None:
        self.n = int(n)
        self.rng = random.Random(seed)
        self._key = self.rng.randbytes(32)  # the forger's: no link holds it
        self._plain = Mavlink2Codec(1, COMPID_CONTROLLER, None)

    def __iter__(self) -> Iterator[tuple[str, bytes]]:
        return self

    def __next__(self) -> tuple[str, bytes]:
        kind = self.rng.choice(KINDS)
        return kind, getattr(self, f"_{kind}")()

    # --- base frames ------------------------------------------------------------------

    def _message(self):
        r, i = self.rng, self.rng.randrange(self.n)
        pick = r.randrange(5)
        if pick == 0:
            return encode_setpoint(np.array([r.uniform(-50, 50), r.uniform(-50, 50), 0.0]),
                                   r.randrange(1 << 20), sysid_for_uav(i))
        if pick == 1:
            return encode_state(AgentState(i, r.randrange(1 << 20), r.randrange(1 << 30),
                                           np.array([r.uniform(-1e3, 1e3), 0.0, 100.0]),
                                           np.array([20.0, 0.0, 0.0]), np.zeros(3)))
        if pick == 2:
            return encode_timesync_request(r.randrange(1 << 40))
        if pick == 3:
            return encode_heartbeat(r.choice(("plant", "controller")))
        return encode_end_of_run()

    def _unsigned(self) -> bytes:
        """A well-formed unsigned frame of a random message, as UAV j's plant or controller
        (or the router, or a stranger)."""
        r = self.rng
        tx = self._plain._tx  # the codec's pymavlink packer: its source ids
        tx.srcSystem = r.choice((sysid_for_uav(r.randrange(self.n)), 255, r.randrange(1, 256)))
        tx.srcComponent = r.choice((COMPID_PLANT, COMPID_CONTROLLER, 190, r.randrange(256)))
        return self._plain.pack(self._message())

    def _forged(self) -> bytes:
        """:meth:`_unsigned` signed with the forger's key, at a seeded signing time (every
        byte is the seed's: no wall clock)."""
        frame = self._unsigned()
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        head = bytearray(frame[:_HEADER])
        head[2] |= 1  # MAVLINK_IFLAG_SIGNED
        body = _with_crc(bytes(head), frame[_HEADER:-2], msgid,
                         mavlink.mavlink_map[msgid].crc_extra)
        link_id, ts = self.rng.randrange(256), self.rng.randrange(1 << 48)
        body += bytes((link_id,)) + ts.to_bytes(6, "little")
        return body + hashlib.sha256(self._key + body).digest()[:6]

    def _signed_or_not(self) -> bytes:
        return self._forged() if self.rng.random() < 0.5 else self._unsigned()

    def _crc_valid(self) -> bytes:
        r = self.rng
        frame = bytearray(self._signed_or_not())
        signed = frame[2] & 1
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        payload = r.randbytes(r.randrange(1, 256))
        sig = bytes(frame[-_SIG:]) if signed else b""
        return _with_crc(bytes(frame[:_HEADER]), payload, msgid,
                         mavlink.mavlink_map[msgid].crc_extra) + sig

    def _bit_flip(self) -> bytes:
        r = self.rng
        frame = bytearray(self._forged())
        for _ in range(r.randrange(1, 9)):
            bit = r.randrange(8 * len(frame))
            frame[bit // 8] ^= 1 << (bit % 8)
        return bytes(frame)

    def _truncated(self) -> bytes:
        frame = self._signed_or_not()
        return frame[:self.rng.randrange(1, len(frame))]

    def _random_msgid(self) -> bytes:
        r = self.rng
        frame = self._forged()
        msgid = r.randrange(1 << 24)
        known = mavlink.mavlink_map.get(msgid)
        extra = known.crc_extra if known is not None else r.randrange(256)
        head = bytearray(frame[:_HEADER])
        head[7:10] = msgid.to_bytes(3, "little")
        payload = frame[_HEADER:_HEADER + frame[1]]
        return _with_crc(bytes(head), payload, msgid, extra) + frame[-_SIG:]

    def _oversize(self) -> bytes:
        return self.rng.randbytes(self.rng.randrange(1401, 4097))

    def _garbage(self) -> bytes:
        return self.rng.randbytes(self.rng.randrange(1, 65))


def _with_crc(head: bytes, payload: bytes, msgid: int, crc_extra: int) -> bytes:
    """Header ``head`` (length byte and message id set here) + payload + its valid CRC."""
    h = bytearray(head)
    h[1] = len(payload)
    h[7:10] = msgid.to_bytes(3, "little")
    body = bytes(h) + payload
    return body + crc16_mcrf4xx(body[1:] + bytes((crc_extra,)), 0xFFFF).to_bytes(2, "little")


class _Predictor:
    """The counters a keyed link gives a datagram (one codec, its counters read per call)."""

    def __init__(self) -> None:
        self.codec = Mavlink2Codec(254, 254, bytes(range(32)))

    def __call__(self, data: bytes) -> tuple[Counter, int]:
        c = self.codec.counters = LinkCounters()
        accepted = len(self.codec.decode_datagram(data))
        return Counter({k: v for k in LinkCounters.RX_DROPS if (v := getattr(c, k))}), accepted


_PREDICT = _Predictor()


def predict(data: bytes) -> tuple[Counter, int]:
    """(drop counter -> count, messages accepted) a link holding a key gives ``data``,
    before its stamp filter (which nothing here reaches: accepted is always 0)."""
    return _PREDICT(data)

"""MAVLink 2 framing, signing and checking of UDP datagrams, without sockets.

:class:`Mavlink2Codec` packs typed pymavlink messages into signed MAVLink 2
frames and splits a received datagram (one or more concatenated frames)
into accepted messages, counting every byte or frame it drops in
:class:`LinkCounters`. It never raises on received bytes.

Why not pymavlink's stream parser (``MAVLink.parse_char`` /
``parse_buffer``): it keeps partial frames across calls, so a truncated
datagram corrupts the next one; without ``robust_parsing`` it raises on
garbage; and it folds every failure into one ``BAD_DATA`` message whose only
discriminant is a reason string. Here each datagram is framed on its own
(UDP preserves boundaries) and each failure has its own counter.

Why not pymavlink's signature check (``MAVLink.check_signature``, used by
``decode`` when ``signing.secret_key`` is set): in pymavlink 2.4.50 it
records the packet's signing timestamp for the stream *before* comparing
the signature, so one forged packet with a large timestamp makes every
later genuine packet of that stream "old" and rejected. Here the signature
is verified first and only a verified timestamp is recorded. pymavlink is
still the reference for packing and signing (``MAVLink_message.pack`` with
``MAVLink.signing``) and for unpacking payloads (``MAVLink.decode``), and is
used for every message type with arrays or strings; the others (all the
co-simulation's messages) take a fast path here that produces the same bytes
and the same message objects (:func:`_plan`; ``tests/test_transport_codec.py``
compares both on every such message type of the dialect). Per frame
pymavlink's path costs ~15 us to pack and ~25 us to decode (it re-checks
the CRC, builds the header twice, loops over fields in Python); the fast path
is one precompiled ``struct`` call each way plus the message object.

The CRC (CRC-16/MCRF4XX) is ``fastcrc`` when installed (a dependency), else
a stdlib form: the reflected CRC equals the bit reversal of
``binascii.crc_hqx`` (the non-reflected CRC-CCITT, same polynomial) over the
bit-reversed bytes, init 0xFFFF (:func:`crc16_mcrf4xx`).

Order of checks per frame, each with its counter: MAVLink 1 magic
(``mavlink1``), complete header and frame (``truncated``), incompatibility
flags other than "signed" (``unsupported_flags``), message id in the
dialect (``unknown_msg``), CRC with CRC_EXTRA (``bad_crc``), signature
(``bad_signature``, ``replayed``, ``unsigned``), payload unpacking
(``decode_error``), target system/component (``wrong_target``). Bytes
outside any frame are counted in ``not_mavlink_bytes``.
"""
from __future__ import annotations

import binascii
import hashlib
import hmac
import operator
import struct
import time
from dataclasses import asdict, dataclass
from collections.abc import Mapping
from typing import Any

from cosim.errors import ScenarioError
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.keys import check_key

__all__ = ["Decoded", "LinkCounters", "Mavlink2Codec", "StateFields", "crc16_mcrf4xx",
           "resign_frame", "resign_frames", "signing_time_now"]

_MAGIC_V2 = 0xFD
_MAGIC_V1 = 0xFE
_HEADER_V2 = 10
_CRC_LEN = 2
_SIG_LEN = 13
_IFLAG_SIGNED = 0x01
#: Signing timestamps count 10 us since 2015-01-01T00:00:00Z (MAVLink message signing).
_SIGNING_EPOCH_UNIX_S = 1420070400
#: A new signing stream may start at most one minute behind our clock (as in the C library).
_NEW_STREAM_WINDOW_10US = 60 * 100_000

_REV8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _crc16_stdlib(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) with the stdlib only: reflected poly 0x8408 is
    crc_hqx's 0x1021 with every byte and the result bit-reversed (init 0xFFFF is its own
    reversal; another init is reversed on the way in)."""
    init = (_REV8[crc & 0xFF] << 8) | _REV8[crc >> 8]
    c = binascii.crc_hqx(bytes(data).translate(_REV8), init)
    return (_REV8[c & 0xFF] << 8) | _REV8[c >> 8]


try:
    from fastcrc.crc16 import mcrf4xx as _crc16_fast
except ImportError:  # pragma: no cover - fastcrc is a dependency
    _crc16_fast = None

#: CRC-16/MCRF4XX of ``data`` continuing from ``crc`` (0xFFFF to start).
crc16_mcrf4xx = _crc16_fast if _crc16_fast is not None else _crc16_stdlib

_HDR_V2 = struct.Struct("<BBBBBBBHB")
_U16 = struct.Struct("<H")
_LINK_TS = struct.Struct("<BQ")


class _Plan:
    """How to pack and unpack one message type without pymavlink's generic code.

    ``get(msg)`` gives the field values in wire order, ``unpacker`` packs and unpacks
    them, ``order`` puts unpacked values back in declaration order (the class's
    ``__init__`` arguments).
    """

    __slots__ = (
        "cls",
        "crc_extra",
        "get",
        "msgid",
        "names",
        "order",
        "size",
        "template",
        "unpacker",
    )

    def __init__(self, cls) -> None:
        self.cls, self.msgid = cls, cls.id
        self.unpacker, self.size = cls.unpacker, cls.unpacker.size
        wire = list(cls.ordered_fieldnames)
        get = operator.attrgetter(*wire)
        self.get = get if len(wire) > 1 else (lambda m, _g=get: (_g(m),))
        order = list(cls.orders)
        self.order = operator.itemgetter(*order) if len(order) > 1 else \
            (lambda t, _i=order[0]: (t[_i],))
        self.crc_extra = bytes((cls.crc_extra,))
        # What ``cls.__init__`` sets besides the fields (MAVLink_message.__init__ and the
        # generated subclass), so that a decoded message can be built without calling it.
        proto = cls(*([0] * len(cls.fieldnames)))
        self.names = tuple(cls.fieldnames)
        self.template = {k: v for k, v in vars(proto).items()
                         if k not in self.names and k not in ("_header", "_msgbuf")}


def _fast_plan(cls) -> _Plan | None:
    """A plan for ``cls`` if it has neither arrays nor strings (their pymavlink packing
    converts values), else None (pymavlink is used)."""
    fmt = bytes(cls.native_format)
    if (sum(cls.lengths) != len(cls.lengths) or b"s" in fmt or b"c" in fmt
            or str(mavlink.WIRE_PROTOCOL_VERSION) != "2.0"):
        return None
    return _Plan(cls)


_PLANS: dict[int, _Plan | None] = {mid: _fast_plan(cls) for mid, cls in mavlink.mavlink_map.items()}


def signing_time_now() -> int:
    """Current MAVLink signing time: units of 10 us since 2015-01-01 UTC."""
    return int((time.time() - _SIGNING_EPOCH_UNIX_S) * 100_000)


def resign_frame(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """``frame`` (a signed MAVLink 2 frame) with its signature replaced: the same header,
    payload and CRC, signed with ``key`` on ``link_id`` at signing time ``timestamp``.

    What a relay does to hand each receiver a frame signed with that receiver's key: the
    decoded message is the original's, bit for bit. Raises ValueError for a frame that is
    not marked signed (signing off: relay it as it is).
    """
    if len(frame) < _HEADER_V2 + _CRC_LEN + _SIG_LEN or not frame[2] & _IFLAG_SIGNED:
        raise ValueError("resign_frame needs a signed MAVLink 2 frame")
    body = frame[:-_SIG_LEN] + _LINK_TS.pack(link_id, timestamp)[:7]
    return body + hashlib.sha256(key + body).digest()[:6]


def resign_frames(frames: list[bytes], keys: list[bytes], link_id: int,
                  timestamp: int) -> list[list[bytes]]:
    """For each key, ``[resign_frame(f, key, link_id, timestamp + m) for m, f in
    enumerate(frames)]``: a relay's batch for each receiver, with each frame's signed part
    (header, payload, CRC, link id, timestamp) built once for all receivers, not once per
    receiver (the same bytes: frame m carries signing time ``timestamp + m`` whoever
    receives it; each receiver's stream still increases)."""
    tail = _LINK_TS.pack
    bodies = []
    for m, f in enumerate(frames):
        if len(f) < _HEADER_V2 + _CRC_LEN + _SIG_LEN or not f[2] & _IFLAG_SIGNED:
            raise ValueError("resign_frames needs signed MAVLink 2 frames")
        bodies.append(f[:-_SIG_LEN] + tail(link_id, timestamp + m)[:7])
    sha = hashlib.sha256
    return [[b + sha(key + b).digest()[:6] for b in bodies] for key in keys]


@dataclass
class LinkCounters:
    """Everything a link received, sent and dropped, as plain ints.

    Receive side (per frame unless noted): ``rx_datagrams``, ``rx_bytes``;
    ``accepted`` messages handed on (after the stamp filter in the link);
    drops: ``not_mavlink_bytes`` (bytes outside any frame), ``mavlink1``
    (MAVLink 1 frames, refused), ``truncated`` (frame cut short by the end
    of the datagram), ``unsupported_flags``, ``unknown_msg`` (id not in the
    dialect), ``bad_crc``, ``bad_signature`` (signature does not match our
    key, or the sender's in ``rx_keys``, or no key for the sender), ``replayed``
    (valid signature but signing timestamp not newer than the stream's last, or a
    new stream over a minute old),
    ``unsigned`` (no signature while signing is required), ``decode_error``,
    ``wrong_target`` (addressed to another system/component), ``stale`` and
    ``duplicate`` (simulation stamp older than / equal to the stream's last; these
    two and ``accepted`` are counted by the link, after its stamp filter),
    ``rx_errors`` (socket errors on receive), ``rx_kernel_drops`` (datagrams the
    kernel discarded, receive buffer full; Linux only, cumulative). ``accepted_unsigned`` counts
    accepted messages that were not authenticated (``accept_unsigned=True``,
    or no key at all); not a drop.

    Send side: ``tx_messages``, ``tx_datagrams``, ``tx_bytes``; drops:
    ``tx_errors`` (socket errors), ``tx_no_remote`` (no peer address known yet).
    """

    rx_datagrams: int = 0
    rx_bytes: int = 0
    accepted: int = 0
    accepted_unsigned: int = 0
    not_mavlink_bytes: int = 0
    mavlink1: int = 0
    truncated: int = 0
    unsupported_flags: int = 0
    unknown_msg: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    replayed: int = 0
    unsigned: int = 0
    decode_error: int = 0
    wrong_target: int = 0
    stale: int = 0
    duplicate: int = 0
    rx_errors: int = 0
    rx_kernel_drops: int = 0
    tx_messages: int = 0
    tx_datagrams: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    tx_no_remote: int = 0

    #: The receive-side drop counters (frames or, for not_mavlink_bytes, bytes).
    RX_DROPS = ("not_mavlink_bytes", "mavlink1", "truncated", "unsupported_flags", "unknown_msg",
                "bad_crc", "bad_signature", "replayed", "unsigned", "decode_error",
                "wrong_target", "stale", "duplicate", "rx_errors", "rx_kernel_drops")

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def rx_dropped(self) -> int:
        """Sum of the receive-side drop counters."""
        return sum(getattr(self, name) for name in self.RX_DROPS)


@dataclass(frozen=True, slots=True)
class Decoded:
    """One message that passed every check of :meth:`Mavlink2Codec.decode_datagram`.

    ``authenticated`` is True when the frame's signature was verified with our
    key; False for an unsigned frame let through by ``accept_unsigned`` or any
    frame on a link without a key. ``frame`` is the frame's bytes as received
    (signature included), e.g. for a relay that forwards it unchanged.
    """

    msg: Any  # a pymavlink MAVLink_message of the cosim dialect
    sysid: int
    compid: int
    authenticated: bool
    frame: bytes = b""


class Mavlink2Codec:
    """Pack and check MAVLink 2 frames for one endpoint (sysid, compid).

    Parameters
    ----------
    sysid, compid : this endpoint's MAVLink ids, stamped on every frame sent and
        used to drop received messages whose target_system/target_component
        name someone else (0 is broadcast).
    signing_key : 32-byte key, or None for no signing at all (nothing signed,
        nothing checked: only for tests and trusted set-ups).
    accept_unsigned : with a key, let unsigned frames through (``Decoded.authenticated``
        False) instead of dropping them (``unsigned``).
        Wrongly signed frames are always dropped.
    link_id : the signing link id written into outgoing signatures.
    counters : a :class:`LinkCounters` to update (a new one by default).
    rx_keys : sender sysid -> the key its frames must be signed with (a process that
        talks to several UAVs, each with its own key: the router). A signed frame from
        a sysid not in the table is ``bad_signature``. None: every frame is checked
        with ``signing_key``. Needs ``signing_key`` (what is sent unless :meth:`pack` is
        given another key).
    """

    def __init__(self, sysid: int, compid: int, signing_key: bytes | None,
                 accept_unsigned: bool = False, *, link_id: int = 0,
                 counters: LinkCounters | None = None,
                 rx_keys: Mapping[int, bytes] | None = None,
                 any_target: bool = False, light_states: bool = False) -> None:
        if not 1 <= sysid <= 255 or not 0 <= compid <= 255 or not 0 <= link_id <= 255:
            raise ScenarioError(f"MAVLink ids out of range: sysid {sysid} (1..255), "
                                f"compid {compid} (0..255), link_id {link_id} (0..255)")
        self.sysid = sysid
        self.compid = compid
        self.accept_unsigned = bool(accept_unsigned)
        self.any_target = bool(any_target)  # a relay: frames addressed to others are ours too
        # a receiver of relayed batches: COSIM_STATE as a StateFields, not a pymavlink object
        self._light_states = bool(light_states)
        self.counters = counters if counters is not None else LinkCounters()
        self._key = None if signing_key is None else check_key(signing_key)
        if rx_keys is not None and self._key is None:
            raise ScenarioError("rx_keys (a key per sender) needs a signing key")
        self._rx_keys = None if rx_keys is None else \
            {int(k): check_key(v) for k, v in rx_keys.items()}
        # Packing/signing state: seq and the signing timestamp live here.
        self._tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if self._key is not None:
            self._tx.signing.secret_key = self._key
            self._tx.signing.link_id = link_id
            self._tx.signing.sign_outgoing = True
            self._tx.signing.timestamp = signing_time_now()
        # Payload unpacking only: no key, so decode() checks no signature (we do).
        self._rx = mavlink.MAVLink(None)
        self._stream_sig_ts: dict[tuple[int, int, int], int] = {}

    @property
    def signing(self) -> bool:
        return self._key is not None

    # --- send ---------------------------------------------------------------

    def pack(self, msg: mavlink.MAVLink_message, key: bytes | None = None) -> bytes:
        """One MAVLink 2 frame for ``msg`` (signed if we have a key); advances seq.

        ``key``: sign this frame with ``key`` instead of the codec's own (the router,
        signing for each receiver with the receiver's key; ignored without signing). One
        signing timestamp counter serves every key, so each receiver's stream increases.
        Each call makes a new frame (new seq, new signing timestamp), so a
        re-send after a timeout is never mistaken for a replay.
        Raises ValueError if a field does not fit its wire type.
        """
        own = self._key
        if own is not None:
            # Follow the wall clock (the spec's rule) instead of pymavlink's +1 per frame only.
            now = signing_time_now()
            self._tx.signing.timestamp = max(self._tx.signing.timestamp, now)
            if key is not None:
                self._key = self._tx.signing.secret_key = check_key(key)
        plan = _PLANS.get(msg.id)
        try:
            if plan is not None and type(msg) is plan.cls:
                buf = self._pack_fast(msg, plan)
            else:
                buf = msg.pack(self._tx)
        except Exception as exc:  # struct.error, OverflowError, TypeError from field packing
            raise ValueError(f"cannot pack {msg.get_type()}: {exc}") from exc
        finally:
            if own is not None:
                self._key = self._tx.signing.secret_key = own
        self._tx.seq = (self._tx.seq + 1) & 0xFF
        return buf

    def _pack_fast(self, msg, plan: _Plan) -> bytes:
        """``msg.pack(self._tx)`` in one struct call (same bytes; MAVLink 2, CRC_EXTRA,
        trailing zero bytes of the payload trimmed down to one, signed if we have a key)."""
        payload = plan.unpacker.pack(*plan.get(msg))
        payload = payload.rstrip(b"\0") or payload[:1]
        tx = self._tx
        signed = self._key is not None
        body = _HDR_V2.pack(_MAGIC_V2, len(payload), _IFLAG_SIGNED if signed else 0, 0, tx.seq,
                            tx.srcSystem, tx.srcComponent, plan.msgid & 0xFFFF,
                            plan.msgid >> 16) + payload
        buf = body + _U16.pack(crc16_mcrf4xx(body[1:] + plan.crc_extra, 0xFFFF))
        if signed:
            sg = tx.signing
            buf += _LINK_TS.pack(sg.link_id, sg.timestamp)[:7]
            buf += hashlib.sha256(self._key + buf).digest()[:6]
            sg.timestamp += 1
        return buf

    # --- receive -------------------------------------------------------------

    def decode_datagram(self, data: bytes) -> list[Decoded]:
        """Every acceptable message in one datagram, in order; drops counted. Never raises."""
        out: list[Decoded] = []
        try:
            self._split(bytes(data), out)
        except Exception:  # noqa: BLE001 - hostile input must not take the process down
            self.counters.decode_error += 1
        return out

    def _split(self, data: bytes, out: list[Decoded]) -> None:
        c = self.counters
        n = len(data)
        i = 0
        while i < n:
            magic = data[i]
            if magic == _MAGIC_V2:
                if n - i < _HEADER_V2 + _CRC_LEN:
                    c.truncated += 1
                    return
                iflags = data[i + 2]
                sig_len = _SIG_LEN if iflags & _IFLAG_SIGNED else 0
                flen = _HEADER_V2 + data[i + 1] + _CRC_LEN + sig_len
                if n - i < flen:
                    c.truncated += 1
                    return
                self._frame(data[i:i + flen], iflags, out)
                i += flen
            elif magic == _MAGIC_V1:
                c.mavlink1 += 1
                i += min(8 + data[i + 1], n - i) if i + 1 < n else 1
            else:
                j = _next_magic(data, i)
                c.not_mavlink_bytes += j - i
                i = j

    def _frame(self, frame: bytes, iflags: int, out: list[Decoded]) -> None:
        c = self.counters
        if iflags & ~_IFLAG_SIGNED:
            c.unsupported_flags += 1
            return
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        msgtype = mavlink.mavlink_map.get(msgid)
        if msgtype is None:
            c.unknown_msg += 1
            return
        crc_end = _HEADER_V2 + frame[1]
        crc = frame[crc_end] | (frame[crc_end + 1] << 8)
        if crc16_mcrf4xx(frame[1:crc_end] + bytes((msgtype.crc_extra,)), 0xFFFF) != crc:
            c.bad_crc += 1
            return
        signed = bool(iflags & _IFLAG_SIGNED)
        authenticated = False
        if self._key is not None:
            if signed:
                if not self._signature_ok(frame):
                    return
                authenticated = True
            elif not self.accept_unsigned:
                c.unsigned += 1
                return
        try:
            msg = self._decode(frame, msgid, iflags, crc_end, crc)
        except Exception:  # noqa: BLE001 - any decoding failure is a counted drop
            c.decode_error += 1
            return
        if not self._for_us(msg):
            c.wrong_target += 1
            return
        out.append(Decoded(msg, frame[5], frame[6], authenticated, frame))

    def _decode(self, frame: bytes, msgid: int, iflags: int, crc_end: int, crc: int):
        """The message of a checked frame (``light_states``: a COSIM_STATE as StateFields)."""
        if msgid == _STATE_ID and self._light_states:
            payload = frame[_HEADER_V2:crc_end]
            if len(payload) < _STATE_SIZE:
                payload += bytes(_STATE_SIZE - len(payload))  # MAVLink 2 trims trailing zeros
            return StateFields(*_STATE_UNPACK(payload))
        plan = _PLANS.get(msgid)
        return self._rx.decode(bytearray(frame)) if plan is None else \
            _decode_fast(frame, plan, iflags, crc_end, crc)

    def _signature_ok(self, frame: bytes) -> bool:
        """Verify the signature (with the sender's key: ``rx_keys``), then the stream's
        timestamp; count a failure."""
        key = self._key if self._rx_keys is None else self._rx_keys.get(frame[5])
        if key is None:  # a sender we hold no key for
            self.counters.bad_signature += 1
            return False
        digest = hashlib.sha256(key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            self.counters.bad_signature += 1
            return False
        stream = (frame[-13], frame[5], frame[6])  # (link_id, sysid, compid)
        ts = int.from_bytes(frame[-12:-6], "little")
        last = self._stream_sig_ts.get(stream)
        if last is None:
            too_old = ts + _NEW_STREAM_WINDOW_10US < signing_time_now()
        else:
            too_old = ts <= last
        if too_old:
            self.counters.replayed += 1
            return False
        self._stream_sig_ts[stream] = ts
        return True

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        if self.any_target:
            return True
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)


_STATE_ID = mavlink.MAVLINK_MSG_ID_COSIM_STATE
_STATE_UNPACK = mavlink.MAVLink_cosim_state_message.unpacker.unpack_from
_STATE_SIZE = mavlink.MAVLink_cosim_state_message.unpacker.size


class StateFields:
    """A checked COSIM_STATE's fields, for a receiver of many (a controller reading the
    router's batches, ``light_states``): the same values as the pymavlink message's
    attributes (one ``struct`` call over the same payload bytes), without building that
    object, its header and its buffers for each of them. ``id`` and ``get_type()`` as
    pymavlink's."""

    __slots__ = ("step", "time_usec", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw",
                 "uav_id")
    id = _STATE_ID

    def __init__(self, step, time_usec, x, y, z, vx, vy, vz, roll, pitch, yaw, uav_id):
        # the wire order (uint64 first, uint8 last: MAVLink 2 sorts fields by size)
        self.step, self.time_usec, self.uav_id = step, time_usec, uav_id
        self.x, self.y, self.z, self.vx, self.vy, self.vz = x, y, z, vx, vy, vz
        self.roll, self.pitch, self.yaw = roll, pitch, yaw

    @staticmethod
    def get_type() -> str:
        return "COSIM_STATE"


def _decode_fast(frame: bytes, plan: _Plan, iflags: int, crc_end: int, crc: int):
    """``MAVLink.decode(frame)`` (a decoder without a key) for a checked frame of a type
    without arrays or strings: the same message object, header and buffers."""
    payload = frame[_HEADER_V2:crc_end]
    if len(payload) < plan.size:
        payload += bytes(plan.size - len(payload))  # MAVLink 2 trims trailing zeros
    m = plan.cls.__new__(plan.cls)
    d = m.__dict__
    d.update(plan.template)
    d.update(zip(plan.names, plan.order(plan.unpacker.unpack_from(payload))))
    d["_msgbuf"] = buf = bytearray(frame)
    d["_payload"] = buf[6:crc_end]  # [6:] as pymavlink 2.4.50 has it
    d["_crc"] = crc
    d["_header"] = mavlink.MAVLink_header(plan.msgid, iflags, frame[3], frame[1], frame[4],
                                          frame[5], frame[6])
    return m


def _next_magic(data: bytes, start: int) -> int:
    """Index of the next MAVLink magic byte at or after ``start``, or len(data)."""
    a = data.find(b"\xfd", start)
    b = data.find(b"\xfe", start)
    if a < 0:
        return len(data) if b < 0 else b
    return a if b < 0 or a < b else b

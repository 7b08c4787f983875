"""A MAVLink 2 link over one UDP socket: send typed messages, receive checked ones.

:class:`MavlinkUdpLink` is deliberately small (style note 10: the opposite of
``mavutil``): settings are constructor arguments, no environment variables
or module globals, no dialect chosen at import, every dropped byte or frame
counted in :attr:`MavlinkUdpLink.counters`, socket errors counted rather
than swallowed or raised. Framing and signing are in
:class:`~cosim.transport.codec.Mavlink2Codec`; stale/duplicate filtering by
simulation stamp is :class:`~cosim.transport.stamps.StampFilter`.

Example (controller side of UAV 3, plant already listening on port 14560)::

    key = load_signing_key()                      # COSIM_MAVLINK_KEY
    with MavlinkUdpLink(("127.0.0.1", 0), ("127.0.0.1", 14560),
                        sysid=sysid_for_uav(3), compid=COMPID_CONTROLLER,
                        signing_key=key) as link:
        rx = link.recv(timeout_s=0.05)
        if rx is not None and rx.msg.get_type() == "COSIM_STATE":
            state = decode_state(rx.msg)
            link.send(encode_setpoint(accel, step_to_time_ms(state.step, 20_000),
                                      rx.sysid, rx.compid))
"""
from __future__ import annotations

import select
import socket
import struct
import sys
import time
from collections import deque
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from cosim.errors import ScenarioError
from cosim.transport.codec import Decoded, LinkCounters, Mavlink2Codec
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.messages import DEFAULT_STAMP_RULES, StampRule
from cosim.transport.outbox import Outbox
from cosim.transport.stamps import StampFilter, Verdict

__all__ = ["Address", "MavlinkUdpLink", "Received"]

Address = tuple[str, int]
_MAX_DATAGRAM = 65535
#: Linux SO_RXQ_OVFL (asm-generic/socket.h): the kernel reports, with each datagram,
#: how many datagrams it has dropped on this socket so far (receive buffer full).
_SO_RXQ_OVFL = 40
_OVFL_CMSG_SPACE = socket.CMSG_SPACE(4) if hasattr(socket, "CMSG_SPACE") else 0


@dataclass(frozen=True, slots=True)
class Received:
    """One accepted message.

    Attributes
    ----------
    msg : the pymavlink message (``msg.get_type()``, fields as attributes).
    sysid, compid : the sender's ids from the frame header.
    authenticated : signature verified with the link's key.
    stamp : the simulation stamp the stamp rule read (None if the type has no rule).
    addr : the UDP address it came from.
    frame : the MAVLink frame as received (bytes, signature included).
    """

    msg: Any
    sysid: int
    compid: int
    authenticated: bool
    stamp: int | None
    addr: Address
    frame: bytes = b""


class MavlinkUdpLink:
    """MAVLink 2 over UDP for one endpoint.

    Parameters
    ----------
    local_addr : (host, port) to bind; port 0 picks a free one (see :attr:`local_addr`).
    remote_addr : (host, port) to send to, or None to learn it from the first
        accepted message (authenticated, when signing is on) and follow the
        latest one after that.
    sysid, compid : this endpoint's MAVLink ids (UAV index + 1; plant 1, controller 191).
    signing_key : 32-byte key; outgoing frames are signed, incoming frames must be
        signed with it. None turns signing off entirely.
    rx_keys : sender sysid -> key: incoming frames must be signed with their sender's key
        (a link that serves several UAVs, each with its own key: the router); needs
        ``signing_key``.
    tx_keys : destination address -> key: frames sent there are signed with that key
        (the receiver's), others with ``signing_key``.
    accept_unsigned : with a key, accept unsigned frames too (counted).
    link_id : signing link id of outgoing frames.
    stamp_rules : message name -> rule giving ``(subkey, stamp)``; messages of these
        types are dropped as stale/duplicate per stream ``(sysid, compid, msgid,
        subkey)``. Default :data:`~cosim.transport.messages.DEFAULT_STAMP_RULES`;
        ``{}`` disables the filter (use :attr:`stamps` or your own StampFilter).
    max_datagram_bytes : largest datagram :meth:`send_many` builds (frames never split).
    rcvbuf_bytes : SO_RCVBUF to request (Linux doubles it and caps it at
        ``net.core.rmem_max``); the default 212992 B holds about 250 small
        datagrams. On Linux, datagrams the kernel dropped because the buffer was
        full are counted in ``rx_kernel_drops`` (reported with the next datagram
        that does arrive).
    impairment : an object with ``active`` and ``model_for(dest)`` (a
        :class:`cosim.net.impair.Impairment`): every datagram sent goes through it
        (:class:`~cosim.transport.outbox.Outbox`); None or inactive: sent as it is.
        Delayed copies are sent by :meth:`recv` / :meth:`recv_all` / :meth:`send`
        when due (and by :meth:`flush`), so a process that waits in :meth:`recv`
        never holds them back.

    Every method that reads the network returns normally whatever arrives; only
    set-up mistakes raise (ScenarioError) and packing a field out of range raises
    ValueError. Not thread-safe: use one link per thread.
    """

    def __init__(self, local_addr: Address, remote_addr: Address | None, sysid: int, compid: int,
                 signing_key: bytes | None, accept_unsigned: bool = False, *, link_id: int = 0,
                 stamp_rules: Mapping[str, StampRule] | None = None,
                 max_datagram_bytes: int = 1400, rcvbuf_bytes: int | None = None,
                 impairment=None, rx_keys: Mapping[int, bytes] | None = None,
                 tx_keys: Mapping[Address, bytes] | None = None,
                 any_target: bool = False, light_states: bool = False) -> None:
        self.counters = LinkCounters()
        self._codec = Mavlink2Codec(sysid, compid, signing_key, accept_unsigned,
                                    link_id=link_id, counters=self.counters, rx_keys=rx_keys,
                                    any_target=any_target, light_states=light_states)
        self._tx_keys = dict(tx_keys or {})
        self._rules = self._rules_by_id(DEFAULT_STAMP_RULES if stamp_rules is None else stamp_rules)
        self.stamps = StampFilter()
        self._remote = remote_addr
        self._learn_remote = remote_addr is None
        self._max_datagram = int(max_datagram_bytes)
        self._queue: deque[Received] = deque()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            if rcvbuf_bytes is not None:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            self._sock.bind(local_addr)
        except OSError as exc:
            self._sock.close()
            raise ScenarioError(f"cannot bind MAVLink UDP link to {local_addr}: {exc}") from exc
        self._kernel_drops = self._enable_kernel_drop_count()
        self.outbox = Outbox(self._sock, impairment)
        #: outboxes flushed with this link's own (e.g. the router's relay socket)
        self._outboxes: list[Outbox] = [self.outbox] if self.outbox.impaired else []

    def add_outbox(self, outbox: Outbox) -> None:
        """Flush ``outbox`` too whenever this link looks at its socket (:meth:`recv`)."""
        if outbox.impaired:
            self._outboxes.append(outbox)

    def flush(self) -> None:
        """Send the delayed datagrams that are due (see ``impairment``)."""
        for ob in self._outboxes:
            ob.flush()

    def next_due(self) -> float | None:
        """When (``time.monotonic``) the next delayed datagram is due; None if none waits."""
        return self._next_due()

    def _next_due(self) -> float | None:
        due = [t for t in (ob.next_due() for ob in self._outboxes) if t is not None]
        return min(due) if due else None

    def _enable_kernel_drop_count(self) -> bool:
        if not sys.platform.startswith("linux") or not _OVFL_CMSG_SPACE:
            return False
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
        except OSError:
            return False
        return True

    @staticmethod
    def _rules_by_id(rules: Mapping[str, StampRule]) -> dict[int, StampRule]:
        by_id: dict[int, StampRule] = {}
        for name, rule in rules.items():
            msgid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msgid is None:
                raise ScenarioError(f"stamp rule for unknown MAVLink message {name!r}")
            by_id[msgid] = rule
        return by_id

    # --- addresses, lifetime --------------------------------------------------------

    @property
    def local_addr(self) -> Address:
        """The bound (host, port)."""
        return self._sock.getsockname()

    @property
    def remote_addr(self) -> Address | None:
        """Where :meth:`send` goes (given, or learned)."""
        return self._remote

    @remote_addr.setter
    def remote_addr(self, addr: Address | None) -> None:
        """Set the peer (None: learn it again from the next accepted message)."""
        self._remote = addr
        self._learn_remote = addr is None

    @property
    def rcvbuf_bytes(self) -> int:
        """The socket's receive buffer size as the kernel reports it."""
        return self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)

    @property
    def sysid(self) -> int:
        return self._codec.sysid

    @property
    def compid(self) -> int:
        return self._codec.compid

    def fileno(self) -> int:
        """The socket's descriptor, for a caller's own ``select``/``selectors`` loop."""
        return self._sock.fileno()

    def close(self) -> None:
        self.outbox.close()
        self._sock.close()

    def __enter__(self) -> MavlinkUdpLink:  # noqa: PYI034 - a final class
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- send ---------------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message, addr: Address | None = None) -> bool:
        """Pack (sign) ``msg`` into its own datagram and send it; False if it was not sent.

        Call again with the same message to re-send: it is re-packed with a new
        seq and signing timestamp, and the receiver's stamp filter decides
        whether the content is new.
        """
        return self._send_datagram(self._codec.pack(msg, self._tx_key(addr)), 1, addr)

    def send_many(self, msgs: Iterable[mavlink.MAVLink_message],
                  addr: Address | None = None, frames_after: Iterable[bytes] = ()) -> bool:
        """Send several messages, concatenated into as few datagrams as fit
        ``max_datagram_bytes`` (e.g. a swarm's 13 COSIM_STATE frames, 114 bytes each
        signed). True if every datagram was sent. All messages are packed before
        anything is sent, so a field out of range sends nothing. ``frames_after``:
        frames sent as they are after the packed ones (a frame relayed unchanged,
        its sender's signature and all)."""
        key = self._tx_key(addr)
        frames = [self._codec.pack(m, key) for m in msgs]
        frames.extend(frames_after)
        ok = True
        chunk: list[bytes] = []
        size = 0
        for frame in frames:
            if chunk and size + len(frame) > self._max_datagram:
                ok &= self._send_datagram(b"".join(chunk), len(chunk), addr)
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        if chunk:
            ok &= self._send_datagram(b"".join(chunk), len(chunk), addr)
        return ok

    def _tx_key(self, addr: Address | None) -> bytes | None:
        """The key frames to ``addr`` (None: the remote) are signed with (None: our own)."""
        if not self._tx_keys:
            return None
        return self._tx_keys.get(addr if addr is not None else self._remote)

    def _send_datagram(self, data: bytes, n_msgs: int, addr: Address | None) -> bool:
        c = self.counters
        dest = addr if addr is not None else self._remote
        if dest is None:
            c.tx_no_remote += n_msgs
            return False
        try:
            self.outbox.send(data, dest)
        except OSError:  # buffer full (BlockingIOError), unreachable, closed...
            c.tx_errors += n_msgs
            return False
        c.tx_messages += n_msgs
        c.tx_datagrams += 1
        c.tx_bytes += len(data)
        return True

    # --- receive ------------------------------------------------------------------

    def recv(self, timeout_s: float = 0.0) -> Received | None:
        """The next accepted message, waiting at most ``timeout_s`` seconds (0: poll).

        Returns None on timeout. Dropped input is counted, never raised. Under a
        flood of rejected datagrams the call still returns by its deadline (it
        checks the clock every 256 datagrams).
        """
        deadline = time.monotonic() + max(0.0, timeout_s)
        if self._outboxes:
            return self._recv_flushing(deadline)
        while True:
            reads = 0
            while not self._queue and self._read_one():
                reads += 1
                if reads % 256 == 0 and time.monotonic() >= deadline:
                    break
            if self._queue:
                return self._queue.popleft()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or not self._wait_readable(remaining):
                return None

    def _recv_flushing(self, deadline: float) -> Received | None:
        """:meth:`recv` with impaired outboxes: their delayed datagrams are sent when due,
        and the wait for input never outlasts the next one's release time."""
        while True:
            self.flush()
            reads = 0
            while not self._queue and self._read_one():
                reads += 1
                if reads % 256 == 0 and time.monotonic() >= deadline:
                    break
            if self._queue:
                return self._queue.popleft()
            now = time.monotonic()
            if now >= deadline:
                return None
            due = self._next_due()
            wait = deadline - now if due is None else min(deadline - now, max(0.0, due - now))
            if not self._wait_readable(wait) and (due is None or wait >= deadline - now):
                return None

    def recv_all(self, max_datagrams: int = 4096) -> list[Received]:
        """Every accepted message available now (reading at most ``max_datagrams``), no waiting."""
        self.flush()
        for _ in range(max_datagrams):
            if not self._read_one():
                break
        out = list(self._queue)
        self._queue.clear()
        return out

    def _wait_readable(self, timeout_s: float) -> bool:
        try:
            readable, _, _ = select.select([self._sock], [], [], timeout_s)
        except (OSError, ValueError):  # closed socket, interrupted
            self.counters.rx_errors += 1
            return False
        return bool(readable)

    def _read_one(self) -> bool:
        """Read and process one datagram; False when none is waiting."""
        c = self.counters
        try:
            if self._kernel_drops:
                data, ancillary, _flags, addr = self._sock.recvmsg(_MAX_DATAGRAM, _OVFL_CMSG_SPACE)
                for level, kind, value in ancillary:
                    if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(value) >= 4:
                        dropped = struct.unpack("=I", value[:4])[0]
                        c.rx_kernel_drops = max(c.rx_kernel_drops, dropped)
            else:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # e.g. ECONNREFUSED after an ICMP port unreachable
            c.rx_errors += 1
            return False
        c.rx_datagrams += 1
        c.rx_bytes += len(data)
        for d in self._codec.decode_datagram(data):
            self._accept(d, addr)
        return True

    def _accept(self, d: Decoded, addr: Address) -> None:
        c = self.counters
        stamp = None
        rule = self._rules.get(d.msg.id)
        if rule is not None:
            try:
                subkey, stamp = rule(d.msg)
            except Exception:  # noqa: BLE001 - a rule failing on a message is a counted drop
                c.decode_error += 1
                return
            verdict = self.stamps.judge(self._stream(d, subkey), stamp)
            if verdict is Verdict.DUPLICATE:
                c.duplicate += 1
                return
            if verdict is Verdict.STALE:
                c.stale += 1
                return
        c.accepted += 1
        if not d.authenticated:
            c.accepted_unsigned += 1
        if self._learn_remote and (d.authenticated or not self._codec.signing):
            self._remote = addr
        self._queue.append(Received(d.msg, d.sysid, d.compid, d.authenticated, stamp, addr,
                                    d.frame))

    @staticmethod
    def _stream(d: Decoded, subkey: Hashable) -> Hashable:
        return (d.sysid, d.compid, d.msg.id, subkey)

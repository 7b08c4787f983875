"""Send :class:`~cosim.transport.fuzz.FuzzFrames` to every port of a running swarm.

On a loopback a datagram is lost only when the receiving socket's buffer is full;
:func:`send_fuzz` avoids that by flow control on the kernel's own figures (Linux
``/proc/net/udp``: each socket's receive queue and drop count), never on a clock:
after every ``batch`` rounds it waits until each port's queue is below ``low_water_bytes``,
and at the end until every queue has been empty once (so every datagram sent has been
read by its process), with a deadline that only bounds a stopped swarm. The sockets'
drop counts before and after are reported, so a datagram the kernel did drop is known.

A queue seen empty means the datagram was read, not yet that its counters were updated:
so one more 1-byte datagram (:data:`SENTINEL`, ``not_mavlink_bytes`` 1) goes to every
port and is waited for in the same way. A process reads datagrams one after the other, so
once it has read its sentinel, every fuzz datagram before it is counted; only the
sentinels themselves may still be in hand when the caller stops the swarm
(``FuzzReport.in_flight``).
"""
from __future__ import annotations

import socket
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cosim.transport.fuzz import FuzzFrames, predict

__all__ = ["SENTINEL", "FuzzReport", "send_fuzz", "udp_socket_stats"]

#: sent to every port after the fuzz (see the module doc)
SENTINEL = b"\x00"


def udp_socket_stats(ports: Sequence[int], host: str = "127.0.0.1") -> dict[int, tuple[int, int]]:
    """port -> (receive queue, bytes; drops, datagrams) of the UDP sockets bound to
    ``host:port`` (Linux ``/proc/net/udp``); a port without a socket is missing."""
    hexhost = "".join(f"{int(b):02X}" for b in reversed(host.split(".")))
    want = {f"{hexhost}:{p:04X}": p for p in ports}
    out: dict[int, tuple[int, int]] = {}
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        p = want.get(f[1])
        if p is not None:
            out[p] = (int(f[4].split(":")[1], 16), int(f[-1]))
    return out


@dataclass
class FuzzReport:
    """What :func:`send_fuzz` sent and what the receiving links must have counted.

    ``sent`` : datagrams by kind; ``expected`` : drop counter -> count, summed over every
    datagram (:func:`~cosim.transport.fuzz.predict`); ``expected_accepted`` : messages a
    keyed link would accept (0); ``kernel_drops`` : datagrams the receiving sockets'
    kernels dropped meanwhile (any sender's); ``max_per_datagram`` : the largest count one
    datagram adds to each counter (what one kernel drop can take off it); ``in_flight`` :
    what the sentinels (in ``expected``, not in ``sent``) add, which a swarm stopped at
    once may not have counted.
    """

    sent: Counter = field(default_factory=Counter)
    expected: Counter = field(default_factory=Counter)
    expected_accepted: int = 0
    kernel_drops: int = 0
    max_per_datagram: Counter = field(default_factory=Counter)
    in_flight: Counter = field(default_factory=Counter)

    @property
    def total(self) -> int:
        return sum(self.sent.values())


def _wait_queues(ports: Sequence[int], below: int, deadline: float, host: str) -> None:
    """Until every port's receive queue is below ``below`` bytes (0: has been empty)."""
    pending = set(ports)
    while pending:
        stats = udp_socket_stats(sorted(pending), host)
        for p in list(pending):
            if p not in stats:
                raise RuntimeError(f"no socket on {host}:{p}: the swarm has stopped")
            if stats[p][0] <= below:
                pending.discard(p)
        if pending:
            if time.monotonic() > deadline:
                raise RuntimeError(f"ports {sorted(pending)} not read (the swarm is stuck)")
            time.sleep(0.005)


def send_fuzz(ports: Sequence[int], count: int, n: int, seed: int, *, host: str = "127.0.0.1",
              batch: int = 8, low_water_bytes: int = 32768, deadline_s: float = 600.0
              ) -> FuzzReport:
    """``count`` datagrams of :class:`FuzzFrames` (``n`` UAVs, ``seed``), round robin over
    ``ports``; returns once every one has been read by its receiver."""
    frames = FuzzFrames(n, seed)
    rep = FuzzReport()
    drops0 = sum(d for _, d in udp_socket_stats(ports, host).values())
    deadline = time.monotonic() + deadline_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        k = 0
        while k < count:
            for port in ports[:count - k]:
                kind, data = next(frames)
                counts, accepted = predict(data)
                rep.sent[kind] += 1
                rep.expected.update(counts)
                rep.expected_accepted += accepted
                for name, c in counts.items():
                    rep.max_per_datagram[name] = max(rep.max_per_datagram[name], c)
                sock.sendto(data, (host, port))
                k += 1
            if k % (batch * len(ports)) < len(ports):
                _wait_queues(ports, low_water_bytes, deadline, host)
        _wait_queues(ports, 0, deadline, host)
        for port in ports:
            sock.sendto(SENTINEL, (host, port))
            rep.in_flight.update(predict(SENTINEL)[0])
        rep.expected.update(rep.in_flight)
        _wait_queues(ports, 0, deadline, host)
    rep.kernel_drops = sum(d for _, d in udp_socket_stats(ports, host).values()) - drops0
    return rep

"""Datagrams leaving one UDP socket, through an optional network impairment.

:class:`Outbox` is the one place where a co-simulation process's datagrams
leave it (:class:`~cosim.transport.link.MavlinkUdpLink` sends through one, the
router's relay socket through another), so an impairment set here covers every
link. Without an impairment :meth:`Outbox.send` is one ``sendto``. With one
(an object with ``model_for(dest)``, see :class:`cosim.net.impair.Impairment`),
each datagram goes through the model of its destination's link, which returns
the copies to deliver and when; copies due now are sent at once, later ones
are kept in a heap by release time and sent by :meth:`Outbox.flush`. The owner
calls ``flush`` whenever it looks at its socket and never sleeps past
:meth:`Outbox.next_due` (``MavlinkUdpLink.recv`` does both), so a delay costs
its own length and no more. Copies still pending when the socket is closed
are discarded (counted in ``discarded``).
"""
from __future__ import annotations

import heapq
import socket
import time

__all__ = ["Outbox"]

Address = tuple[str, int]


class Outbox:
    """Send datagrams on ``sock``, impaired per destination by ``impairment`` (or not)."""

    __slots__ = ("_heap", "_impair", "_seq", "_sock", "deferred_errors", "discarded")

    def __init__(self, sock: socket.socket, impairment=None):
        self._sock = sock
        self._impair = impairment if impairment is not None and impairment.active else None
        self._heap: list[tuple[float, int, bytes, Address]] = []
        self._seq = 0
        self.deferred_errors = 0  # socket errors when a delayed copy was sent
        self.discarded = 0        # delayed copies never sent (the outbox was closed first)

    @property
    def impaired(self) -> bool:
        return self._impair is not None

    def send(self, data: bytes, dest: Address) -> None:
        """Send ``data`` to ``dest`` now (or as the impairment says). Raises OSError as
        ``sendto`` does for a copy sent at once; a delayed copy's error is counted."""
        if self._impair is None:
            self._sock.sendto(data, dest)
            return
        model = self._impair.model_for(dest)
        if model is None:
            self.flush()
            self._sock.sendto(data, dest)
            return
        now = time.monotonic()
        self.flush(now)
        err = None
        for release_s, copy in model.apply(now, data):
            if release_s <= now:
                try:
                    self._sock.sendto(copy, dest)
                except OSError as exc:
                    err = err or exc
            else:
                self._seq += 1
                heapq.heappush(self._heap, (release_s, self._seq, copy, dest))
        if err is not None:
            raise err

    def flush(self, now: float | None = None) -> None:
        """Send every delayed copy whose release time has come, oldest first."""
        heap = self._heap
        if not heap:
            return
        now = time.monotonic() if now is None else now
        while heap and heap[0][0] <= now:
            _, _, data, dest = heapq.heappop(heap)
            try:
                self._sock.sendto(data, dest)
            except OSError:
                self.deferred_errors += 1

    def next_due(self) -> float | None:
        """The release time (``time.monotonic()``) of the next delayed copy, or None."""
        return self._heap[0][0] if self._heap else None

    def close(self) -> None:
        self.discarded += len(self._heap)
        self._heap.clear()

"""Stale and duplicate detection by simulation-time stamp.

Every time-critical message of the co-simulation carries an integer stamp
of simulation time (a step index, or milliseconds of simulation time), and
each stream of such messages must move forward: lock-stepped peers re-send
on a timeout, so a late original, a re-sent copy that crossed the answer, or
a datagram delayed by the network must not be taken for new data.

A *stream* is whatever key the caller chooses; :class:`MavlinkUdpLink` uses
``(sysid, compid, msgid, subkey)`` where the subkey comes from the message's
stamp rule (``uav_id`` for COSIM_STATE, the target for set-points), see
:data:`cosim.transport.messages.DEFAULT_STAMP_RULES`.

For one stream, with ``last`` the highest stamp accepted so far:

- ``stamp > last`` (or the first stamp) -> :attr:`Verdict.FRESH`, recorded;
- ``stamp == last`` -> :attr:`Verdict.DUPLICATE`;
- ``stamp < last`` -> :attr:`Verdict.STALE`.

Gaps (``stamp > last + 1``) are fresh: the filter only orders, the lock-step
scheduler decides whether a gap is an error.
"""
from __future__ import annotations

import enum
from collections.abc import Hashable

__all__ = ["StampFilter", "Verdict"]


class Verdict(enum.IntEnum):
    """The judgement of one stamp against its stream."""

    FRESH = 0
    DUPLICATE = 1
    STALE = 2


class StampFilter:
    """Per-stream monotonic filter of integer stamps (see the module docstring)."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: dict[Hashable, int] = {}

    def judge(self, stream: Hashable, stamp: int) -> Verdict:
        """Judge ``stamp`` on ``stream``; a fresh stamp becomes the stream's last."""
        last = self._last.get(stream)
        if last is None or stamp > last:
            self._last[stream] = stamp
            return Verdict.FRESH
        return Verdict.DUPLICATE if stamp == last else Verdict.STALE

    def last(self, stream: Hashable) -> int | None:
        """The highest stamp accepted on ``stream``, or None."""
        return self._last.get(stream)

    def reset(self, stream: Hashable | None = None) -> None:
        """Forget one stream (or all), e.g. when a peer restarts its run at step 0."""
        if stream is None:
            self._last.clear()
        else:
            self._last.pop(stream, None)

    def __len__(self) -> int:
        return len(self._last)

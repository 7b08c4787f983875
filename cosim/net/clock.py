"""The clock policies of a UDP run, one small class each: who waits for whom.

``lockstep`` (deterministic, bit-equal to the in-process run): the recorder
waits for all N states of step n, the router relays the batch as soon as it is
complete, the run loop waits for every live controller's set-point n, and each
plant holds state n until its set-point n (or the router's tick) arrives.

``realtime`` (hardware in the loop): the router sends the plants the start
epoch; the plants pace themselves; the router relays batch n when complete or
half a period late with the missing UAVs' last states; the recorder never waits
for set-points (it records the newest copy of each).

Each policy answers the questions the orchestrator (:class:`start`,
:meth:`gather_states`, :meth:`setpoints`), the router (:meth:`after_pump`,
``drops_late_states``) and the plant process (:meth:`run_plant`) ask; nothing
else tests the clock's name.
"""
from __future__ import annotations

import time

from cosim.errors import ScenarioError
from cosim.transport.messages import encode_timesync_request

from .options import CLOCK_NAMES

__all__ = ["CLOCK_NAMES", "Lockstep", "Realtime", "get_clock"]


class Lockstep:
    name = "lockstep"
    drops_late_states = False  # a state of a relayed step is a plant's re-send

    def start(self, swarm) -> None:
        """Nothing to send: step 0 starts when every plant's state 0 is in."""

    def after_pump(self, router) -> None:
        """The batch is relayed by the recorder's call (:meth:`gather_states`)."""

    def on_plant_hello(self, router, j: int) -> None:
        """A plant's HEARTBEAT: nothing to answer (its state 0 starts the lock step)."""

    def gather_states(self, swarm, k: int) -> dict:
        """Wait for the N states of step ``k`` and relay them at once (so the controllers
        compute while the run loop evaluates its own law, for the metrics)."""
        d = swarm.wait_states(k)
        if k > swarm.router.relayed:
            swarm.router.forward(k, d)
        return d

    def setpoints(self, swarm, k: int) -> dict:
        """Every live controller's set-point of step ``k`` (waits for them)."""
        if k > swarm.router.relayed:
            swarm.router.forward(k, swarm.cur)
        swarm.wait_setpoints(k)
        return swarm.router.sp.get(k, {})

    def run_plant(self, server) -> None:
        server.run_lockstep()


class Realtime:
    name = "realtime"
    drops_late_states = True   # its step went without it (the last state, held)

    def start(self, swarm) -> None:
        """The start epoch (TIMESYNC request, ts1 = Unix ns of step 0) to every plant."""
        r = swarm.router
        r.t0 = time.time() + 0.5  # the start epoch must reach every plant first
        for i in range(swarm.n):
            for _ in range(3):
                r.link.send(encode_timesync_request(int(r.t0 * 1e9)), swarm.ports.plant(i))

    def on_plant_hello(self, router, j: int) -> None:
        """A plant still saying hello after the start (its three copies of the epoch were
        lost: an impaired network) gets the epoch again, until its first state arrives."""
        if router.t0 is not None and j not in router.last_state:
            router.link.send(encode_timesync_request(int(router.t0 * 1e9)), router.ports.plant(j))

    def after_pump(self, router) -> None:
        """Relay every complete step at once, and a step whose deadline (half a period
        after its wall-clock time) has passed with the missing UAVs' last states.
        Relaying is the router's job, independent of the recorder (the run loop): a slow
        recorder lags, the swarm's loop does not. Steps more than two periods old when
        their turn comes are skipped (counted), so a stalled router catches up."""
        if router.t0 is None:
            return
        due = int((time.time() - router.t0) / router.dt - 0.5)
        first = router.relayed + 1
        if due - first > 2:
            router.stats["relay_skipped_steps"] += due - 2 - first
            first = due - 2
        for s in range(first, max(router.states, default=-1) + 1):
            d = router.states.get(s, {})
            if len(d) == router.n:
                router.forward(s, d)
            elif s <= due and all(j in d or j in router.last_state for j in range(router.n)):
                router.forward(s, router.fill(s, d))
            else:
                break

    def gather_states(self, swarm, k: int) -> dict:
        """Step ``k``'s states by its deadline (half a period late), the missing UAVs'
        last states held (counted); waits longer only for a UAV never heard from."""
        r = swarm.router
        deadline = r.t0 + (k + 0.5) * swarm.dt
        return swarm.wait_states(k, deadline)

    def setpoints(self, swarm, k: int) -> dict:
        swarm.router.pump(0.0)
        swarm.supervise()
        return {j: v for j, (s, v) in swarm.router.latest_sp.items()}

    def run_plant(self, server) -> None:
        server.run_realtime()


_CLOCKS = {c.name: c for c in (Lockstep, Realtime)}
assert tuple(_CLOCKS) == CLOCK_NAMES


def get_clock(name: str):
    """A new policy object for clock ``name``."""
    try:
        return _CLOCKS[name]()
    except KeyError:
        raise ScenarioError(f"clock {name!r}: choose one of {', '.join(CLOCK_NAMES)}") from None

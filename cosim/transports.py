"""The table of transports by name: how a run's plant and controllers are connected.

A transport turns a run's set-up into the run loop's ``(plant, controller)``
pair (:func:`cosim.runloop.run_loop` sees only that pair, never the transport).
``inproc`` builds the plant in this process; ``udp`` starts a plant and a
controller process per UAV behind a MAVLink router (:mod:`cosim.net`).

A new transport is one :func:`register_transport` call and its module::

    from cosim.transports import register_transport

    def start_loopback(setup):          # a TransportSetup
        plant = make_plant(setup.plant_kind, setup.sc, setup.init, setup.dt_s, setup.seed)
        return MyPlantWrapper(plant), setup.controller

    register_transport("loopback", start_loopback)

The start function gets a :class:`TransportSetup` and returns an object with
the :class:`cosim.plants.base.Plant` interface and one with the controller's
``step(pos_m, vel_mps, dt_s, want_H)`` (plus ``roles`` and ``layers``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import ScenarioError

__all__ = [
    "TransportSetup",
    "register_transport",
    "start_transport",
    "transport_names",
    "unregister_transport",
]


@dataclass(frozen=True)
class TransportSetup:
    """Everything a transport needs to start a run.

    ``sc``: the scenario; ``opts``: the run's :class:`cosim.run.RunOptions`;
    ``init``: the seeded initial state; ``controller``: the run's
    :class:`controllers.swarm.SwarmController` (the recorder's, for the metrics);
    ``plant_kind`` / ``controller_name``: registry names; ``seed``; ``dt_s``: the
    control period, s; ``out``: the run directory.
    """

    sc: object
    opts: object
    init: object
    controller: object
    plant_kind: str
    controller_name: str
    seed: int
    dt_s: float
    out: Path


_TRANSPORTS: dict[str, Callable] = {}


def register_transport(name: str, start: Callable, *, replace: bool = False) -> None:
    """Add transport ``name``: ``start(TransportSetup) -> (plant, controller)``."""
    if name in _TRANSPORTS and not replace:
        raise ValueError(f"transport {name!r} is already registered")
    _TRANSPORTS[name] = start


def unregister_transport(name: str) -> None:
    """Remove transport ``name`` (tests that register a toy transport clean up with this)."""
    _TRANSPORTS.pop(name, None)


def transport_names() -> tuple[str, ...]:
    return tuple(_TRANSPORTS)


def start_transport(name: str, sc, opts, init, controller, plant_kind: str,
                    controller_name: str, seed: int, dt_s: float, out: Path):
    """Start transport ``name``; the run loop's ``(plant, controller)``."""
    try:
        start = _TRANSPORTS[name]
    except KeyError:
        raise ScenarioError(f"unknown transport {name!r}; choose one of "
                            f"{', '.join(transport_names())}") from None
    return start(TransportSetup(sc, opts, init, controller, plant_kind, controller_name,
                                int(seed), float(dt_s), Path(out)))


def _start_inproc(s: TransportSetup):
    from cosim.compiled import warm_up
    from cosim.plants.registry import get_plant

    spec = get_plant(s.plant_kind)
    plant = spec.make(s.sc, s.init, s.dt_s, s.seed, None)
    # compile or load the kernels now, not in the timed loop (cosim.compiled)
    warm_up(s.controller, s.init, s.dt_s, aircraft=spec.aircraft, run_loop=True)
    return plant, s.controller


def _start_udp(s: TransportSetup):
    from cosim.net.orchestrator import start_swarm

    return start_swarm(s.sc, s.opts, s.init, s.controller, s.plant_kind, s.controller_name,
                       s.seed, s.dt_s, s.out)


register_transport("inproc", _start_inproc)
register_transport("udp", _start_udp)

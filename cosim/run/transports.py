"""The table of transports by name: how a run's plant and controllers are connected.

A transport turns a run's set-up into the run loop's ``(plant, controller)``
pair (:func:`cosim.loop.runloop.run_loop` sees only that pair, never the transport).
``inproc`` builds the plant in this process; ``udp`` starts a plant and a
controller process per UAV behind a MAVLink router (:mod:`cosim.net`).

The table is a :class:`controllers.table.Registry` (:data:`TRANSPORTS`) of
:class:`TransportSpec`; a new transport is one ``TRANSPORTS.register`` call (or
:func:`register_transport`) and its module::

    from cosim.run.transports import TransportSpec, TRANSPORTS

    def start_loopback(setup):          # a TransportSetup
        plant = make_plant(setup.plant_kind, setup.sc, setup.init, setup.dt_s, setup.seed)
        return MyPlantWrapper(plant), setup.controller

    TRANSPORTS.register(TransportSpec("loopback", start_loopback))

What a run allows depends on the spec's fields, never on its name: ``in_process`` (the
plant and the whole swarm's controller are in this process: the control delay, the
set-point loss and the laws that are ``inproc_only``), ``networked`` (processes talk over
a network: ``[net]``, ``[net.impair]`` and the UDP options apply, the processes load the
scenario from a file and a sweep gives each run its own block of ports),
``marks_run_dir`` (the default run directory's name carries ``-<name>``), ``options``
(the network options of :class:`cosim.net.options.NetOptions`, by field name, that act
on it: any other given for a run of it is refused, never ignored) and ``loop_viewer``
(the run loop sends ``--telemetry-out``, :mod:`cosim.net.viewer`; else the transport
does, as the UDP router).

The start function gets a :class:`TransportSetup` and returns an object with
the :class:`cosim.plants.base.Plant` interface and one with the controller's
``step(pos_m, vel_mps, dt_s, want_H)`` (plus ``roles`` and ``layers``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from controllers.table import Registry

__all__ = [
    "TRANSPORTS",
    "VIEWER_OPTIONS",
    "option_flag",
    "refuse_idle_options",
    "TransportSetup",
    "TransportSpec",
    "register_transport",
    "start_transport",
    "get_transport",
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


@dataclass(frozen=True)
class TransportSpec:
    """One transport of the table: ``start(TransportSetup) -> (plant, controller)`` and
    what it allows (the module docstring)."""

    name: str
    start: Callable
    in_process: bool = True
    networked: bool = False
    marks_run_dir: bool = True
    options: frozenset = frozenset()
    loop_viewer: bool = True


#: every transport by name, in the order they were registered
TRANSPORTS: Registry[TransportSpec] = Registry("transport")
unregister_transport = TRANSPORTS.unregister
transport_names = TRANSPORTS.names
get_transport = TRANSPORTS.get


def register_transport(name: str, start: Callable, *, replace: bool = False,
                       **capabilities) -> TransportSpec:
    """``TRANSPORTS.register(TransportSpec(name, start, **capabilities))``."""
    return TRANSPORTS.register(TransportSpec(name, start, **capabilities), replace=replace)


def option_flag(key: str) -> str:
    """The command-line option of network option ``key`` (``signing`` -> ``--no-signing``)."""
    return "--no-signing" if key == "signing" else "--" + key.replace("_", "-")


def refuse_idle_options(name: str, net: dict | None) -> None:
    """A ScenarioError (one line) for a network option in ``net`` (given, not None) that
    does nothing for transport ``name`` (not in its ``options``), naming the transports
    it is for."""
    from cosim.errors import ScenarioError

    spec = get_transport(name)
    idle = sorted(k for k, v in (net or {}).items() if v is not None and k not in spec.options)
    if idle:
        flags = ", ".join(option_flag(k) for k in idle)
        takers = [t for t in transport_names() if idle[0] in get_transport(t).options]
        where = " or ".join(f"--transport {t}" for t in takers) or "no transport"
        raise ScenarioError(f"{flags}: does nothing for --transport {name} (an option of "
                            f"{where})")


def start_transport(name: str, sc, opts, init, controller, plant_kind: str,
                    controller_name: str, seed: int, dt_s: float, out: Path):
    """Start transport ``name``; the run loop's ``(plant, controller)``."""
    start = get_transport(name).start
    return start(TransportSetup(sc, opts, init, controller, plant_kind, controller_name,
                                int(seed), float(dt_s), Path(out)))


def _start_inproc(s: TransportSetup):
    from cosim.loop.compiled import warm_up
    from cosim.plants.registry import get_plant

    spec = get_plant(s.plant_kind)
    plant = spec.make(s.sc, s.init, s.dt_s, s.seed, None)
    # compile or load the kernels now, not in the timed loop (cosim.loop.compiled)
    warm_up(s.controller, s.init, s.dt_s, aircraft=spec.aircraft, run_loop=True)
    return plant, s.controller


def _start_udp(s: TransportSetup):
    from cosim.net.orchestrator import start_swarm

    return start_swarm(s.sc, s.opts, s.init, s.controller, s.plant_kind, s.controller_name,
                       s.seed, s.dt_s, s.out)


def _udp_options() -> frozenset:
    from cosim.net.options import NetOptions

    return frozenset(NetOptions.__dataclass_fields__)


#: the viewer output's options: every transport that sends it takes them
VIEWER_OPTIONS = frozenset({"telemetry_out", "telemetry_pace"})

TRANSPORTS.register(TransportSpec("inproc", _start_inproc, marks_run_dir=False,
                                  options=VIEWER_OPTIONS))
TRANSPORTS.register(TransportSpec("udp", _start_udp, in_process=False, networked=True,
                                  options=_udp_options(), loop_viewer=False))

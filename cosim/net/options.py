"""The settings of a UDP run, each with its one default (``[net]``, ``cosim run``, the children).

:class:`NetOptions` is the single source of the ``[net]`` defaults: the scenario
schema's ``[net]`` entries (:data:`SCENARIO_KEYS`, :func:`net_default`), the
command line of ``cosim run --transport udp``, ``cosim plant`` and ``cosim
controller`` (:mod:`cosim.cli.net`), and the plant and controller processes
all read their defaults here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from cosim.errors import ScenarioError

__all__ = ["CLOCK_NAMES", "PACE_NAMES", "SCENARIO_KEYS", "NetOptions", "net_default", "parse_addr",
           "parse_kills"]

#: The clock policies (:mod:`cosim.net.clock`).
CLOCK_NAMES = ("lockstep", "realtime")
#: How the processes are started (:mod:`cosim.net.children`).
SPAWN_MODES = ("fork", "exec")


#: --telemetry-pace: the viewer output paced to real time, or as fast as the run goes
PACE_NAMES = ("realtime", "off")

#: the times that must be finite and > 0 (the command line reaches them unchecked otherwise)
_POSITIVE = ("resend_ms", "hang_s", "plant_fallback_ms", "plant_lost_s", "hold_ms",
             "startup_s")


@dataclass
class NetOptions:
    """Settings of a UDP run (``cosim run --transport udp``).

    ``host`` is the router's address (and every process's unless ``plant_hosts`` /
    ``controller_hosts`` say otherwise: one host, ``"h1,h2,..."`` or a list of N).
    """

    base_port: int = 14600
    host: str = "127.0.0.1"
    plant_hosts: str | list | None = None
    controller_hosts: str | list | None = None
    clock: str = "lockstep"
    key_file: str | None = None
    signing: bool = True
    resend_ms: float = 50.0
    # Lock step: a process is lost when it has exited (polled) or its socket is gone; one that
    # is alive, bound and silent is waited for, up to this hang limit (then reported as
    # ``hung``), so a machine that stalls a process for seconds never changes the result.
    hang_s: float = 120.0
    # ``cosim plant`` without a router (a foreign controller board, lock step): fall back
    # after this long without a set-point. Under a router the router clocks the plant.
    plant_fallback_ms: float = 10000.0
    # Real time: a plant never heard from for this long ends the run.
    plant_lost_s: float = 30.0
    hold_ms: float = 100.0
    startup_s: float = 300.0
    # how the 2N processes are started: "fork" (from one fork server that loaded the stack
    # once, cosim.cli.forkserver) or "exec" (each a fresh `python -m cosim`)
    spawn: str = "fork"
    # lock step: one process hosts the plants of K UAVs, another their controllers (each UAV
    # keeps its own socket, key and messages; cosim.net.host); 1: a process per plant and
    # per controller
    uavs_per_process: int = 1
    telemetry_out: str | None = None   # HOST:PORT for third-party viewers (common messages)
    telemetry_pace: str = "realtime"   # --telemetry-pace: realtime or off (cosim.net.viewer)
    external: str | None = None        # e.g. "controller3,plant5": started by someone else
    kill: str | None = None            # fault injection, e.g. "controller3@2.0": SIGKILL at t

    @classmethod
    def from_dict(cls, d: dict | None) -> NetOptions:
        """The options of ``d`` (unset ones: the defaults); an unknown key or a time that is
        not a finite positive number is a :class:`ScenarioError` naming it."""
        d = {k: v for k, v in (d or {}).items() if v is not None}
        known = cls.__dataclass_fields__
        bad = set(d) - set(known)
        if bad:
            raise ScenarioError(f"unknown UDP option(s): {', '.join(sorted(bad))}")
        if d.get("telemetry_pace", "realtime") not in PACE_NAMES:
            raise ScenarioError(f"--telemetry-pace: choose one of {', '.join(PACE_NAMES)}, "
                                f"got {d['telemetry_pace']!r}")
        if d.get("spawn", "fork") not in SPAWN_MODES:
            raise ScenarioError(f"[net].spawn: choose one of {', '.join(SPAWN_MODES)}, "
                                f"got {d['spawn']!r}")
        k = d.get("uavs_per_process", 1)
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ScenarioError(f"--uavs-per-process / [net].uavs_per_process must be an "
                                f"integer >= 1, got {k!r}")
        if d.get("telemetry_out"):
            parse_addr(d["telemetry_out"])   # a wrong address: one line, before anything runs
        for key in _POSITIVE:
            if key in d and not (isinstance(d[key], (int, float)) and math.isfinite(d[key])
                                 and d[key] > 0):
                raise ScenarioError(f"--{key.replace('_', '-')} / [net].{key} must be a finite "
                                    f"number > 0, got {d[key]!r}")
        return cls(**d)

    @classmethod
    def merged(cls, scenario_net: dict | None, cli: dict | None) -> NetOptions:
        """The scenario's ``[net]`` section, each key overridden by the command line's.
        ``[net.impair]`` is not an option of the processes' own (cosim.net.impair)."""
        d = {k: v for k, v in (scenario_net or {}).items() if v is not None and k != "impair"}
        d.update({k: v for k, v in (cli or {}).items() if v is not None})
        return cls.from_dict(d)


#: The keys a scenario's ``[net]`` section may set (the others are command-line only).
SCENARIO_KEYS = ("host", "base_port", "plant_hosts", "controller_hosts", "clock", "hold_ms",
                 "telemetry_out", "uavs_per_process")

_DEFAULTS = {f.name: f.default for f in fields(NetOptions)}


def net_default(key: str):
    """The default of ``[net].key`` / ``--key`` (:class:`NetOptions`)."""
    return _DEFAULTS[key]


def parse_addr(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``, on ``[net].host``'s default) as an address tuple; a port
    outside [1, 65535] is a :class:`ScenarioError`."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise ScenarioError(f"address {text!r}: expected HOST:PORT") from None
    if not 1 <= number <= 65535:
        raise ScenarioError(f"address {text!r}: the port must be in [1, 65535], got {number}")
    return (host or net_default("host"), number)


def parse_kills(spec: str | None, names: set[str], dt: float) -> dict[int, list[str]]:
    """``"controller3@2.0,plant5@1.5"`` -> {step: [names]}: the children to SIGKILL when the
    run reaches that simulation time (the first step at or after it), so a fault happens at
    the same simulated instant however fast the machine is."""
    out: dict[int, list[str]] = {}
    for item in (x.strip() for x in (spec or "").split(",")):
        if not item:
            continue
        name, _, t = item.partition("@")
        try:
            t_s = float(t)
        except ValueError:
            t_s = float("nan")
        if name not in names or not t_s >= 0.0 or t_s == float("inf"):
            raise ScenarioError(f"--kill {item}: expected NAME@SECONDS with NAME a process this "
                                f"run starts (plant0, controller12, ...) and SECONDS >= 0")
        out.setdefault(math.ceil(t_s / dt - 1e-9), []).append(name)
    return out

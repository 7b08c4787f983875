"""What the orchestrator, the plant process and the controller process share.

Port layout (loopback by default), for N UAVs and a base port B::

    B              the orchestrator's router (clock, relay, recorder)
    B + 1 + i      the plant of UAV i
    B + 1 + N + i  the controller of UAV i

The router is on ``host``; plant i and controller i may each be on a host of
their own (``plant_hosts`` / ``controller_hosts``: the address the process
binds and the others send to). They come from the scenario's ``[net]``
section (:mod:`cosim.config.scenario`), overridden key by key by the command line;
everything defaults to 127.0.0.1 and B = 14600.

MAVLink identities: UAV i is system ``i + 1`` (plant component 1, controller
component 191, :mod:`cosim.transport.messages`); the router is system 255,
component 190 (a ground station: it records and relays, it flies nothing).
"""
from __future__ import annotations

import logging
import json
import math
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.errors import ScenarioError, interruption
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.keys import load_signing_key
from cosim.transport.messages import AgentState, is_end_of_run

from .options import net_default, parse_addr

__all__ = [
    "DEFAULT_BASE_PORT",
    "HOST",
    "ROUTER_COMPID",
    "ROUTER_SYSID",
    "ParentWatch",
    "Ports",
    "UavSetup",
    "agent_state",
    "hosts_tuple",
    "is_end",
    "is_tick",
    "load_key_arg",
    "pad3",
    "parse_addr",
    "peers_of",
    "process_impairment",
    "run_node",
    "scenario_ports",
    "sigterm_exits",
    "uav_setup",
    "write_report",
]

log = logging.getLogger(__name__)

HOST = net_default("host")
DEFAULT_BASE_PORT = net_default("base_port")
ROUTER_SYSID = 255
ROUTER_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190


@dataclass(frozen=True)
class Ports:
    """The run's UDP addresses (see the module docstring).

    ``plant_hosts`` / ``controller_hosts``: N hosts, or None for ``host`` (the router's).
    """

    base: int
    n: int
    host: str = HOST
    plant_hosts: tuple[str, ...] | None = None
    controller_hosts: tuple[str, ...] | None = None

    @property
    def router(self) -> tuple[str, int]:
        return (self.host, self.base)

    def plant(self, i: int) -> tuple[str, int]:
        return (self.plant_hosts[i] if self.plant_hosts else self.host, self.base + 1 + i)

    def controller(self, i: int) -> tuple[str, int]:
        return (self.controller_hosts[i] if self.controller_hosts else self.host,
                self.base + 1 + self.n + i)

    def all(self) -> list[tuple[str, int]]:
        return [self.router] + [self.plant(i) for i in range(self.n)] + \
            [self.controller(i) for i in range(self.n)]

    def check(self) -> None:
        if not (1024 <= self.base and self.base + 2 * self.n <= 65535):
            raise ScenarioError(f"base port {self.base}: the run needs ports {self.base}.."
                                f"{self.base + 2 * self.n} within 1024..65535")


def hosts_tuple(value, n: int, what: str) -> tuple[str, ...] | None:
    """N hosts from one host, a comma-separated string or a list (None stays None).

    ``what`` names the setting in the error (e.g. ``--plant-hosts``).
    """
    if value is None:
        return None
    hosts = value.split(",") if isinstance(value, str) else list(value)
    hosts = [h.strip() if isinstance(h, str) else h for h in hosts]
    if len(hosts) == 1:
        hosts = hosts * n
    if len(hosts) != n or not all(isinstance(h, str) and h for h in hosts):
        raise ScenarioError(f"{what}: expected one host or {n} (one per UAV), got {value!r}")
    return tuple(hosts)


def scenario_ports(sc) -> Ports:
    """The addresses the scenario's ``[net]`` section gives (loopback defaults without one)."""
    net = sc["net"] or {}
    return Ports(int(net.get("base_port", DEFAULT_BASE_PORT)), sc.n, net.get("host", HOST),
                 hosts_tuple(net.get("plant_hosts"), sc.n, "[net].plant_hosts"),
                 hosts_tuple(net.get("controller_hosts"), sc.n, "[net].controller_hosts"))


def process_impairment(table, seed: int, sender: str, peers, uav: int | None = None):
    """The :class:`~cosim.net.impair.Impairment` of process ``sender`` (``plant3``,
    ``controller3``, ``router``) from the run's checked ``[net.impair]`` table; ``peers``:
    address -> (process name, UAV) of where it sends (:func:`peers_of`); None when its
    link class is not impaired."""
    if not table:
        return None
    from .impair import Impairment

    imp = Impairment(table, seed, sender, peers, uav)
    return imp if imp.active else None


def peers_of(ports: Ports) -> dict[tuple[str, int], tuple[str, int | None]]:
    """Every process of the run by address: (name, UAV) (the router's UAV is None)."""
    peers: dict[tuple[str, int], tuple[str, int | None]] = {ports.router: ("router", None)}
    for i in range(ports.n):
        peers[ports.plant(i)] = (f"plant{i}", i)
        peers[ports.controller(i)] = (f"controller{i}", i)
    return peers


@dataclass
class UavSetup:
    """What a plant or controller process of UAV ``i`` derives from its scenario.

    ``init`` is the whole swarm's initial state (the same seeded state as inproc),
    ``seed`` the run's seed (it also seeds the plant's turbulence);
    ``ports`` the scenario's addresses (:func:`scenario_ports`), ``net`` its ``[net]``
    section (None if it has none), ``impair`` the run's checked ``[net.impair]`` table
    (``--impair``, else the scenario's; None: no impairment).
    """

    sc: object
    i: int
    dt: float
    period_us: int
    seed: int
    init: object
    ports: Ports
    net: dict | None
    impair: dict | None = None


#: (scenario, seed, violations allowed, --impair) -> (scenario, seed, initial state, impair
#: table): what the K UAVs of one process host (cosim.net.host) share, loaded once
_SETUPS: dict[tuple, tuple] = {}


def uav_setup(args) -> UavSetup:
    """Load ``args.scenario``, check ``args.id``, and build the seeded initial state (once
    per process for the same scenario, seed and options; each caller gets its own copy of
    the initial state)."""
    import copy

    from cosim.errors import ScenarioError

    spec = getattr(args, "impair", None)
    key = (str(args.scenario), args.seed, bool(args.allow_assumption_violations), spec)
    if key not in _SETUPS:
        _SETUPS[key] = _load_setup(args)
    sc, seed, init, impair = _SETUPS[key]
    i = int(args.id)
    if not 0 <= i < sc.n:
        raise ScenarioError(f"--id {i}: the scenario has UAVs 0..{sc.n - 1}")
    rate = sc.sim.control_rate_hz
    return UavSetup(sc, i, 1.0 / rate, round(1e6 / rate), seed, copy.deepcopy(init),
                    scenario_ports(sc), sc["net"], impair)


def _load_setup(args) -> tuple:
    from cosim.config.initial import initial_state
    from cosim.config.scenario import load_scenario

    sc = load_scenario(args.scenario)
    seed = sc.scenario.seed if args.seed is None else int(args.seed)
    init = initial_state(sc, seed, args.allow_assumption_violations)
    impair = (sc["net"] or {}).get("impair")
    if getattr(args, "impair", None) is not None:  # the orchestrator's table, complete
        from cosim.config.scenario import check_impair_table

        from .impair import parse_impair_spec

        impair = check_impair_table("--impair: ", parse_impair_spec(args.impair))
    return sc, seed, init, impair


def pad3(v) -> np.ndarray:
    """A (dim,) vector as (3,), zeros appended (planar scenarios fly at z = 0 on the wire)."""
    a = np.zeros(3)
    v = np.asarray(v, dtype=float).ravel()
    a[:v.size] = v
    return a


def agent_state(uav: int, step: int, period_us: int, pos, vel, extra: dict) -> AgentState:
    """The wire state of one UAV: ENU position (z from ``alt_m`` in 2-D aircraft plants),
    FLU attitude (``roll_rad``, minus the aviation ``pitch_rad``, ``yaw_rad``; else the
    bank and the course)."""
    p, v = pad3(pos), pad3(vel)
    if np.size(pos) == 2 and "alt_m" in extra:
        p[2] = float(np.ravel(extra["alt_m"])[0])
    if "roll_rad" in extra:
        # the plants' pitch_rad is aviation pitch (nose up > 0); the wire's FLU pitch is
        # nose down > 0 (cosim.transport.messages)
        rpy = np.array([float(np.ravel(extra["roll_rad"])[0]),
                        -float(np.ravel(extra["pitch_rad"])[0]),
                        float(np.ravel(extra["yaw_rad"])[0])])
    else:
        bank = float(np.ravel(extra["bank_rad"])[0]) if "bank_rad" in extra else 0.0
        rpy = np.array([bank, 0.0, math.atan2(v[1], v[0])])
    return AgentState(uav, step, step * period_us, p, v, rpy)


def is_tick(rx) -> bool:
    """A TIMESYNC request from the router: the lock-step clock's "step now" to a plant."""
    return (rx.msg.get_type() == "TIMESYNC" and rx.msg.tc1 == 0 and rx.sysid == ROUTER_SYSID
            and rx.compid == ROUTER_COMPID)


def is_end(rx) -> bool:
    """The router's end-of-run message (:func:`cosim.transport.messages.encode_end_of_run`)."""
    return (rx.sysid == ROUTER_SYSID and rx.compid == ROUTER_COMPID
            and is_end_of_run(rx.msg))


def write_report(path: str | os.PathLike | None, report: dict) -> None:
    """Write a child's exit report atomically (the orchestrator reads it after reaping)."""
    if not path:
        return
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(report, indent=1) + "\n")
    tmp.replace(p)


def load_key_arg(key_file: str | None, no_signing: bool) -> bytes | None:
    """The signing key of a child (``--key-file`` or COSIM_MAVLINK_KEY), None with --no-signing."""
    if no_signing:
        return None
    return load_signing_key(key_file)


class ParentWatch:
    """True once the process that started us is gone (we were re-parented): time to exit.

    A child of ``cosim run`` exits by itself if the orchestrator dies without
    stopping it (SIGKILL), so no process is left behind even then.
    """

    def __init__(self, enabled: bool = True):
        self._ppid = os.getppid() if enabled else None

    def orphaned(self) -> bool:
        return self._ppid is not None and os.getppid() != self._ppid


def sigterm_exits() -> None:
    """SIGTERM (the orchestrator's stop) raises SystemExit, so ``finally`` writes the report."""
    def _handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _handler)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, _handler)


def stderr(msg: str) -> None:
    """An error of a plant or controller process, on its stderr (its log under cosim run)."""
    log.error(msg)


def run_node(label: str, make, run, close) -> int:
    """The life of a plant or controller process: exit code 0, 2 for bad input (a
    :class:`cosim.errors.ScenarioError`, as ``cosim run``), or 1 on another error.

    ``make()`` builds the node, ``run(node)`` runs it, ``close(node)`` releases it.
    SIGTERM/SIGHUP (the orchestrator's stop) and Ctrl-C end it as "stopped" /
    "interrupted" (also when compiled code wrapped them in a SystemError,
    :func:`cosim.errors.interruption`); any other exception as "error", printed on stderr as
    ``LABEL: Type: message``. Whatever happened, a node that was built writes its
    JSON report (``node.report_path``, ``node.report()``) and is closed.
    """
    sigterm_exits()
    node = None
    code = 0
    prof = _profiler(label)
    try:
        node = make()
        if prof is not None:
            prof.enable()
        run(node)
    except ScenarioError as exc:  # bad input: one line, exit 2 (as cosim run)
        code = 2
        stderr(f"{label}: {exc}")
        if node is not None:
            node.exit, node.error = "error", str(exc)
    except (SystemExit, KeyboardInterrupt, Exception) as exc:  # noqa: BLE001 - reported
        stop = interruption(exc)   # also one that compiled code wrapped in a SystemError
        if stop is not None:
            if node is not None:
                node.exit = "stopped" if isinstance(stop, SystemExit) else "interrupted"
        else:
            code = 1
            stderr(f"{label}: {type(exc).__name__}: {exc}")
            if node is not None:
                node.exit, node.error = "error", f"{type(exc).__name__}: {exc}"
    finally:
        if prof is not None:
            prof.disable()
            prof.dump_stats(prof.path)
        if node is not None:
            write_report(node.report_path, node.report())
            close(node)
    return code


#: a directory: each plant and controller process profiles its loop with cProfile, in CPU
#: time (``time.process_time``: what a wait in ``select`` does not cost), into
#: ``DIR/plant-<i>.prof`` / ``DIR/controller-<i>.prof`` (``python -m pstats FILE``)
PROFILE_ENV = "COSIM_PROFILE_DIR"


def _profiler(label: str):
    out = os.environ.get(PROFILE_ENV)
    if not out:
        return None
    import cProfile
    import time

    prof = cProfile.Profile(time.process_time)
    prof.path = str(Path(out) / (label.replace("cosim ", "").replace(" ", "-") + ".prof"))
    return prof


def free_base_port(n: int, lo: int = 20000, hi: int = 60000, tries: int = 50) -> int:
    """A base port whose 2N + 1 UDP ports on 127.0.0.1 are free right now (for tests).

    Under pytest-xdist (``PYTEST_XDIST_WORKER`` = ``gw<K>`` of
    ``PYTEST_XDIST_WORKER_COUNT``) worker K draws from its own K-th slice of
    ``[lo, hi)``: a free block is only checked, not held, so two workers drawing from
    one range could both pick overlapping blocks before either run binds them.
    """
    import random
    import socket

    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker.startswith("gw") and worker[2:].isdigit() and count > 1:
        width = (hi - lo) // count
        lo = lo + int(worker[2:]) % count * width
        hi = lo + width
    for _ in range(tries):
        base = random.randrange(lo, hi - 2 * n - 1)
        socks = []
        try:
            for port in range(base, base + 2 * n + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((HOST, port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of UDP ports found")


def processes_mentioning(text: str) -> list[int]:
    """PIDs of live processes whose command line contains ``text`` (Linux /proc; for tests)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if text in cmd and ") Z " not in stat:
            out.append(int(d.name))
    return out


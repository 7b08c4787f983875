"""The orchestrator of ``cosim run --transport udp``: composes the parts of a UDP run.

The parts, one job each: :mod:`.options` (settings and their defaults),
:mod:`.runkey` (the signing keys), :mod:`.supervisor` and :mod:`.children`
(starting, watching, stopping the processes), :mod:`.router` (states in,
batches out), :mod:`.clock` (lockstep / realtime: who waits for whom),
:mod:`.viewer` (``--telemetry-out``), :mod:`.recorder` (what the run loop is
given, and the run's report). This module builds them and answers the run
loop's calls.

::

        cosim run (orchestrator: supervisor + clock + router + recorder)
        ┌──────────────────────────────────────────────────────────────────┐
        │ run_loop ── RemoteSwarmPlant.state()   gathers COSIM_STATE n     │
        │          ── RemoteController.step()    relays them, gathers u_n  │
        │ own SwarmController: geometry, H, k_hat for metrics (same maths) │
        │ router link  127.0.0.1:B   (sysid 255, comp 190)                 │
        └───────▲──────────────────────────┬───────────────────▲───────────┘
     COSIM_STATE n (plant i)     batch of N COSIM_STATE n     set-point copy n
     + set-point n-1 applied     (as the plants signed them) (real time only)
                │                          ▼                   │
        ┌───────┴────────┐  SET_POSITION_TARGET_LOCAL_NED ┌────┴──────────────┐
        │ cosim plant i  │◄───────────────────────────────│ cosim controller i│
        │ B+1+i          │   accel only, stamp = step n   │ B+1+N+i           │
        └────────────────┘                                └───────────────────┘
              ... one pair per UAV i = 0..N-1 (2N processes; with
              --uavs-per-process K, K plants per process and K controllers
              per process, each UAV still its own socket, key and messages:
              cosim.net.host) ...

Per step n (lock step): every plant sends its state n to the router; when
the router has all N it relays the batch to every controller at once (before
the run loop evaluates the orchestrator's own law for the metrics); each
controller computes u_n and sends its set-point to its own plant; each plant
steps on set-point n and sends state n + 1 with the set-point frame it applied
(controller i's, as signed) in one datagram to the router, which is what the
telemetry records as u (real time: the controllers also send the router a
copy). The run loop (:mod:`cosim.loop.runloop`)
is unchanged: the orchestrator gives it a :class:`RemoteSwarmPlant` and a
:class:`RemoteController`.

Recovery (lock step): a waiting side re-sends (plant: state n; controller:
its last set-point), and the router answers a re-sent state n by re-sending
batch n to that UAV's controller (the batch was lost). Duplicates and stale
stamps are dropped. A controller whose process exits or whose socket is gone
is *lost*: the router's clock then sends its plant a TIMESYNC request stamped
n each step ("step now"), on which the plant falls back (zero acceleration:
wings level, holding altitude, for the aircraft plants). A plant that exits
or whose socket is gone ends the run: the run loop records outcome "diverged"
with the reason, and the telemetry and summary up to that step are written.
No wall-clock timer decides either: a live, bound process that is silent is
waited for, up to the hang limit ``hang_s`` (default 120 s), after which it is
reported ``hung`` (``counters.net.hung``) and treated as lost.

Real time: the router sends each plant the start epoch (TIMESYNC request,
ts1 = Unix ns of step 0); the plants pace themselves; the router relays
batch n as soon as it is complete, or half a period late with the last known
state of the missing UAVs (counted), whenever it reads its socket and
independently of the recorder (the run loop may lag; steps the router is
more than two periods late for are skipped, counted), and never waits for
set-points: the telemetry's u is the newest set-point copy received from
each controller.

``--telemetry-out HOST:PORT``: the router also sends every UAV as MAVLink
system i + 1 (HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE; common dialect) to a
viewer such as MAVProxy or a plain ``mavutil`` connection.

End of a run (also an interrupted one): external processes get a signed
COMMAND_LONG (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = param2 = 2) and exit;
a Ctrl-C or SIGTERM during the start-up stops and reaps the children and
the run ends at step 0 as interrupted (summary written, exit 130).

Supervision: the children are forked by a fork server that has loaded the
stack once (:mod:`cosim.cli.forkserver`; ``[net].spawn = "exec"``: each started
with ``sys.executable -m cosim``), each with the command line of ``cosim plant``
/ ``cosim controller`` and in its own session (so a Ctrl-C reaches the
orchestrator only, which then stops them), stopped with SIGTERM (they write
their JSON reports), killed after a grace period, and always reaped; a child
also exits by itself when its parent is gone. Signing is on by default, with a
key per UAV derived from the swarm secret (``--key-file``, else COSIM_MAVLINK_KEY, else a fresh one;
:mod:`.runkey`): plant i and controller i get UAV i's key only (a private
temporary file, deleted at the end; a host, its K UAVs' keys), the router holds all N.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from controllers.swarm import StepInfo
from cosim.loop.compiled import compile_bytecode, warm_up
from cosim.errors import ScenarioError, SimulationError, interruption
from cosim.plants.base import PlantState
from cosim.plants.registry import WIRE_EXTRAS, get_plant

from .clock import get_clock
from .common import Ports, hosts_tuple, peers_of, process_impairment
from .impair import summarise_links
from .options import NetOptions
from .recorder import RX_DROPS, InterruptedStart, RemoteController, RemoteSwarmPlant
from .router import Router
from .runkey import RunKey
from .supervisor import Supervisor
from .viewer import viewer_for_run

__all__ = ["NetOptions", "RemoteController", "RemoteSwarmPlant", "UdpSwarm", "start_swarm"]

log = logging.getLogger(__name__)


def _check_setup(sc, dt: float, net_dir: Path) -> str:
    """The scenario file the processes load: the scenario's own, or with ``--set`` overrides
    ``net_dir/scenario.toml`` (the scenario as it runs, :meth:`Scenario.resolved_toml`).
    Refused: a period not of whole ms, a scenario that is not its file with its overrides
    (changed in memory after loading), a written file that does not load back the same."""
    period_us = round(dt * 1e6)
    if abs(period_us - dt * 1e6) > 1e-6 or period_us % 1000:
        raise ScenarioError(f"--transport udp needs a control period of whole ms "
                            f"(the set-point stamp time_boot_ms), got {dt * 1e3:g} ms")
    if not Path(sc.path).is_file():
        raise ScenarioError(f"--transport udp: the scenario must be a file the processes "
                            f"can load, got {sc.path!r}")
    from cosim.config.scenario import apply_overrides, load_scenario

    path = Path(sc.path).resolve()
    on_file = load_scenario(path)
    if sc.overrides:
        on_file = apply_overrides(on_file, sc.overrides)
    if on_file.sections != sc.sections:
        raise ScenarioError(f"--transport udp: the scenario differs from its file "
                            f"{sc.path} (changed after loading?); the processes load the "
                            f"file, so write the changed scenario to a file first")
    if not sc.overrides:
        return str(path)
    net_dir.mkdir(parents=True, exist_ok=True)
    resolved = net_dir / "scenario.toml"   # what the processes load (as a sweep's runs do)
    resolved.write_text(sc.resolved_toml())
    if load_scenario(resolved).sections != sc.sections:   # the TOML writer's round trip
        raise ScenarioError(f"--transport udp: {resolved} does not load back as the scenario "
                            "with its overrides")
    log.info("udp: the processes load %s (%s with %s)", resolved, sc.path,
             " ".join(sc.overrides))
    return str(resolved.resolve())


class UdpSwarm:
    """2N processes and the router; see the module docstring.

    Use :func:`start_swarm`, which returns the run loop's plant and controller.
    """

    def __init__(self, sc, opts, net: NetOptions, init, local_ctrl, plant_kind: str,
                 controller: str, seed: int, dt: float, out: Path):
        self.sc, self.net, self.local = sc, net, local_ctrl
        self.n, self.dim, self.dt = sc.n, sc.dim, dt
        self.period_us = round(dt * 1e6)
        spec = get_plant(plant_kind)
        # what the wire carries back for the telemetry: in 3-D the wire's z is the
        # scenario's (altitude - [initial].altitude_m, cosim.plants.flight.AltitudeOrigin),
        # so alt_m is z plus that origin
        self.wire_extras = list(spec.wire_extras)
        self.alt_origin_m = (float(sc.initial.altitude_m)
                             if "alt_m" in self.wire_extras and self.dim == 3 else 0.0)
        self.clock = get_clock(net.clock)
        self.out, self.net_dir = out, out / "net"
        self.scenario_file = _check_setup(sc, dt, self.net_dir)
        self.ports = Ports(int(net.base_port), self.n, net.host,
                           hosts_tuple(net.plant_hosts, self.n, "plant hosts"),
                           hosts_tuple(net.controller_hosts, self.n, "controller hosts"))
        self.ports.check()
        self.net_dir.mkdir(parents=True, exist_ok=True)
        self.k = 0
        self.cur = None
        self.cpu0 = time.process_time()
        self._closed = False
        self.runkey = RunKey(net.signing, net.key_file, self.n)
        viewer = None
        if net.telemetry_out:
            rate = sc.sim.control_rate_hz
            viewer = viewer_for_run(sc, net.telemetry_out, self.period_us,
                                    max(1, rate // sc.sim.output_rate_hz),
                                    self.runkey.uav_keys, self.wire_extras,
                                    # a wall-clocked run is paced already: no waits
                                    "off" if net.clock == "realtime" else net.telemetry_pace)
        # [net.impair] (with --impair): the router's own links here, the others' in their
        # processes (the table on their command line, cosim.net.supervisor)
        self.impair_table = (sc["net"] or {}).get("impair")
        self.router = Router(self.ports, self.n, self.dim, dt, self.runkey.uav_keys, self.clock,
                             viewer, process_impairment(self.impair_table, seed, "router",
                                                        peers_of(self.ports)))
        self.sup = Supervisor(net, self.ports, self.n, dt, self.net_dir, self.router)
        stop = getattr(opts, "stop", None)
        self.interrupt_if_requested = (stop.interrupt_if_requested if stop is not None
                                       else lambda: None)
        self._start_args = (opts, init, spec, plant_kind, controller, seed)

    def start(self) -> None:
        """Load the kernels, start the processes, wait until they are ready, start the clock
        (everything is stopped again if that fails or is interrupted)."""
        opts, init, spec, plant_kind, controller, seed = self._start_args
        try:
            # compile or load the code once here, before the 2N children load it
            compile_bytecode()
            warm_up(self.local, init, self.dt, aircraft=spec.aircraft, run_loop=True)
            self.interrupt_if_requested()   # a signal lost in a finaliser of the loading
            self.sup.spawn_all(opts, plant_kind, controller, seed, self.runkey.paths,
                               self.scenario_file, self.impair_table,
                               self.interrupt_if_requested)
            self.sup.wait_ready(self.interrupt_if_requested)
            self.cpu0 = time.process_time()
            pids = {name: p.pid for name, p in self.sup.children.procs.items()}
            (self.net_dir / "pids.json").write_text(json.dumps(pids) + "\n")
            (self.net_dir / "ready").write_text(f"{time.time():.6f}\n")  # for supervisors, tests
        except BaseException:
            self.close()
            raise

    # --- what the clock policies use ------------------------------------------------
    def supervise(self) -> None:
        self.sup.supervise(self.k)

    def wait_states(self, k: int, deadline: float | None = None) -> dict:
        """The states of step ``k`` (see the module docstring); ``deadline`` (real time,
        Unix s): then the missing UAVs' last states, held, unless one was never heard of.

        Lock step (no deadline): a plant is lost when its process has exited or its socket
        is gone; a live one that is silent is waited for up to ``hang_s`` (then ``hung``),
        so how fast the machine is never decides what happens."""
        last_progress = time.monotonic()
        have = -1
        while True:
            d = self.router.states.get(k, {})
            if len(d) == self.n:
                return d
            if len(d) != have:
                have, last_progress = len(d), time.monotonic()
            self.supervise()
            self.interrupt_if_requested()
            self._check_plants(k, d)
            waited = time.monotonic() - last_progress
            if deadline is not None:
                never = [j for j in range(self.n)
                         if j not in d and j not in self.router.last_state]
                if not never and time.time() >= deadline:
                    return self.router.fill(k, d, "recorder_filled")
                if not never or waited <= self.net.plant_lost_s:
                    self.router.pump(0.01 if never else
                                     min(0.01, max(0.0, deadline - time.time())))
                    continue
                if waited > self.net.plant_lost_s:
                    self._plants_silent(k, d, self.net.plant_lost_s, "no state")
            else:
                missing = [j for j in range(self.n) if j not in d]
                self.sup.check_sockets([f"plant{j}" for j in missing], waited, k)
                if waited > self.net.hang_s:
                    self.router.pump(0.0)   # what is queued first: a stall of this process
                    if len(self.router.states.get(k, {})) == len(d):
                        self.sup.note_hung([f"plant{j}" for j in missing], k, waited)
                        self._plants_silent(k, d, self.net.hang_s, "hung")
                    continue
            self.router.pump(0.02)

    def _check_plants(self, k: int, d: dict) -> None:
        dead = [j for j in self.sup.lost_plant if j not in d]
        if dead:
            info = self.sup.lost_plant[dead[0]]
            raise SimulationError(f"plant of UAV {dead[0]} lost ({info['reason']}) "
                                  f"waiting for step {k}")

    def _plants_silent(self, k: int, d: dict, limit_s: float, reason: str) -> None:
        missing = [j for j in range(self.n) if j not in d]
        for j in missing:
            self.sup.lost_plant.setdefault(j, {"uav": j, "step": k, "t_s": k * self.dt,
                                               "reason": reason})
        raise SimulationError(f"no state from the plants of UAVs {missing} for step {k} "
                              f"within {limit_s:g} s ({reason})")

    def wait_setpoints(self, k: int) -> None:
        """Until every live controller's set-point copy of step ``k`` is in (lock step).

        A controller is lost when its process has exited or its socket is gone; a live one
        that is silent is waited for up to ``hang_s``, then lost as ``hung``."""
        t_wait = time.monotonic()
        while True:
            got = self.router.sp.get(k, {})
            missing = [j for j in range(self.n)
                       if j not in got and j not in self.router.lost_ctrl]
            if not missing:
                return
            self.supervise()
            self.interrupt_if_requested()
            waited = time.monotonic() - t_wait
            self.sup.check_sockets([f"controller{j}" for j in missing], waited, k)
            if waited > self.net.hang_s:
                # what is queued first: a stall of this process is not a silent controller
                self.router.pump(0.0)
                got = self.router.sp.get(k, {})
                missing = [j for j in missing if j not in got and j not in self.router.lost_ctrl]
                self.sup.note_hung([f"controller{j}" for j in missing], k, waited)
                for j in missing:
                    self.sup.lose_controller(j, f"hung: no set-point for {self.net.hang_s:g} s",
                                             k)
                continue
            self.router.pump(0.02)

    # --- the run loop's calls -------------------------------------------------------
    def gather_states(self, extra: bool = True) -> PlantState:
        """The N states of step k (waits for them; see the module docstring).

        ``extra``: the per-UAV extras the plant's entry declares it puts on the wire
        (:mod:`cosim.plants.registry` ``wire_extras``), for the telemetry: the same values
        as the in-process plant's extras.
        """
        k = self.k
        if k == 0:   # the clock starts when the run loop asks for step 0 (real time: the
            self.clock.start(self)   # epoch; what the run sets up before is not late)
        if k == 1:  # step 0 is done: the run loop is under way (for supervisors, tests)
            (self.net_dir / "running").write_text(f"{time.time():.6f}\n")
        self.sup.inject_faults(k)
        d = self.cur = self.clock.gather_states(self, k)
        pos = np.array([d[j].pos_enu_m[:self.dim] for j in range(self.n)])
        vel = np.array([d[j].vel_enu_mps[:self.dim] for j in range(self.n)])
        ex = {}
        if extra:
            for name in self.wire_extras:
                ex[name] = np.array([WIRE_EXTRAS[name](d[j]) for j in range(self.n)])
            if "alt_m" in ex:
                ex["alt_m"] = ex["alt_m"] + self.alt_origin_m
        return PlantState(pos, vel, ex)

    def control(self, pos, vel, dt, want_H) -> StepInfo:
        info = self.local.step(pos, vel, dt, want_H=want_H)
        u = np.array(info.u_mps2, dtype=float)
        if not np.all(np.isfinite(u)):
            return info  # the run loop stops here (diverged), as in process
        got = self.clock.setpoints(self, self.k)
        for j in range(self.n):
            if j in self.router.lost_ctrl:
                u[j] = 0.0  # the plant's fallback
            elif j in got:
                u[j] = got[j]
        info.u_mps2 = u
        return info

    def advance(self) -> None:
        self.k += 1
        self.router.recorder_k = self.k

    # --- end ------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.sup.end()
        finally:
            self.router.close()
            if self.router.viewer is not None:
                self.router.viewer.close()
            self.runkey.close()

    def reports(self) -> dict:
        out = {}
        for name in self.sup.started:   # one report per UAV node, hosted or alone
            p = self.net_dir / f"{name}.json"
            try:
                out[name] = json.loads(p.read_text())
            except (OSError, ValueError):
                out[name] = None
        return out

    def _impair_report(self, plants: list, ctrls: list) -> dict | None:
        """``counters.net.impair``: the run's ``[net.impair]`` and what it did per link class,
        per UAV and per link (:func:`cosim.net.impair.summarise_links`); None without one."""
        if self.impair_table is None:
            return None
        links: dict = {}
        for rep in [x.get("impair") for x in plants + ctrls]:
            links.update(rep or {})
        r = self.router
        if r.impairment is not None:
            links.update(r.impairment.report())
        return {"config": self.impair_table, **summarise_links(links, self.n),
                "links": dict(sorted(links.items()))}

    def net_report(self) -> dict:
        """The UDP run's own summary (in summary.json under ``counters.net``)."""
        r, sup = self.router, self.sup
        # this process's CPU since the children were ready: router + run loop (recorder)
        r.stats["loop_cpu_s"] = round(time.process_time() - self.cpu0, 4)
        t = time.monotonic()
        self.close()
        r.stats["stop_s"] = round(time.monotonic() - t, 3)
        reps = self.reports()
        plants = [reps.get(f"plant{i}") or {} for i in range(self.n)]
        ctrls = [reps.get(f"controller{i}") or {} for i in range(self.n)]
        links = [x.get("link", {}) for x in plants + ctrls] + [r.link.counters.as_dict()]
        totals = {}
        for c in links:
            for k, v in c.items():
                totals[k] = totals.get(k, 0) + v
        fallbacks = [{"uav": i, **ep} for i, x in enumerate(plants)
                     for ep in x.get("fallback_episodes") or []]
        ports = self.ports
        return {
            "clock": self.clock.name,
            "ports": {"router": ports.base, "plants": ports.base + 1,
                      "controllers": ports.base + 1 + self.n, "host": self.net.host,
                      "plant_hosts": [ports.plant(i)[0] for i in range(self.n)],
                      "controller_hosts": [ports.controller(i)[0] for i in range(self.n)]},
            "signing": self.runkey.source,
            "processes": len(sup.children.procs),
            "uavs_per_process": sup.k_per_process,
            "hosts": sup.hosts(),
            "external": sorted(sup.children.external_cmds),
            "exit_codes": dict(sup.children.exited),
            "hang_s": self.net.hang_s,
            "hung": list(sup.hung),
            "controllers_lost": sorted(r.lost_ctrl.values(), key=lambda x: x["uav"]),
            "plants_lost": sorted(sup.lost_plant.values(), key=lambda x: x["uav"]),
            "plant_fallbacks": fallbacks,
            "router": {**r.stats, "link": r.link.counters.as_dict()},
            "telemetry_out": None if r.viewer is None else
            {"addr": self.net.telemetry_out, **r.viewer.stats},
            "link_totals": totals,
            "rx_dropped_total": sum(totals.get(k, 0) for k in RX_DROPS),
            "impair": self._impair_report(plants, ctrls),
            "per_process": {"plants": plants, "controllers": ctrls},
        }


def start_swarm(sc, opts, init, local_ctrl, plant_kind: str, controller: str, seed: int,
                dt: float, out: Path):
    """Start the 2N processes and the router; (plant, controller) for :func:`run_loop`.

    Signals: with ``opts.stop`` (:func:`cosim.run.execute` on the main thread) a SIGINT or
    SIGTERM raises KeyboardInterrupt from here to the end of the loop, and the waits
    raise it again should a finaliser have swallowed it. One before the processes are
    ready: they are stopped and reaped, and the pair returned runs step 0 in this process
    and then reports the interruption.
    """
    net = NetOptions.merged(sc["net"], getattr(opts, "net", None))
    stop = getattr(opts, "stop", None)
    if stop is not None:   # from here to the end of the loop a signal interrupts the waits
        stop.phase = "interrupt"
    swarm = None
    try:
        swarm = UdpSwarm(sc, opts, net, init, local_ctrl, plant_kind, controller, seed, dt,
                         out)
        swarm.start()
    except (KeyboardInterrupt, SystemError) as exc:  # stopped and reaped (UdpSwarm.start)
        if interruption(exc) is None:   # not a signal that compiled code wrapped
            raise
        report = {"interrupted": "start-up"}
        if swarm is not None:
            report.update(processes=len(swarm.sup.children.procs),
                          exit_codes=dict(swarm.sup.children.exited))
        return InterruptedStart(init, report), local_ctrl
    return RemoteSwarmPlant(swarm), RemoteController(swarm)

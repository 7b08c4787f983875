"""``cosim controller --id I``: one UAV's flocking controller over MAVLink 2 / UDP.

It holds the project's :class:`controllers.swarm.SwarmController` (unchanged),
built from the scenario's initial state exactly as ``cosim run`` builds it,
and evaluates only its own row (``step(..., rows=(I,))``: the same bits as
row I of the whole-swarm evaluation, and only the internal states UAV I owns
advance: its Layer-3 gain, or the estimator every Layer-2 agent runs), which
is what makes a lock-stepped UDP run reproduce the in-process one. The
process receives the whole swarm's states from the router (the sensing
geometry, neighbour sets included, is computed from them); UAV I's law
only *uses* its neighbours' (and, for Layer 2, the malicious agent's).

Per step n: the router's batch of the N COSIM_STATE messages of step n in,
SET_POSITION_TARGET_LOCAL_NED (acceleration only, ``time_boot_ms`` = n
periods) out to the plant (``--plant-addr``), and the same set-point to the
router (target system 0) for telemetry, unless ``--no-router-copy`` (what
``cosim run`` gives in lock step: there the plant hands the router the
set-point frame it applied, with its next state). While waiting for the next batch it
re-sends its last set-point every ``--resend-ms`` (a lost set-point would
otherwise deadlock the lock step); the plant drops the copies as duplicates.
Before its first batch it sends HEARTBEATs to the router (readiness).

The router's signed end-of-run message (COMMAND_LONG, see :mod:`cosim.net.plant_proc`)
ends the process (exit ``ended``), also one started by hand (``--external``).

Batches that skip steps (real time, a late controller) are used as they come:
the controller's internal states (adaptive gains, filters, k_hat) then
advance by one period per batch used (counted in ``skipped_steps``).
"""
from __future__ import annotations

import time

import numpy as np

from controllers.registry import check_law_runs
from controllers.swarm import SwarmController, preset
from cosim.loop.compiled import warm_up
from cosim.transport import MavlinkUdpLink
from cosim.transport.messages import (
    COMPID_CONTROLLER,
    COMPID_PLANT,
    encode_heartbeat,
    encode_setpoint,
    step_to_time_ms,
    sysid_for_uav,
)

from .common import (
    ParentWatch,
    is_end,
    load_key_arg,
    pad3,
    parse_addr,
    process_impairment,
    run_node,
    uav_setup,
)

__all__ = ["ControllerNode", "run_controller"]




class ControllerNode:
    """UAV I's controller behind a MAVLink link (see the module docstring)."""

    def __init__(self, args):
        u = uav_setup(args)
        sc, init, self.i, self.dt, self.period_us = u.sc, u.init, u.i, u.dt, u.period_us
        controller = args.controller or sc.sim.controller
        check_law_runs(controller, sc.n, "udp", in_process=False)   # one row per process
        self.n, self.dim = sc.n, sc.dim
        self.ctrl = SwarmController(preset(sc.flocking_config(), controller), init.pos_m,
                                    init.vel_mps)
        self.rows = (self.i,)  # this UAV's row only (controllers.swarm.SwarmController.step)
        warm_up(self.ctrl, init, self.dt, self.rows)   # before the clock (cosim.loop.compiled)
        self.sysid = sysid_for_uav(self.i)
        key = load_key_arg(args.key_file, args.no_signing)
        # The command line, else the scenario's [net] (loopback defaults without one; the
        # port only with one, else any free port).
        host, port = u.ports.controller(self.i)
        host = args.bind or host
        port = args.port if args.port is not None else (port if u.net else 0)
        self.router = parse_addr(args.router) if args.router else u.ports.router
        plant = parse_addr(args.plant_addr) if args.plant_addr else u.ports.plant(self.i)
        peers = {plant: (f"plant{self.i}", self.i), self.router: ("router", None)}
        self.impairment = process_impairment(u.impair, u.seed, f"controller{self.i}", peers,
                                             self.i)
        # the batches' states as plain fields (cosim.transport.codec.StateFields): the same
        # values, without a pymavlink message object for each of the N a step
        self.link = MavlinkUdpLink((host, port), plant, self.sysid, COMPID_CONTROLLER, key,
                                   rcvbuf_bytes=1 << 21, impairment=self.impairment,
                                   light_states=True)
        self.resend_s = args.resend_ms / 1e3
        # lock step: the plant hands the router each set-point with its next state
        # (cosim.net.plant_proc), so no copy is sent (cosim run passes --no-router-copy)
        self.copy_to_router = not getattr(args, "no_router_copy", False)
        self.watch = ParentWatch()
        self.report_path = args.summary_json
        self.k = 0
        self.cpu0 = time.process_time()
        self.buf: dict[int, object] = {}  # uav -> its COSIM_STATE message of step k
        self.last = None
        self.stats = {"steps": 0, "resends": 0, "skipped_steps": 0, "stale_states": 0,
                      "unsendable": 0, "compute_s": 0.0, "law_cpu_s": 0.0}
        self.exit = "running"
        self.error = None

    def _compute(self) -> None:
        t = time.perf_counter()
        # COSIM_STATE is NED: ENU = (y, x, -z), the same floats decode_state gives
        msgs = [self.buf[j] for j in range(self.n)]
        pos = np.array([(m.y, m.x, -m.z) for m in msgs])[:, :self.dim]
        vel = np.array([(m.vy, m.vx, -m.vz) for m in msgs])[:, :self.dim]
        c = time.process_time()
        u = self.ctrl.step(pos, vel, self.dt, want_H=False, rows=self.rows).u_mps2[self.i]
        self.stats["law_cpu_s"] += time.process_time() - c
        t_ms = step_to_time_ms(self.k, self.period_us)
        try:
            sp = encode_setpoint(pad3(u), t_ms, self.sysid, COMPID_PLANT)
            copy = encode_setpoint(pad3(u), t_ms, 0, 0) if self.copy_to_router else None
        except ValueError:  # non-finite or beyond float32: the run is diverging
            self.stats["unsendable"] += 1
            sp = copy = None
        if sp is not None:
            self.link.send(sp)
            if self.copy_to_router:
                self.link.send(copy, self.router)
            self.last = (sp, copy)
        self.stats["steps"] += 1
        self.stats["compute_s"] += time.perf_counter() - t
        self.k += 1
        self.buf = {}

    def begin(self) -> None:
        """From here: HEARTBEATs to the router until the first batch (readiness)."""
        self.cpu0 = time.process_time()
        self._hello = encode_heartbeat("controller")
        self.link.send(self._hello, self.router)
        self._t_sent = time.monotonic()

    def idle(self, now: float) -> None:
        """No batch since the last look: every ``--resend-ms`` the last set-point again
        (before the first batch: a HEARTBEAT to the router)."""
        if now - self._t_sent < self.resend_s:
            return
        if self.last is None:
            self.link.send(self._hello, self.router)
        else:
            self.stats["resends"] += 1
            self.link.send(self.last[0])
            if self.last[1] is not None:
                self.link.send(self.last[1], self.router)
        self._t_sent = now

    def on_rx(self, rx, now: float) -> bool:
        """One received message; True when it ends the controller (end of run)."""
        if is_end(rx):
            self.exit = "ended"
            return True
        if rx.msg.get_type() != "COSIM_STATE":
            self.idle(now)
            return False
        m = rx.msg
        if m.step < self.k:
            self.stats["stale_states"] += 1
            return False
        if m.step > self.k:
            self.stats["skipped_steps"] += m.step - self.k
            self.k, self.buf = int(m.step), {}
        if 0 <= m.uav_id < self.n:
            self.buf[m.uav_id] = m
        if len(self.buf) == self.n:
            self._compute()
            self._t_sent = now
        return False

    def run(self) -> None:
        self.begin()
        while not self.watch.orphaned():
            rx = self.link.recv(timeout_s=self.resend_s)
            now = time.monotonic()
            if rx is None:
                self.idle(now)
                continue
            if self.on_rx(rx, now):
                return
        self.exit = "orphaned"

    def report(self) -> dict:
        return {"role": "controller", "uav": self.i, "next_step": self.k, **self.stats,
                "loop_cpu_s": round(time.process_time() - self.cpu0, 4),
                "impair": None if self.impairment is None else self.impairment.report(),
                "link": self.link.counters.as_dict(), "exit": self.exit, "error": self.error}


def run_controller(args) -> int:
    return run_node(f"cosim controller {args.id}", lambda: ControllerNode(args),
                    lambda node: node.run(), lambda node: node.link.close())

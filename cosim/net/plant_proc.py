"""``cosim plant --id I``: one UAV's plant, serving MAVLink 2 on a UDP port.

The plant is any of the project's plants (ideal, pointmass, jsbsim with its
flight-computer layer) built for UAV I alone: the scenario's initial state,
row I (an N = 1 instance is one UAV). It sends its state, stamped with the
step, to the router (``--router``) or, without one, to whoever talks to it
first with a valid signature (a foreign controller board, a test script).

Output messages (``--output``): ``cosim`` COSIM_STATE (float64, lossless;
what the project's controllers read), ``common`` LOCAL_POSITION_NED +
ATTITUDE (float32, common dialect: any MAVLink client can fly it), or
``both``. ``time_boot_ms`` / ``step`` are simulation time. Every state is
sent with a HEARTBEAT until the first set-point has been applied.

Input: SET_POSITION_TARGET_LOCAL_NED, acceleration only (type_mask 0x0C3F),
``time_boot_ms`` = the simulation time of the state it answers. Unsigned or
wrongly signed frames are dropped and counted by the link.

Clock ``lockstep`` (deterministic): the plant holds state n until the
set-point stamped n arrives, then steps and sends state n + 1; under a router,
in the same datagram, the set-point frame it stepped on (its controller's
frame as received: the router checks its signature with the UAV's key and
records it as the step's u, so controllers send the router no copy). Waiting, it
re-sends state n every ``--resend-ms`` (or three times its usual wait for a
set-point, when that is longer: :meth:`PlantServer.resend_after_s`). It falls
back (zero acceleration: for the ideal plant, straight-line flight; for the aircraft plants, through
the flight computer, wings level at constant speed, holding altitude) when
the router's clock tells it to (a TIMESYNC request stamped n: "your
controller is lost, step now"), or by itself after ``--fallback-ms`` without
a set-point once the run has started (its first set-point applied). Before
that it waits for step 0's set-point however long start-up takes (2N
processes loading their code on 2 cores, a controller started by hand): a
controller that never comes is the orchestrator's start-up timeout's to
report, and a plant that fell back at step 0 would no longer reproduce the
in-process run.

Clock ``realtime`` (hardware in the loop): paced to the wall clock from the
start epoch the router sends (TIMESYNC request, ts1 = Unix time in ns of
step 0; without a router, from the first message of the peer). At the end of
period n the plant applies the newest set-point received: stamped n is on
time; older, it is held while its age is at most ``--hold-ms``; older still
(or none) the plant falls back. Lateness, holds and fallbacks are counted.

End of the run: a signed COMMAND_LONG from the router (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
param1 = param2 = 2; :func:`cosim.transport.messages.encode_end_of_run`) ends the
plant (exit ``ended``): how a plant started by hand (``--external``) learns it.

On exit (SIGTERM from the orchestrator, Ctrl-C, the orchestrator gone, an
error) the plant writes ``--summary-json`` (JSON: steps, fallbacks with the first
one's step and time, holds, late set-points, link counters).
"""
from __future__ import annotations

import time

import numpy as np

from cosim.loop.compiled import warm_up
from cosim.config.initial import InitialState
from cosim.plants.registry import get_plant
from cosim.transport import MavlinkUdpLink
from cosim.transport.messages import (
    COMPID_PLANT,
    WireFormatError,
    decode_setpoint,
    encode_heartbeat,
    encode_state,
    encode_viewer_messages,
    sysid_for_uav,
    time_ms_to_step,
)

from .clock import get_clock
from .common import (
    ParentWatch,
    agent_state,
    is_end,
    is_tick,
    load_key_arg,
    parse_addr,
    process_impairment,
    run_node,
    uav_setup,
)
from .options import net_default

__all__ = ["PlantServer", "run_plant"]




def one_uav(init: InitialState, i: int) -> InitialState:
    s = slice(i, i + 1)
    return InitialState(init.pos_m[s].copy(), init.vel_mps[s].copy(), init.speed_mps[s].copy(),
                        init.heading_rad[s].copy(), [])


class PlantServer:
    """The plant of one UAV behind a MAVLink link (see the module docstring)."""

    def __init__(self, args):
        u = uav_setup(args)
        sc, init, self.i, self.dt, self.period_us = u.sc, u.init, u.i, u.dt, u.period_us
        kind = args.plant or sc.sim.plant
        self.dim = sc.dim
        # seeded as UAV i of the in-process swarm (the same turbulence, cosim.plants.flight)
        spec = get_plant(kind)  # the same construction as inproc (cosim.plants.registry)
        self.plant = spec.make(sc, one_uav(init, self.i), self.dt, u.seed, [self.i])
        warm_up(aircraft=spec.aircraft)   # before the clock (cosim.loop.compiled)
        self.sysid = sysid_for_uav(self.i)
        key = load_key_arg(args.key_file, args.no_signing)
        # The command line, else the scenario's [net] (port and router only if it has one:
        # without them the plant serves whoever talks to it first), else loopback defaults.
        host, port = u.ports.plant(self.i)
        host = args.bind or host
        port = args.port if args.port is not None else (port if u.net else 0)
        router = parse_addr(args.router) if args.router else (u.ports.router if u.net else None)
        peers = {router: ("router", None)} if router is not None else {}
        self.impairment = process_impairment(u.impair, u.seed, f"plant{self.i}", peers, self.i)
        self.link = MavlinkUdpLink((host, port), router, self.sysid, COMPID_PLANT, key,
                                   impairment=self.impairment)
        self.output = args.output
        self.clock = args.clock or (u.net["clock"] if u.net else net_default("clock"))
        # lock step under a router: the set-point frame applied rides with the next state
        # (its controller's frame as received, signature and all), so the router has each
        # set-point without a copy from the controller: one datagram per direction a step
        self.bundle = (router is not None and self.clock == "lockstep"
                       and self.output in ("cosim", "both"))
        self.sp_frame: bytes | None = None  # the set-point frame of the last step taken
        self.resend_s = args.resend_ms / 1e3
        # lock step: the usual wait from a state to its set-point (a running mean), so that a
        # swarm whose step simply takes longer than --resend-ms is not flooded with re-sent
        # states (and the router's re-sent batches of N states each, to every controller)
        self._round_trip_s = 0.0
        self.fallback_s = args.fallback_ms / 1e3
        hold_ms = args.hold_ms if args.hold_ms is not None else \
            (u.net["hold_ms"] if u.net else net_default("hold_ms"))
        self.hold_steps = int(hold_ms / 1e3 / self.dt + 1e-9)
        self.watch = ParentWatch(enabled=router is not None)
        self.report_path = args.summary_json
        self.k = 0
        self.st = self.plant.state()
        self.applied_any = False
        self.stats = {"setpoints_applied": 0, "fallback_steps": 0, "held_steps": 0,
                      "late_setpoints": 0, "future_setpoints": 0, "bad_setpoints": 0,
                      "ticks": 0, "resends": 0, "overruns": 0, "plant_cpu_s": 0.0}
        self.cpu0 = time.process_time()  # reset when the loop starts (loop_cpu_s)
        self.first_fallback = None
        self.sp_stamps: set[int] = set()  # the steps a set-point was received for
        self.episodes: list[dict] = []  # fallback episodes: first step, time, reason, length
        # real time: the set-points on time, by whole ms before the end of their period
        # (bin m: m to m + 1 ms; the last: a whole period or more)
        self.rt_margin_ms: list[int] = []
        self.exit = "running"
        self.error = None

    # --- wire --------------------------------------------------------------------
    def send_state(self) -> None:
        a = agent_state(self.i, self.k, self.period_us, self.st.pos_m[0], self.st.vel_mps[0],
                        self.st.extra)
        msgs = []
        if not self.applied_any:
            msgs.append(encode_heartbeat("plant"))
        if self.output in ("cosim", "both"):
            msgs.append(encode_state(a))
        if self.output in ("common", "both"):
            msgs.extend(encode_viewer_messages(a))
        if self.bundle and self.sp_frame is not None:
            self.link.send_many(msgs, frames_after=(self.sp_frame,))
        else:
            self.link.send_many(msgs)

    def _setpoint(self, rx):
        """(accel (dim,), step) of a set-point message, or None (counted) if unusable."""
        try:
            accel, t_ms = decode_setpoint(rx.msg)
            step = time_ms_to_step(t_ms, self.period_us)
            self.sp_stamps.add(step)
            return accel[:self.dim], step
        except WireFormatError:
            self.stats["bad_setpoints"] += 1
            return None

    def _apply(self, accel, fallback_reason: str | None = None, held: bool = False) -> None:
        if fallback_reason is not None:
            accel = np.zeros(self.dim)
            self.stats["fallback_steps"] += 1
            ep = self.episodes[-1] if self.episodes else None
            if ep is not None and ep["step"] + ep["steps"] == self.k:
                ep["steps"] += 1  # the same episode goes on
            elif len(self.episodes) < 100:
                self.episodes.append({"step": self.k, "t_s": self.k * self.dt,
                                      "reason": fallback_reason, "steps": 1})
            if self.first_fallback is None:
                self.first_fallback = {"step": self.k, "t_s": self.k * self.dt,
                                       "reason": fallback_reason}
        elif not held:
            self.stats["setpoints_applied"] += 1
        t = time.process_time()
        self.plant.step(np.asarray(accel, dtype=float).reshape(1, self.dim))
        self.k += 1
        self.st = self.plant.state()
        self.stats["plant_cpu_s"] += time.process_time() - t
        self.applied_any = True
        self.send_state()

    # --- lock-step ----------------------------------------------------------------
    def lockstep_begin(self) -> None:
        """Lock step from here: state 0 out, the resend and fallback timers started."""
        self.cpu0 = time.process_time()
        self.send_state()
        self._t_wait0 = self._t_sent = time.monotonic()

    def lockstep_idle(self, now: float) -> None:
        """Nothing (for this plant) since the last look: fall back after ``--fallback-ms``
        without a set-point once started, else re-send the state when it is time
        (:meth:`resend_after_s`)."""
        if self.applied_any and now - self._t_wait0 >= self.fallback_s:
            self.sp_frame = None
            self._apply(None, "no set-point within --fallback-ms")
            self._t_wait0 = self._t_sent = now
        elif now - self._t_sent >= self.resend_after_s():
            self.stats["resends"] += 1
            self.send_state()
            self._t_sent = now

    def resend_after_s(self) -> float:
        """Lock step: re-send the state after ``--resend-ms``, or after three times the usual
        wait for a set-point if that is longer (at most 20 ``--resend-ms``): a lost datagram
        is still recovered, and a slow step (100 UAVs on 2 cores) is not a lost one. Only
        when a re-send happens depends on it, never what the plant computes."""
        return min(max(self.resend_s, 3.0 * self._round_trip_s), 20.0 * self.resend_s)

    def lockstep_rx(self, rx, now: float) -> bool:
        """One received message in lock step; True when it ends the plant (end of run)."""
        if is_end(rx):
            self.exit = "ended"
            return True
        if self._lockstep_message(rx):
            if self.k > 1:   # step 0's wait is the start-up's
                self._round_trip_s += 0.2 * ((now - self._t_wait0) - self._round_trip_s)
            self._t_wait0 = self._t_sent = now
        return False

    def run_lockstep(self) -> None:
        self.lockstep_begin()
        while not self.watch.orphaned():
            rx = self.link.recv(timeout_s=self.resend_s)
            now = time.monotonic()
            if rx is None:
                self.lockstep_idle(now)
                continue
            if self.lockstep_rx(rx, now):
                return
        self.exit = "orphaned"

    def _lockstep_message(self, rx) -> bool:
        """Handle one message in lock step; True if the plant stepped."""
        typ = rx.msg.get_type()
        if typ == "SET_POSITION_TARGET_LOCAL_NED":
            sp = self._setpoint(rx)
            if sp is None:
                return False
            accel, step = sp
            if step == self.k:
                self.sp_frame = rx.frame
                self._apply(accel)
                return True
            self.stats["late_setpoints" if step < self.k else "future_setpoints"] += 1
        elif is_tick(rx):
            self.stats["ticks"] += 1
            if rx.msg.ts1 // (self.period_us * 1000) == self.k:
                self.sp_frame = None
                self._apply(None, "controller lost (router's clock)")
                return True
        elif typ == "HEARTBEAT" and self.k == 0 and not self.applied_any:
            self.send_state()  # a new peer: answer at once
        return False

    # --- real time ----------------------------------------------------------------
    # One UAV's real-time rule, in pieces that a process of one UAV (run_realtime) and a
    # host of K (cosim.net.host) call alike: the epoch from the first message that gives
    # it (realtime_epoch), step 0 at the epoch (realtime_begin), every message of a
    # period (realtime_rx), and at the end of each period the newest set-point applied,
    # held or fallen back from (realtime_step).
    rt_t0: float | None = None   # Unix s of step 0, once known
    rt_begun = False
    rt_latest = None             # the newest usable set-point so far: (accel, step)
    rt_last_sp_step: int | None = None   # the step of the last set-point applied or held

    def realtime_hello(self) -> None:
        """Readiness, until the start epoch arrives (to the router or the peer)."""
        if self.link.remote_addr is not None:
            self.link.send(encode_heartbeat("plant"))

    def realtime_epoch(self, rx) -> float | None:
        """The wall-clock epoch (Unix s) of step 0 that message ``rx`` gives, else None: the
        router's TIMESYNC; standalone (no router), the first message of a peer."""
        if is_tick(rx):
            return rx.msg.ts1 / 1e9
        if self.link.remote_addr is not None and not self.watch._ppid:
            return time.time()  # standalone: a peer has appeared
        return None

    def realtime_begin(self, t0: float) -> None:
        """Step 0 at the epoch ``t0`` (Unix s): state 0 out."""
        self.rt_t0, self.rt_begun, self.rt_latest = t0, True, None
        self.rt_margin_ms = [0] * (int(self.dt * 1e3) + 1)
        self.cpu0 = time.process_time()
        self.send_state()

    def realtime_deadline(self) -> float:
        """The end of the current period (Unix s): when :meth:`realtime_step` is due."""
        return self.rt_t0 + (self.k + 1) * self.dt

    def realtime_rx(self, rx) -> bool:
        """One message of the current period; True when it ends the plant (end of run).
        A set-point stamped later than the current step is counted and dropped; one
        stamped earlier is counted late (and kept if it is the newest so far)."""
        if is_end(rx):
            self.exit = "ended"
            return True
        if rx.msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return False
        sp = self._setpoint(rx)
        if sp is None:
            return False
        if sp[1] > self.k:
            self.stats["future_setpoints"] += 1
            return False
        if sp[1] < self.k:
            self.stats["late_setpoints"] += 1
        else:   # on time: how long before the end of its period (ms, 1 ms bins)
            margin = int((self.realtime_deadline() - time.time()) * 1e3)
            self.rt_margin_ms[min(max(margin, 0), len(self.rt_margin_ms) - 1)] += 1
        if self.rt_latest is None or sp[1] > self.rt_latest[1]:
            self.rt_latest = sp
        return False

    def realtime_step(self) -> None:
        """The end of period k: set-point k applied; else the newest older one held while
        it is at most ``--hold-ms`` old; else the fallback. A period ended more than a
        period late is counted (``overruns``)."""
        if time.time() > self.realtime_deadline() + self.dt:
            self.stats["overruns"] += 1
        latest = self.rt_latest
        if latest is not None and latest[1] == self.k:
            self.rt_last_sp_step = latest[1]
            self._apply(latest[0])
        elif latest is not None and self.k - latest[1] <= self.hold_steps:
            self.stats["held_steps"] += 1
            self.rt_last_sp_step = latest[1]
            self._apply(latest[0], held=True)
        else:
            why = "no set-point yet" if latest is None else \
                f"last set-point older than --hold-ms (step {latest[1]})"
            self._apply(None, why)

    def run_realtime(self) -> None:
        """One UAV in its own process: the epoch, then each period's messages until its
        deadline, then :meth:`realtime_step`."""
        t0 = None
        while t0 is None:
            if self.watch.orphaned():
                raise SystemExit(0)
            rx = self.link.recv(timeout_s=0.1)
            if rx is None:
                self.realtime_hello()
            else:
                t0 = self.realtime_epoch(rx)
        while time.time() < t0:
            time.sleep(min(0.01, max(0.0, t0 - time.time())))
        self.realtime_begin(t0)
        while not self.watch.orphaned():
            deadline = self.realtime_deadline()
            while True:
                rx = self.link.recv(timeout_s=max(0.0, deadline - time.time()))
                if rx is None:
                    if time.time() >= deadline:
                        break
                    continue
                if self.realtime_rx(rx):
                    return
            self.realtime_step()
        self.exit = "orphaned"

    def report(self) -> dict:
        return {"role": "plant", "uav": self.i, "clock": self.clock, "steps": self.k,
                "sim_time_s": self.k * self.dt, **self.stats,
                "loop_cpu_s": round(time.process_time() - self.cpu0, 4),
                "first_fallback": self.first_fallback, "fallback_episodes": self.episodes,
                "last_setpoint_step": self.rt_last_sp_step,
                "setpoint_margin_ms": self.rt_margin_ms,
                "lost_setpoints": self.k - sum(1 for s in self.sp_stamps if s < self.k),
                "plant_counters": self.plant.counters(),
                "link": self.link.counters.as_dict(),
                "impair": None if self.impairment is None else self.impairment.report(),
                "exit": self.exit, "error": self.error,
                "final": {"pos_m": self.st.pos_m[0].tolist(),
                          "vel_mps": self.st.vel_mps[0].tolist()}}


def run_plant(args) -> int:
    def run(srv: PlantServer) -> None:
        if args.print_port:
            print(f"PORT {srv.link.local_addr[1]}", flush=True)
        get_clock(srv.clock).run_plant(srv)

    def close(srv: PlantServer) -> None:
        srv.link.close()
        srv.plant.close()

    return run_node(f"cosim plant {args.id}", lambda: PlantServer(args), run, close)

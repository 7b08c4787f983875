"""The orchestrator of ``cosim run --transport udp``: processes, clock, router, recorder.

::

        cosim run (orchestrator: supervisor + clock + router + recorder)
        ┌──────────────────────────────────────────────────────────────────┐
        │ run_loop ── RemoteSwarmPlant.state()   gathers COSIM_STATE n     │
        │          ── RemoteController.step()    relays them, gathers u_n  │
        │ own SwarmController: geometry, H, k_hat for metrics (same maths) │
        │ router link  127.0.0.1:B   (sysid 255, comp 190)                 │
        └───────▲──────────────────────────┬───────────────────▲───────────┘
     COSIM_STATE n (plant i)     batch of N COSIM_STATE n     set-point copy n
                │                 (as the plants signed them) (target 0)
                │                          ▼                   │
        ┌───────┴────────┐  SET_POSITION_TARGET_LOCAL_NED ┌────┴──────────────┐
        │ cosim plant i  │◄───────────────────────────────│ cosim controller i│
        │ B+1+i          │   accel only, stamp = step n   │ B+1+N+i           │
        └────────────────┘                                └───────────────────┘
              ... one pair per UAV i = 0..N-1 (2N processes) ...

Per step n (lock step): every plant sends its state n to the router; when
the router has all N it relays the batch to every controller at once (before
the run loop evaluates the orchestrator's own law for the metrics); each
controller computes u_n and sends its set-point to its own plant (and a copy
to the router, which is what the telemetry records as u); each plant steps
on set-point n and sends state n + 1. The run loop (:mod:`cosim.runloop`)
is unchanged: the orchestrator gives it a :class:`RemoteSwarmPlant` and a
:class:`RemoteController`.

Recovery (lock step): a waiting side re-sends (plant: state n; controller:
its last set-point), and the router answers a re-sent state n by re-sending
batch n to that UAV's controller (the batch was lost). Duplicates and stale
stamps are dropped. A controller that exits, or sends no set-point for
``ctrl_lost_s``, is *lost*: the router's clock then sends its plant a
TIMESYNC request stamped n each step ("step now"), on which the plant falls
back (zero acceleration: wings level, holding altitude, for the aircraft
plants). A plant that exits or sends nothing for ``plant_lost_s`` ends the
run: the run loop records outcome "diverged" with the reason, and the
telemetry and summary up to that step are written.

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

Supervision: the children are started with ``sys.executable -m cosim`` in
their own sessions (so a Ctrl-C reaches the orchestrator only, which then
stops them), stopped with SIGTERM (they write their JSON reports), killed
after a grace period, and always reaped; a child also exits by itself when
its parent is gone. Signing is on by default: ``--key-file``, else
COSIM_MAVLINK_KEY, else a fresh per-run key in a private temporary file
that the children read and that is deleted at the end.
"""
from __future__ import annotations

import json
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controllers.swarm import StepInfo
from cosim.compiled import warm_up
from cosim.errors import ScenarioError, SimulationError
from cosim.plants.base import PlantState
from cosim.plants.registry import WIRE_EXTRAS, get_plant
from cosim.transport import MavlinkUdpLink
from cosim.transport.keys import DEFAULT_KEY_ENV, generate_key_hex, key_from_env, key_from_file
from cosim.transport.codec import Mavlink2Codec, signing_time_now
from cosim.transport.messages import (COMPID_CONTROLLER, COMPID_PLANT, WireFormatError,
                                      decode_setpoint, decode_state, encode_heartbeat,
                                      encode_state, encode_timesync_request,
                                      encode_viewer_messages, sysid_for_uav, time_ms_to_step)

from .common import (DEFAULT_BASE_PORT, HOST, ROUTER_COMPID, ROUTER_SYSID, Ports, hosts_tuple,
                     parse_addr)

__all__ = ["NetOptions", "UdpSwarm", "RemoteSwarmPlant", "RemoteController", "start_swarm"]


@dataclass
class NetOptions:
    """Settings of a UDP run (``cosim run --transport udp``).

    ``host`` is the router's address (and every process's unless ``plant_hosts`` /
    ``controller_hosts`` say otherwise: one host, ``"h1,h2,..."`` or a list of N).
    """

    base_port: int = DEFAULT_BASE_PORT
    host: str = HOST
    plant_hosts: str | list | None = None
    controller_hosts: str | list | None = None
    clock: str = "lockstep"
    key_file: str | None = None
    signing: bool = True
    resend_ms: float = 50.0
    # A process that exits is noticed at once (poll); these only catch hung or silent ones,
    # and are generous because a loaded 2-core machine can stall a process for seconds.
    ctrl_lost_s: float = 5.0
    plant_fallback_ms: float = 10000.0
    plant_lost_s: float = 30.0
    hold_ms: float = 100.0
    startup_s: float = 300.0
    telemetry_out: str | None = None   # HOST:PORT for third-party viewers (common messages)
    external: str | None = None        # e.g. "controller3,plant5": started by someone else
    kill: str | None = None            # fault injection, e.g. "controller3@2.0": SIGKILL at t

    @classmethod
    def from_dict(cls, d: dict | None) -> NetOptions:
        d = {k: v for k, v in (d or {}).items() if v is not None}
        known = cls.__dataclass_fields__
        bad = set(d) - set(known)
        if bad:
            raise ScenarioError(f"unknown UDP option(s): {', '.join(sorted(bad))}")
        return cls(**d)

    @classmethod
    def merged(cls, scenario_net: dict | None, cli: dict | None) -> NetOptions:
        """The scenario's ``[net]`` section, each key overridden by the command line's."""
        d = {k: v for k, v in (scenario_net or {}).items() if v is not None}
        d.update({k: v for k, v in (cli or {}).items() if v is not None})
        return cls.from_dict(d)


def _parse_kills(spec: str | None, names: set[str], dt: float) -> dict[int, list[str]]:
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


class _Children:
    """Started processes: spawn, poll, stop (SIGTERM, then SIGKILL), always reap."""

    def __init__(self, log_dir: Path, external=()):
        self.log_dir = log_dir
        self.external = set(external)
        self.external_cmds: dict[str, str] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.exited: dict[str, int] = {}
        self._logs = []

    def spawn(self, name: str, argv: list[str], env: dict) -> None:
        if name in self.external:
            cmd = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "cosim", *argv])
            self.external_cmds[name] = cmd
            print(f"cosim: udp: waiting for external {name}; start it with:\n  {cmd}",
                  file=sys.stderr, flush=True)
            return
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        self._logs.append(log)
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "cosim", *argv], stdin=subprocess.DEVNULL, stdout=log,
            stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def newly_exited(self) -> list[tuple[str, int]]:
        out = []
        for name, p in self.procs.items():
            if name not in self.exited:
                code = p.poll()
                if code is not None:
                    self.exited[name] = code
                    out.append((name, code))
        return out

    def pids(self) -> list[int]:
        return [p.pid for p in self.procs.values()]

    def kill(self, name: str) -> None:
        """SIGKILL child ``name`` and wait for it (fault injection, ``--kill``)."""
        p = self.procs[name]
        if p.poll() is None:
            p.kill()
        p.wait()

    def stop(self, grace_s: float = 5.0) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
        for name, p in self.procs.items():
            code = p.wait()
            self.exited.setdefault(name, code)
        for log in self._logs:
            log.close()
        self._logs = []


class UdpSwarm:
    """2N processes and the router; see the module docstring.

    Use :func:`start_swarm`, which returns the run loop's plant and controller.
    """

    def __init__(self, sc, opts, net: NetOptions, init, local_ctrl, plant_kind: str,
                 controller: str, seed: int, dt: float, out: Path):
        self.sc, self.net, self.local = sc, net, local_ctrl
        self.n, self.dim = sc.n, sc.dim
        self.plant_kind = plant_kind
        spec = get_plant(plant_kind)
        # what the wire carries back for the telemetry (alt_m only in planar scenarios)
        self.wire_extras = [x for x in spec.wire_extras if x != "alt_m" or self.dim == 2]
        self.dt = dt
        self.period_us = round(dt * 1e6)
        if abs(self.period_us - dt * 1e6) > 1e-6 or self.period_us % 1000:
            raise ScenarioError(f"--transport udp needs a control period of whole ms "
                                f"(the set-point stamp time_boot_ms), got {dt * 1e3:g} ms")
        if not Path(sc.path).is_file():
            raise ScenarioError(f"--transport udp: the scenario must be a file the processes "
                                f"can load, got {sc.path!r}")
        self.scenario_file = str(Path(sc.path).resolve())
        from cosim.scenario import load_scenario  # noqa: PLC0415

        if load_scenario(self.scenario_file).sections != sc.sections:
            raise ScenarioError(f"--transport udp: the scenario differs from its file "
                                f"{sc.path} (changed after loading?); the processes load the "
                                f"file, so write the changed scenario to a file first")
        self.ports = Ports(int(net.base_port), self.n, net.host,
                           hosts_tuple(net.plant_hosts, self.n, "plant hosts"),
                           hosts_tuple(net.controller_hosts, self.n, "controller hosts"))
        self.ports.check()
        self.out = out
        self.net_dir = out / "net"
        self.net_dir.mkdir(parents=True, exist_ok=True)
        self._tmp = None
        self.key, self.key_source, key_path = self._key()
        external = [x.strip() for x in (net.external or "").split(",") if x.strip()]
        names = {f"{r}{i}" for r in ("plant", "controller") for i in range(self.n)}
        bad = [x for x in external if x not in names]
        if bad:
            raise ScenarioError(f"--external {','.join(bad)}: expected names like plant0 or "
                                f"controller12 (UAVs 0..{self.n - 1})")
        self.children = _Children(self.net_dir, external)
        self.kills = _parse_kills(net.kill, names - set(external), dt)
        self.lost_ctrl: dict[int, dict] = {}
        self.lost_plant: dict[int, dict] = {}
        self.states: dict[int, dict[int, object]] = {}
        self.batches: dict[int, list] = {}
        self.raw: dict[int, dict[int, bytes]] = {}  # step -> uav -> the plant's frame
        self._polled = 0.0  # when _supervise last polled the children
        self.sp: dict[int, dict[int, np.ndarray]] = {}
        self.latest_sp: dict[int, tuple[int, np.ndarray]] = {}
        self.last_state: dict[int, object] = {}
        self.seen: set[tuple[int, int]] = set()
        self.stats = {"states": 0, "duplicate_states": 0, "reforwards": 0, "ticks": 0,
                      "setpoint_copies": 0, "bad_setpoints": 0, "states_filled": 0,
                      "late_states": 0,
                      "relay_skipped_steps": 0, "recorder_filled": 0,
                      "relay_datagrams": 0, "relay_errors": 0,
                      "batches": 0, "other_messages": 0}
        self.k = 0
        self.t0 = None
        self.wall0 = time.monotonic()
        self.cpu0 = time.process_time()
        self._cur = None
        self._relayed = -1
        self._closed = False
        self._prev_sigterm = None
        self.link = MavlinkUdpLink(self.ports.router, None, ROUTER_SYSID, ROUTER_COMPID, self.key,
                                   stamp_rules={}, rcvbuf_bytes=1 << 22)
        self._relay_codec = Mavlink2Codec(ROUTER_SYSID, ROUTER_COMPID, self.key, link_id=1)
        self.link_relay_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.link_relay_sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        loopback = all(self.ports.controller(i)[0].startswith("127.") for i in range(self.n))
        self._relay_max = 65000 if loopback else 1400
        self.viewer = None
        if net.telemetry_out:
            self.viewer = _ViewerOut(parse_addr(net.telemetry_out), self.n, self.key,
                                     max(1, sc["sim"]["control_rate_hz"]
                                         // sc["sim"]["output_rate_hz"]),
                                     sc["sim"]["control_rate_hz"])
        # compile or load the code here once, before the 2N children load it (cosim.compiled)
        warm_up(local_ctrl, init, dt, aircraft=spec.aircraft, run_loop=True)
        try:
            self._spawn_all(opts, plant_kind, controller, seed, key_path)
            self._install_sigterm()
            self._wait_ready()
        except BaseException:
            self.close()
            raise

    # --- set-up -----------------------------------------------------------------
    def _key(self):
        if not self.net.signing:
            return None, "off", None
        if self.net.key_file:
            return key_from_file(self.net.key_file), "file", self.net.key_file
        key = key_from_env(DEFAULT_KEY_ENV)
        if key is not None:
            return key, f"environment ({DEFAULT_KEY_ENV})", None
        self._tmp = tempfile.TemporaryDirectory(prefix="cosim-key-")
        path = Path(self._tmp.name) / "mavlink.key"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(generate_key_hex() + "\n")
        return key_from_file(path), "generated for this run", str(path)

    def _spawn_all(self, opts, plant_kind, controller, seed, key_path) -> None:
        env = dict(os.environ)
        env.setdefault("JSBSIM_DEBUG", "0")
        common = [self.scenario_file, "--seed", str(seed), "--resend-ms", str(self.net.resend_ms)]
        if opts.allow_violations:
            common.append("--allow-assumption-violations")
        if key_path is not None:
            common += ["--key-file", str(key_path)]
        elif not self.net.signing:
            common.append("--no-signing")
        router = f"{self.net.host}:{self.ports.base}"
        self._check_local_hosts()
        for i in range(self.n):
            self.children.spawn(f"plant{i}", [
                "plant", *common, "--id", str(i), "--plant", plant_kind,
                "--host", self.ports.plant(i)[0],
                "--port", str(self.ports.plant(i)[1]), "--router", router,
                "--clock", self.net.clock, "--fallback-ms", str(self.net.plant_fallback_ms),
                "--hold-ms", str(self.net.hold_ms),
                "--report", str(self.net_dir / f"plant{i}.json")], env)
        for i in range(self.n):
            host, port = self.ports.plant(i)
            self.children.spawn(f"controller{i}", [
                "controller", *common, "--id", str(i), "--controller", controller,
                "--host", self.ports.controller(i)[0],
                "--port", str(self.ports.controller(i)[1]), "--plant-addr", f"{host}:{port}",
                "--router", router, "--report", str(self.net_dir / f"controller{i}.json")], env)

    def _check_local_hosts(self) -> None:
        """Every process started here must be able to bind its host on this machine."""
        todo = [(f"plant{i}", self.ports.plant(i)[0]) for i in range(self.n)] + \
            [(f"controller{i}", self.ports.controller(i)[0]) for i in range(self.n)]
        ok: dict[str, bool] = {}
        for name, host in todo:
            if name in self.children.external:
                continue
            if host not in ok:
                try:
                    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                        s.bind((host, 0))
                    ok[host] = True
                except OSError:
                    ok[host] = False
            if not ok[host]:
                raise ScenarioError(f"{name}: host {host} is not an address of this machine; "
                                    f"start it there and name it in --external")

    def _install_sigterm(self) -> None:
        """SIGTERM to the orchestrator behaves like Ctrl-C (so the children are stopped)."""
        def _handler(signum, frame):  # noqa: ARG001
            raise KeyboardInterrupt

        try:
            self._prev_sigterm = signal.signal(signal.SIGTERM, _handler)
        except ValueError:  # not the main thread
            self._prev_sigterm = None

    def _wait_ready(self) -> None:
        want = {(i + 1, c) for i in range(self.n) for c in (COMPID_PLANT, COMPID_CONTROLLER)}
        deadline = time.monotonic() + self.net.startup_s
        while not want <= self.seen:
            self.pump(0.05)
            for name, code in self.children.newly_exited():
                raise SimulationError(f"{name} exited with code {code} during start-up "
                                      f"(log: {self.net_dir / (name + '.log')})")
            if time.monotonic() > deadline:
                missing = sorted(want - self.seen)
                raise SimulationError(f"processes not ready after {self.net.startup_s:g} s: "
                                      f"(sysid, compid) {missing}")
        self.wall0 = time.monotonic()
        self.cpu0 = time.process_time()
        (self.net_dir / "ready").write_text(f"{time.time():.6f}\n")  # for supervisors, tests
        if self.net.clock == "realtime":
            self.t0 = time.time() + 0.5  # the start epoch must reach every plant first
            for i in range(self.n):
                for _ in range(3):
                    self.link.send(encode_timesync_request(int(self.t0 * 1e9)), self.ports.plant(i))

    # --- router -------------------------------------------------------------------
    def pump(self, timeout_s: float) -> None:
        rx = self.link.recv(timeout_s=timeout_s)
        if rx is None:
            return
        self._handle(rx)
        for rx in self.link.recv_all():
            self._handle(rx)
        if self.t0 is not None:
            self._relay_due()

    def _relay_due(self) -> None:
        """Real time: relay every complete step at once, and a step whose deadline (half a
        period after its wall-clock time) has passed with the missing UAVs' last states.
        Relaying is the router's job, independent of the recorder (the run loop): a slow
        recorder lags, the swarm's loop does not. Steps more than two periods old when
        their turn comes are skipped (counted), so a stalled router catches up."""
        due = int((time.time() - self.t0) / self.dt - 0.5)
        first = self._relayed + 1
        if due - first > 2:
            self.stats["relay_skipped_steps"] += due - 2 - first
            first = due - 2
        for s in range(first, max(self.states, default=-1) + 1):
            d = self.states.get(s, {})
            if len(d) == self.n:
                self._forward(s, d)
            elif s <= due and all(j in d or j in self.last_state for j in range(self.n)):
                self._forward(s, self._fill(s, d))
            else:
                break

    def _handle(self, rx) -> None:
        typ = rx.msg.get_type()
        self.seen.add((rx.sysid, rx.compid))
        if typ == "COSIM_STATE" and rx.compid == COMPID_PLANT:
            j, s = int(rx.msg.uav_id), int(rx.msg.step)
            if not 0 <= j < self.n or j != rx.sysid - 1:
                self.stats["other_messages"] += 1
                return
            if s in self.batches:
                if self.net.clock == "realtime":  # relayed without it (held): too late
                    self.stats["late_states"] += 1
                    self._note_last(j, s, rx.msg)
                    return
                self.stats["duplicate_states"] += 1
                if s == max(self.batches):  # a plant waiting: its controller missed the batch
                    self._send_batch_to(j, s)
                    self.stats["reforwards"] += 1
                return
            d = self.states.setdefault(s, {})
            if j in d:
                self.stats["duplicate_states"] += 1
                self.raw.setdefault(s, {})[j] = rx.frame  # a re-send: relay the newest frame
                return
            d[j] = self._note_last(j, s, rx.msg)
            self.raw.setdefault(s, {})[j] = rx.frame  # relayed as it is (_pack_batch)
            self.stats["states"] += 1
        elif typ == "SET_POSITION_TARGET_LOCAL_NED" and rx.compid == COMPID_CONTROLLER:
            j = rx.sysid - 1
            try:
                accel, t_ms = decode_setpoint(rx.msg)
                s = time_ms_to_step(t_ms, self.period_us)
            except WireFormatError:
                self.stats["bad_setpoints"] += 1
                return
            if not 0 <= j < self.n:
                return
            self.sp.setdefault(s, {})[j] = accel[:self.dim]
            self.stats["setpoint_copies"] += 1
            if j not in self.latest_sp or self.latest_sp[j][0] <= s:
                self.latest_sp[j] = (s, accel[:self.dim])
        elif typ != "HEARTBEAT":
            self.stats["other_messages"] += 1

    def _note_last(self, j: int, s: int, msg):
        st = decode_state(msg)
        if j not in self.last_state or self.last_state[j].step < s:
            self.last_state[j] = st
        return st

    def _pack_batch(self, s: int, states: dict) -> list[bytes]:
        """The batch's datagrams, built once for all N controllers. Each state goes as its
        plant sent and signed it (``raw``: nothing to re-pack or re-sign); a state the router
        filled in (real time: a missing UAV's last state, re-stamped) is packed and signed
        as the router on signing link 1, a stream of its own, so its signing timestamps
        never interleave with the router link's (link 0). On loopback the batch is one
        datagram, else datagrams of at most 1400 bytes. A plant's frame signed more than
        30 s ago (a long start-up) is re-signed too: a receiver refuses a new signing stream
        that starts over a minute behind its clock."""
        raw = self.raw.pop(s, {})
        oldest = signing_time_now() - _RELAY_MAX_AGE_10US
        frames = [raw[j] if j in raw and _fresh(raw[j], oldest)
                  else self._relay_codec.pack(encode_state(states[j])) for j in range(self.n)]
        out, chunk, size = [], [], 0
        for frame in frames:
            if chunk and size + len(frame) > self._relay_max:
                out.append(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        if chunk:
            out.append(b"".join(chunk))
        return out

    def _send_batch_to(self, j: int, s: int) -> None:
        if j in self.lost_ctrl:
            self._tick(j, s)
        else:
            addr = self.ports.controller(j)
            for data in self.batches[s]:
                try:
                    self.link_relay_sock.sendto(data, addr)
                    self.stats["relay_datagrams"] += 1
                except OSError:
                    self.stats["relay_errors"] += 1

    def _tick(self, j: int, s: int) -> None:
        self.stats["ticks"] += 1
        self.link.send(encode_timesync_request(s * self.period_us * 1000), self.ports.plant(j))

    def _forward(self, s: int, states: dict) -> None:
        self._relayed = max(self._relayed, s)
        self.batches[s] = self._pack_batch(s, states)
        self.stats["batches"] += 1
        if self.viewer is not None:
            self.viewer.send(s, states)
        for j in range(self.n):
            self._send_batch_to(j, s)
        for old in [x for x in self.batches if x < s - 2]:
            del self.batches[old]
        keep = min(s, self.k) - 2  # the recorder (run loop) may lag behind the relay
        for table in (self.states, self.sp, self.raw):
            for old in [x for x in table if x < keep]:
                del table[old]

    # --- supervision --------------------------------------------------------------
    def _supervise(self) -> None:
        """Notice children that exited (polled at most every 50 ms: polling 26 processes
        costs ~40 us, and the loops that call this turn several times a step)."""
        now = time.monotonic()
        if now - self._polled < 0.05:
            return
        self._polled = now
        for name, code in self.children.newly_exited():
            role, j = ("plant", int(name[5:])) if name.startswith("plant") else \
                ("controller", int(name[10:]))
            why = f"process exited with code {code}"
            if role == "controller":
                self._lose_controller(j, why)
            else:
                self.lost_plant.setdefault(j, {"uav": j, "step": self.k,
                                               "t_s": self.k * self.dt, "reason": why})

    def _lose_controller(self, j: int, why: str) -> None:
        if j in self.lost_ctrl:
            return
        self.lost_ctrl[j] = {"uav": j, "step": self.k, "t_s": self.k * self.dt,
                             "reason": why,
                             "wall_s_after_ready": round(time.monotonic() - self.wall0, 3)}
        if self.k in self.batches:
            self._tick(j, self.k)

    # --- the run loop's calls -------------------------------------------------------
    def gather_states(self, extra: bool = True) -> PlantState:
        """The N states of step k (waits for them; see the module docstring).

        ``extra``: the per-UAV extras the wire carries, for the telemetry: an aircraft
        plant's altitude ``alt_m`` (the state's z) and, from JSBSim, the attitude
        ``roll_rad``, ``pitch_rad``, ``yaw_rad`` (COSIM_STATE's, converted back to the
        project's frame: the same values as the in-process plant's extras).
        """
        k = self.k
        if k == 1:  # step 0 is done: the run loop is under way (for supervisors, tests)
            (self.net_dir / "running").write_text(f"{time.time():.6f}\n")
        for name in self.kills.pop(k, ()):
            self.children.kill(name)  # before batch k is relayed: a fault at a known step
        if self.net.clock == "realtime":
            deadline = self.t0 + (k + 0.5) * self.dt
        last_progress = time.monotonic()
        have = -1
        while True:
            d = self.states.get(k, {})
            if len(d) == self.n:
                break
            if len(d) != have:
                have, last_progress = len(d), time.monotonic()
            self._supervise()
            dead = [j for j in self.lost_plant if j not in d]
            if dead:
                info = self.lost_plant[dead[0]]
                raise SimulationError(f"plant of UAV {dead[0]} lost ({info['reason']}) "
                                      f"waiting for step {k}")
            if self.net.clock == "realtime":
                never = [j for j in range(self.n) if j not in d and j not in self.last_state]
                if time.time() >= deadline and not never:
                    d = self._fill(k, d, "recorder_filled")
                    break
                if not never or time.monotonic() - last_progress <= self.net.plant_lost_s:
                    self.pump(min(0.01, max(0.0, deadline - time.time())) if not never
                              else 0.01)
                    continue
            if time.monotonic() - last_progress > self.net.plant_lost_s:
                missing = [j for j in range(self.n) if j not in d]
                for j in missing:
                    self.lost_plant.setdefault(j, {"uav": j, "step": k, "t_s": k * self.dt,
                                                   "reason": "no state"})
                raise SimulationError(f"no state from the plants of UAVs {missing} for step {k} "
                                      f"within {self.net.plant_lost_s:g} s")
            self.pump(0.02)
        self._cur = d
        if self.net.clock == "lockstep" and k > self._relayed:
            # relay at once, so the controllers compute while the run loop evaluates its own
            # law (for the metrics) instead of after it
            self._forward(k, d)
        pos = np.array([d[j].pos_enu_m[:self.dim] for j in range(self.n)])
        vel = np.array([d[j].vel_enu_mps[:self.dim] for j in range(self.n)])
        ex = {}
        if extra:
            for name in self.wire_extras:
                ex[name] = np.array([WIRE_EXTRAS[name](d[j]) for j in range(self.n)])
        return PlantState(pos, vel, ex)

    def _fill(self, k: int, d: dict, counter: str = "states_filled") -> dict:
        d = dict(d)
        for j in range(self.n):
            if j not in d:
                self.stats[counter] += 1  # the last state, held, stamped k
                last = self.last_state[j]
                d[j] = replace(last, step=k, time_usec=k * self.period_us)
        return d

    def control(self, pos, vel, dt, want_H) -> StepInfo:
        info = self.local.step(pos, vel, dt, want_H=want_H)
        u = np.array(info.u_mps2, dtype=float)
        if not np.all(np.isfinite(u)):
            return info  # the run loop stops here (diverged), as in process
        k = self.k
        if self.net.clock == "lockstep":
            if k > self._relayed:
                self._forward(k, self._cur)
            self._gather_setpoints(k)
            got = self.sp.get(k, {})
        else:
            self.pump(0.0)
            self._supervise()
            got = {j: v for j, (s, v) in self.latest_sp.items()}
        for j in range(self.n):
            if j in self.lost_ctrl:
                u[j] = 0.0  # the plant's fallback
            elif j in got:
                u[j] = got[j]
        info.u_mps2 = u
        return info

    def _gather_setpoints(self, k: int) -> None:
        t_wait = time.monotonic()
        while True:
            got = self.sp.get(k, {})
            missing = [j for j in range(self.n) if j not in got and j not in self.lost_ctrl]
            if not missing:
                return
            self._supervise()
            if time.monotonic() - t_wait > self.net.ctrl_lost_s:
                for j in missing:
                    self._lose_controller(j, f"no set-point for {self.net.ctrl_lost_s:g} s")
                continue
            self.pump(0.02)

    def advance(self) -> None:
        self.k += 1

    # --- end ------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.children.stop()
        finally:
            if self._prev_sigterm is not None:
                signal.signal(signal.SIGTERM, self._prev_sigterm)
            self.link.close()
            self.link_relay_sock.close()
            if self.viewer is not None:
                self.viewer.close()
            if self._tmp is not None:
                self._tmp.cleanup()

    def reports(self) -> dict:
        out = {}
        for name in self.children.procs:
            p = self.net_dir / f"{name}.json"
            try:
                out[name] = json.loads(p.read_text())
            except (OSError, ValueError):
                out[name] = None
        return out

    def net_report(self) -> dict:
        """The UDP run's own summary (in summary.json under ``counters.net``)."""
        # this process's CPU since the children were ready: router + run loop (recorder)
        self.stats["loop_cpu_s"] = round(time.process_time() - self.cpu0, 4)
        t = time.monotonic()
        self.close()
        self.stats["stop_s"] = round(time.monotonic() - t, 3)
        reps = self.reports()
        plants = [reps.get(f"plant{i}") or {} for i in range(self.n)]
        ctrls = [reps.get(f"controller{i}") or {} for i in range(self.n)]
        links = [r.get("link", {}) for r in plants + ctrls] + [self.link.counters.as_dict()]
        totals = {}
        for c in links:
            for k, v in c.items():
                totals[k] = totals.get(k, 0) + v
        fallbacks = [{"uav": i, **ep} for i, r in enumerate(plants)
                     for ep in r.get("fallback_episodes") or []]
        return {
            "clock": self.net.clock,
            "ports": {"router": self.ports.base, "plants": self.ports.base + 1,
                      "controllers": self.ports.base + 1 + self.n, "host": self.net.host,
                      "plant_hosts": [self.ports.plant(i)[0] for i in range(self.n)],
                      "controller_hosts": [self.ports.controller(i)[0]
                                           for i in range(self.n)]},
            "signing": self.key_source,
            "processes": len(self.children.procs),
            "external": sorted(self.children.external_cmds),
            "exit_codes": dict(self.children.exited),
            "controllers_lost": sorted(self.lost_ctrl.values(), key=lambda r: r["uav"]),
            "plants_lost": sorted(self.lost_plant.values(), key=lambda r: r["uav"]),
            "plant_fallbacks": fallbacks,
            "router": {**self.stats, "link": self.link.counters.as_dict()},
            "telemetry_out": None if self.viewer is None else
            {"addr": self.net.telemetry_out, **self.viewer.stats},
            "link_totals": totals,
            "rx_dropped_total": sum(totals.get(k, 0) for k in _RX_DROPS),
            "per_process": {"plants": plants, "controllers": ctrls},
        }


class _ViewerOut:
    """The swarm as N MAVLink systems for third-party viewers (MAVProxy, QGroundControl,
    a plain ``mavutil`` connection): each UAV's HEARTBEAT (once per simulated second) and
    LOCAL_POSITION_NED + ATTITUDE (at the scenario's output rate), sent as system
    ``i + 1``, component 1, signed with the run's key (a viewer without the key can still
    read them), to one UDP address."""

    def __init__(self, addr, n: int, key, every: int, rate_hz: int):
        self.addr, self.every, self.rate = addr, every, rate_hz
        self.codecs = [Mavlink2Codec(sysid_for_uav(i), COMPID_PLANT, key) for i in range(n)]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.hb = encode_heartbeat("plant")
        self.stats = {"datagrams": 0, "errors": 0}

    def send(self, s: int, states: dict) -> None:
        if s % self.every:
            return
        for j, codec in enumerate(self.codecs):
            msgs = encode_viewer_messages(states[j])
            if s % self.rate == 0:
                msgs.insert(0, self.hb)
            try:
                self.sock.sendto(b"".join(codec.pack(m) for m in msgs), self.addr)
                self.stats["datagrams"] += 1
            except OSError:
                self.stats["errors"] += 1

    def close(self) -> None:
        self.sock.close()


#: A plant's frame older than this (signing time, 10 us units) is re-signed by the relay.
_RELAY_MAX_AGE_10US = 30 * 100_000


def _fresh(frame: bytes, oldest: int) -> bool:
    """True for an unsigned frame or one whose signing timestamp is at least ``oldest``."""
    if not frame[2] & 0x01:
        return True
    return int.from_bytes(frame[-12:-6], "little") >= oldest


_RX_DROPS = ("not_mavlink_bytes", "mavlink1", "truncated", "unsupported_flags", "unknown_msg",
             "bad_crc", "bad_signature", "replayed", "unsigned", "decode_error",
             "wrong_target", "stale", "duplicate", "rx_errors", "rx_kernel_drops")


class RemoteSwarmPlant:
    """The run loop's plant: the N plant processes (``state()`` gathers step n)."""

    def __init__(self, swarm: UdpSwarm):
        self.swarm = swarm
        self.n_agents, self.dim = swarm.n, swarm.dim

    def state(self, extra: bool = True) -> PlantState:
        return self.swarm.gather_states(extra)

    def step(self, accel_cmd_mps2) -> None:  # noqa: ARG002 - the plants step on their set-points
        self.swarm.advance()

    def counters(self) -> dict:
        """Per-UAV plant counts (lists of N) and the UDP run's report under ``net``."""
        net = self.swarm.net_report()
        plants = net["per_process"]["plants"]
        out: dict = {}
        for key in ("fallback_steps", "held_steps", "late_setpoints", "setpoints_applied"):
            out[key] = [int(p.get(key, 0)) for p in plants]
        merged: dict[str, list[int]] = {}
        for i, p in enumerate(plants):
            for k, v in (p.get("plant_counters") or {}).items():
                merged.setdefault(k, [0] * self.n_agents)[i] = int(np.sum(v))
        out.update(merged)
        out["net"] = net
        return out

    def close(self) -> None:
        self.swarm.close()


class RemoteController:
    """The run loop's controller: relays the states, returns the controllers' set-points."""

    def __init__(self, swarm: UdpSwarm):
        self.swarm = swarm
        self.roles = swarm.local.roles
        self.layers = swarm.local.layers

    def step(self, pos_m, vel_mps, dt_s, want_H: bool = True) -> StepInfo:
        return self.swarm.control(pos_m, vel_mps, dt_s, want_H)


def start_swarm(sc, opts, init, local_ctrl, plant_kind: str, controller: str, seed: int,
                dt: float, out: Path):
    """Start the 2N processes and the router; (plant, controller) for :func:`run_loop`."""
    net = NetOptions.merged(sc["net"], getattr(opts, "net", None))
    try:
        swarm = UdpSwarm(sc, opts, net, init, local_ctrl, plant_kind, controller, seed, dt, out)
    except KeyboardInterrupt:  # the children are already stopped (UdpSwarm cleans up)
        raise SimulationError("interrupted while starting the processes") from None
    return RemoteSwarmPlant(swarm), RemoteController(swarm)

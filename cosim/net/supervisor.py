"""Starting and watching the 2N processes of a UDP run: their command lines, the hosts
they bind, their readiness, and which of them are lost (exited or silent)."""
from __future__ import annotations

import os
import socket
import time

from cosim.errors import ScenarioError, SimulationError
from cosim.transport.keys import DEFAULT_KEY_ENV
from cosim.transport.messages import COMPID_CONTROLLER, COMPID_PLANT

from .children import Children, ForkServer
from .impair import format_impair_spec
from .options import parse_kills

__all__ = ["Supervisor", "bindable"]


class Supervisor:
    """The run's children (:class:`Children`), ``--kill`` faults, lost plants/controllers.

    ``lost_ctrl`` is the router's table (the router ticks those UAVs' plants).
    """

    def __init__(self, net, ports, n: int, dt: float, net_dir, router):
        self.net, self.ports, self.n, self.dt, self.router = net, ports, n, dt, router
        external = [x.strip() for x in (net.external or "").split(",") if x.strip()]
        uav_names = {f"{r}{i}" for r in ("plant", "controller") for i in range(n)}
        self.k_per_process = int(net.uavs_per_process)
        # process name -> (role, its UAVs): plant<i> / controller<i> (one UAV), else the hosts
        # planthost<g> / controllerhost<g> of up to K UAVs each (cosim.net.host); a UAV named
        # in --external is in no host (a board, a process started by hand)
        self.procs_of = self._processes({x for x in external if x in uav_names})
        bad = [x for x in external if x not in uav_names and x not in self.procs_of]
        if bad:
            raise ScenarioError(f"--external {','.join(bad)}: expected names like plant0 or "
                                f"controller12 (UAVs 0..{n - 1})"
                                + (", or a host of this run ("
                                   + ", ".join(x for x in self.procs_of if "host" in x) + ")"
                                   if self.k_per_process > 1 else ""))
        self.net_dir = net_dir
        self.children = Children(net_dir, external)
        #: the UAV nodes this run starts itself (plant3, controller5, ...; in hosts or alone)
        self.started = [f"{role}{i}" for name, (role, uavs) in self.procs_of.items()
                        if name not in self.children.external for i in uavs]
        hosted = {f"{role}{i}" for name, (role, uavs) in self.procs_of.items()
                  if len(uavs) > 1 or name != f"{role}{uavs[0]}" for i in uavs}
        self.in_host = hosted & set(self.started)   # stopped alone by --kill: no SIGKILL
        names = set(self.started) | {x for x in self.procs_of if x not in self.children.external}
        self.kills = parse_kills(net.kill, names, dt)
        self.lost_ctrl = router.lost_ctrl
        self.lost_plant: dict[int, dict] = {}
        self.hung: list[dict] = []   # lock step: live processes silent past the hang limit
        self._polled = 0.0  # when supervise last polled the children
        self._sockets_checked = 0.0  # when check_sockets last read the kernel's table
        self._local: dict[str, bool] = {}  # host -> an address of this machine
        self.wall0 = time.monotonic()

    def _processes(self, external_uavs: set[str]) -> dict[str, tuple[str, list[int]]]:
        """The run's processes in start order (plants, then controllers): with K = 1 one per
        UAV; else the UAVs of each role that share an address, K at a time in index order."""
        k = self.k_per_process
        out: dict[str, tuple[str, list[int]]] = {}
        for role, addr in (("plant", self.ports.plant), ("controller", self.ports.controller)):
            alone = [i for i in range(self.n) if f"{role}{i}" in external_uavs]
            todo = [i for i in range(self.n) if f"{role}{i}" not in external_uavs]
            groups: list[list[int]] = [[i] for i in alone]
            if k == 1:
                groups += [[i] for i in todo]
            else:
                by_host: dict[str, list[int]] = {}
                for i in todo:
                    by_host.setdefault(addr(i)[0], []).append(i)
                hosts = [u[c:c + k] for u in by_host.values() for c in range(0, len(u), k)]
                for g, uavs in enumerate(hosts):
                    out[f"{role}host{g}"] = (role, uavs)
            for uavs in sorted(groups):
                out[f"{role}{uavs[0]}"] = (role, uavs)
        return dict(sorted(out.items(), key=lambda kv: (kv[1][0] != "plant", kv[1][1][0])))

    def hosts(self) -> dict[str, list[int]]:
        """The process hosts of the run (name -> UAVs), for the summary."""
        return {name: uavs for name, (_, uavs) in self.procs_of.items()
                if name != f"{self.procs_of[name][0]}{uavs[0]}"}

    # --- start --------------------------------------------------------------------
    def spawn_all(self, opts, plant_kind, controller, seed, key_paths, scenario_file,
                  impair_table=None, check=lambda: None) -> None:
        """Start the 2N processes; ``key_paths``: UAV i's key file for plant i and controller
        i (None: signing off); ``impair_table``: the run's checked ``[net.impair]`` (with
        ``--impair``), given to each on its command line (None: the file's, which is none).
        The swarm secret stays here: COSIM_MAVLINK_KEY is not passed on. With ``[net].spawn``
        "fork" the children are forked by a fork server (:mod:`cosim.cli.forkserver`, a
        fresh interpreter that holds no key) once it has loaded the stack; ``check()`` is
        called while it loads (it may raise to end the wait)."""
        env = dict(os.environ)
        env.pop(DEFAULT_KEY_ENV, None)
        env.setdefault("JSBSIM_DEBUG", "0")
        net = self.net
        common = [scenario_file, "--seed", str(seed), "--resend-ms", str(net.resend_ms)]
        if opts.allow_violations:
            common.append("--allow-assumption-violations")
        if impair_table is not None:
            common.append(f"--impair={format_impair_spec(impair_table)}")
        if key_paths is None:
            common.append("--no-signing")
        router = f"{net.host}:{self.ports.base}"
        self.check_local_hosts()
        if net.spawn == "fork" and len(self.children.external) < 2 * self.n:
            argv = ["--scenario", scenario_file, "--plant", plant_kind, "--controller",
                    controller, "--seed", str(seed), "--tag", router]
            if opts.allow_violations:
                argv.append("--allow-assumption-violations")
            self.children.server = ForkServer(argv, env, self.net_dir / "forkserver.log")
            self.children.server.wait_ready(self.net.startup_s, check)

        def per_uav(uavs: list[int], values) -> str:
            return ",".join(str(values(i)) for i in uavs)

        def key(uavs: list[int]) -> list[str]:
            return [] if key_paths is None else ["--key-file", per_uav(uavs, key_paths.__getitem__)]

        nd = self.net_dir
        for name, (role, uavs) in self.procs_of.items():
            ids = per_uav(uavs, str)
            if role == "plant":
                argv = [
                    "plant", *common, *key(uavs), "--id", ids, "--plant", plant_kind,
                    "--bind", self.ports.plant(uavs[0])[0],
                    "--port", per_uav(uavs, lambda i: self.ports.plant(i)[1]),
                    "--router", router, "--clock", net.clock,
                    "--fallback-ms", str(self.plant_fallback_ms()), "--hold-ms", str(net.hold_ms),
                    "--summary-json", per_uav(uavs, lambda i: nd / f"plant{i}.json")]
            else:
                argv = [
                    "controller", *common, *key(uavs), "--id", ids, "--controller", controller,
                    "--bind", self.ports.controller(uavs[0])[0],
                    "--port", per_uav(uavs, lambda i: self.ports.controller(i)[1]),
                    "--plant-addr", per_uav(uavs, lambda i: "%s:%d" % self.ports.plant(i)),
                    "--router", router,
                    "--summary-json", per_uav(uavs, lambda i: nd / f"controller{i}.json"),
                    *(["--no-router-copy"] if net.clock == "lockstep" else [])]
            self.children.spawn(name, argv, env)

    def plant_fallback_ms(self) -> float:
        """A plant under the router falls back when the router's clock says so (its
        controller exited, its socket is gone, or it hung); by itself only after twice the
        hang limit (the router itself hung), so that no timer of its own decides a
        lock-stepped result."""
        return 2e3 * self.net.hang_s

    def check_local_hosts(self) -> None:
        """Every process started here must be able to bind its host on this machine."""
        ok: dict[str, bool] = {}
        for name in self.started:
            host = self._addr(name)[0]
            if host not in ok:
                ok[host] = bindable(host)
            if not ok[host]:
                raise ScenarioError(f"{name}: host {host} is not an address of this machine; "
                                    f"start it there and name it in --external")

    def wait_ready(self, check=lambda: None) -> None:
        """Until every plant and controller has been heard from (HEARTBEAT or state);
        ``check()`` at every turn (it may raise to end the wait)."""
        want = {(i + 1, c) for i in range(self.n) for c in (COMPID_PLANT, COMPID_CONTROLLER)}
        deadline = time.monotonic() + self.net.startup_s
        while not want <= self.router.seen:
            self.router.pump(0.05)
            check()
            for name, code in self.children.newly_exited():
                raise SimulationError(f"{name} exited with code {code} during start-up "
                                      f"(log: {self.net_dir / (name + '.log')})")
            if time.monotonic() > deadline:
                missing = sorted(want - self.router.seen)
                raise SimulationError(f"processes not ready after {self.net.startup_s:g} s: "
                                      f"(sysid, compid) {missing}")
        self.wall0 = time.monotonic()

    # --- during the run ---------------------------------------------------------------
    def inject_faults(self, k: int) -> None:
        """``--kill`` at step ``k``, before batch k is relayed: a fault at a known step. A
        process is SIGKILLed (and reaped); a UAV inside a host is stopped alone
        (:meth:`stop_in_host`)."""
        for name in self.kills.pop(k, ()):
            if name in self.in_host:
                self.stop_in_host(name, k)
            else:
                self.children.kill(name)

    def stop_in_host(self, name: str, k: int) -> None:
        """``--kill controller3@S`` when controller 3 lives in a host with other UAVs: it is
        lost from step ``k`` on (its plant falls back on the router's tick; a plant ends the
        run, as a killed process does), and the router's signed end of the run to its address
        ends its node alone: it writes its report and closes its socket, which is waited for
        (on this machine: ``/proc/net/udp``; up to the hang limit), the host's other UAVs
        go on."""
        role, i = ("controller", int(name[10:])) if name.startswith("controller") else \
            ("plant", int(name[5:]))
        host = next(h for h, (r, uavs) in self.procs_of.items() if r == role and i in uavs)
        why = f"stopped by --kill (its node in {host} ended, its socket closed)"
        if role == "controller":
            self.lose_controller(i, why, k)
        else:
            self.lost_plant.setdefault(i, {"uav": i, "step": k, "t_s": k * self.dt,
                                           "reason": why})
        addr = self._addr(name)
        t0 = time.monotonic()
        while True:
            self.router.send_end([addr], repeat=1)
            self.router.pump(0.02)
            bound = _bound_udp_ports(addr[0], [addr[1]]) if bindable(addr[0]) else None
            if not bound or time.monotonic() - t0 > self.net.hang_s:
                return

    def supervise(self, k: int) -> None:
        """Notice children that exited (polled at most every 50 ms: polling 26 processes
        costs ~40 us, and the loops that call this turn several times a step)."""
        now = time.monotonic()
        if now - self._polled < 0.05:
            return
        self._polled = now
        for name, code in self.children.newly_exited():
            role, uavs = self.procs_of[name]
            why = (f"process exited with code {code}" if name == f"{role}{uavs[0]}" else
                   f"its host {name} exited with code {code}")
            for j in uavs:
                if role == "controller":
                    self.lose_controller(j, why, k)
                else:
                    self.lost_plant.setdefault(j, {"uav": j, "step": k, "t_s": k * self.dt,
                                                   "reason": why})

    def check_sockets(self, names: list[str], waited_s: float, k: int) -> None:
        """Lock step: of the processes ``names`` the run is waiting for, mark those whose
        UDP socket is gone (not bound on this machine any more: an external process that
        exited) as lost. Looked at once a wait has lasted a second, then at most once a
        second (a read of ``/proc/net/udp``); processes on other machines are left to
        their exit or the hang limit. ``k``: the step waited for (a plant's loss is
        recorded in ``lost_plant`` and ends the run at the caller's next check)."""
        now = time.monotonic()
        if waited_s < 1.0 or now - self._sockets_checked < 1.0:
            return
        self._sockets_checked = now
        by_host: dict[str, list[tuple[str, int]]] = {}
        for name in names:
            host, port = self._addr(name)
            if host not in self._local:
                self._local[host] = bindable(host)
            if self._local[host]:
                by_host.setdefault(host, []).append((name, port))
        for host, items in by_host.items():
            bound = _bound_udp_ports(host, [p for _, p in items])
            if bound is None:  # no /proc/net/udp here: nothing to tell
                continue
            for name, port in items:
                if port in bound:
                    continue
                if name.startswith("controller"):
                    self.lose_controller(int(name[10:]), "socket gone", k)
                else:
                    j = int(name[5:])
                    self.lost_plant.setdefault(j, {"uav": j, "step": k, "t_s": k * self.dt,
                                                   "reason": "socket gone"})

    def _addr(self, name: str) -> tuple[str, int]:
        return (self.ports.controller(int(name[10:])) if name.startswith("controller")
                else self.ports.plant(int(name[5:])))

    def note_hung(self, names: list[str], k: int, waited_s: float) -> None:
        """Lock step: these live processes sent nothing for the hang limit (summary.json
        ``counters.net.hung``)."""
        for name in names:
            uav = int(name[10:]) if name.startswith("controller") else int(name[5:])
            self.hung.append({"name": name, "uav": uav, "step": k, "t_s": k * self.dt,
                              "waited_s": round(waited_s, 3)})

    def lose_controller(self, j: int, why: str, k: int) -> None:
        if j in self.lost_ctrl:
            return
        self.lost_ctrl[j] = {"uav": j, "step": k, "t_s": k * self.dt, "reason": why,
                             "wall_s_after_ready": round(time.monotonic() - self.wall0, 3)}
        if k in self.router.batches:
            self.router.tick(j, k)

    # --- end -----------------------------------------------------------------------
    def end(self) -> None:
        """Tell the external processes the run is over (they exit), stop and reap ours."""
        ext = sorted(self.children.external_cmds)
        addrs = [self._addr(f"{role}{i}") for x in ext
                 for role, uavs in [self.procs_of[x]] for i in uavs]
        try:
            if addrs:
                self.router.send_end(addrs)
        finally:
            self.children.stop()


def _bound_udp_ports(host: str, ports: list[int]) -> set[int] | None:
    """Which of ``ports`` have a UDP socket bound on ``host`` (or on any address) on this
    machine (Linux ``/proc/net/udp``); None where that table cannot be read."""
    try:
        lines = open("/proc/net/udp").read().splitlines()[1:]  # noqa: SIM115 - read at once
    except OSError:
        return None
    try:
        hexhost = "".join(f"{int(b):02X}" for b in reversed(host.split(".")))
    except ValueError:
        return None
    want = {f"{h}:{p:04X}": p for p in ports for h in (hexhost, "00000000")}
    return {want[f[1]] for f in (line.split() for line in lines) if len(f) > 1 and f[1] in want}


def bindable(host: str) -> bool:
    """Whether this machine can bind a UDP socket on ``host`` (an address of its own)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, 0))
        return True
    except OSError:
        return False

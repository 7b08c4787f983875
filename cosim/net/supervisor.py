"""Starting and watching the 2N processes of a UDP run: their command lines, the hosts
they bind, their readiness, and which of them are lost (exited or silent)."""
from __future__ import annotations

import os
import socket
import time

from cosim.errors import ScenarioError, SimulationError
from cosim.transport.keys import DEFAULT_KEY_ENV
from cosim.transport.messages import COMPID_CONTROLLER, COMPID_PLANT

from .children import Children
from .impair import format_impair_spec
from .options import parse_kills

__all__ = ["Supervisor"]


class Supervisor:
    """The run's children (:class:`Children`), ``--kill`` faults, lost plants/controllers.

    ``lost_ctrl`` is the router's table (the router ticks those UAVs' plants).
    """

    def __init__(self, net, ports, n: int, dt: float, net_dir, router):
        self.net, self.ports, self.n, self.dt, self.router = net, ports, n, dt, router
        external = [x.strip() for x in (net.external or "").split(",") if x.strip()]
        names = {f"{r}{i}" for r in ("plant", "controller") for i in range(n)}
        bad = [x for x in external if x not in names]
        if bad:
            raise ScenarioError(f"--external {','.join(bad)}: expected names like plant0 or "
                                f"controller12 (UAVs 0..{n - 1})")
        self.net_dir = net_dir
        self.children = Children(net_dir, external)
        self.kills = parse_kills(net.kill, names - set(external), dt)
        self.lost_ctrl = router.lost_ctrl
        self.lost_plant: dict[int, dict] = {}
        self._polled = 0.0  # when supervise last polled the children
        self.wall0 = time.monotonic()

    # --- start --------------------------------------------------------------------
    def spawn_all(self, opts, plant_kind, controller, seed, key_paths, scenario_file,
                  impair_table=None) -> None:
        """Start the 2N processes; ``key_paths``: UAV i's key file for plant i and controller
        i (None: signing off); ``impair_table``: the run's checked ``[net.impair]`` (with
        ``--impair``), given to each on its command line (None: the file's, which is none).
        The swarm secret stays here: COSIM_MAVLINK_KEY is not passed on."""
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

        def key(i: int) -> list[str]:
            return [] if key_paths is None else ["--key-file", str(key_paths[i])]

        for i in range(self.n):
            self.children.spawn(f"plant{i}", [
                "plant", *common, *key(i), "--id", str(i), "--plant", plant_kind,
                "--host", self.ports.plant(i)[0],
                "--port", str(self.ports.plant(i)[1]), "--router", router,
                "--clock", net.clock, "--fallback-ms", str(net.plant_fallback_ms),
                "--hold-ms", str(net.hold_ms),
                "--report", str(self.net_dir / f"plant{i}.json")], env)
        for i in range(self.n):
            host, port = self.ports.plant(i)
            self.children.spawn(f"controller{i}", [
                "controller", *common, *key(i), "--id", str(i), "--controller", controller,
                "--host", self.ports.controller(i)[0],
                "--port", str(self.ports.controller(i)[1]), "--plant-addr", f"{host}:{port}",
                "--router", router, "--report", str(self.net_dir / f"controller{i}.json")], env)

    def check_local_hosts(self) -> None:
        """Every process started here must be able to bind its host on this machine."""
        todo = [(f"plant{i}", self.ports.plant(i)[0]) for i in range(self.n)] + \
            [(f"controller{i}", self.ports.controller(i)[0]) for i in range(self.n)]
        ok: dict[str, bool] = {}
        for name, host in todo:
            if name in self.children.external:
                continue
            if host not in ok:
                ok[host] = _bindable(host)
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
        for name in self.kills.pop(k, ()):
            self.children.kill(name)  # before batch k is relayed: a fault at a known step

    def supervise(self, k: int) -> None:
        """Notice children that exited (polled at most every 50 ms: polling 26 processes
        costs ~40 us, and the loops that call this turn several times a step)."""
        now = time.monotonic()
        if now - self._polled < 0.05:
            return
        self._polled = now
        for name, code in self.children.newly_exited():
            why = f"process exited with code {code}"
            if name.startswith("controller"):
                self.lose_controller(int(name[10:]), why, k)
            else:
                j = int(name[5:])
                self.lost_plant.setdefault(j, {"uav": j, "step": k, "t_s": k * self.dt,
                                               "reason": why})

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
        addrs = [self.ports.plant(int(x[5:])) if x.startswith("plant")
                 else self.ports.controller(int(x[10:])) for x in ext]
        try:
            if addrs:
                self.router.send_end(addrs)
        finally:
            self.children.stop()


def _bindable(host: str) -> bool:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, 0))
        return True
    except OSError:
        return False

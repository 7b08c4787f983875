"""The fork server of a UDP run: the 2N processes forked from one that has loaded the stack.

``cosim run --transport udp`` used to start each plant and controller with
``python -m cosim``: 2N interpreters each importing numpy, numba, scipy, pymavlink
and the project, and loading numba's compiled kernels, ~0.5-1 s of CPU apiece
(13-20 s for 26 processes on 2 cores). The orchestrator
(:class:`cosim.net.children.ForkServer`) instead starts this one process::

    python -m cosim.cli.forkserver --scenario FILE --plant P --controller C --seed S \\
        --tag HOST:BASE_PORT

which imports all of it once, builds UAV 0's controller and plant and takes one step
(loading every kernel the children use, :func:`cosim.loop.compiled.warm_up`), and then
forks each child on request, which runs ``cosim plant ...`` / ``cosim controller ...``
(:func:`cosim.cli.main`) with the command line it would have had: the same code path,
the same arguments, so a child is still a command anyone can start alone (hardware in
the loop, ``--external``).

The server is a fresh interpreter (started with ``exec``), not a fork of the
orchestrator: it never holds the swarm secret nor any UAV's key (each child reads its
own key file, as before), and it has no thread of the orchestrator's. Each child:
starts a session of its own (a Ctrl-C reaches the orchestrator only), sends its output
to its log, takes the environment it is given, the default signal handlers (then its
own, :func:`cosim.net.common.sigterm_exits`), and as its process title its command line
(``ps`` and ``/proc/PID/cmdline`` show ``... -m cosim plant SCENARIO --id I ...``).
It exits by ``os._exit`` (no clean-up of the server's interpreter).

Protocol (JSON lines; requests on the server's stdin, answers on its stdout)::

    -> {"spawn": NAME, "argv": [...], "env": {...}, "log": PATH}
    <- {"ready": true}                    once, when loaded
    <- {"pid": PID, "name": NAME}         for each spawn
    <- {"exit": PID, "code": CODE}        when a child ends (CODE as subprocess: -SIG)

The server reaps its children. At the end of its stdin (the orchestrator closed it, or
died) it sends SIGTERM (and SIGCONT) to the children still running, SIGKILL after 5 s,
reaps them and exits; a child whose parent, the server, is gone exits by itself
(:class:`cosim.net.common.ParentWatch`).
"""
from __future__ import annotations

import argparse
import json
import os
import select
import signal
import sys
import time
import traceback

__all__ = ["main"]


def _warm(args) -> None:
    """Import what the children use and load their kernels (UAV 0's controller and plant
    take a step each), so that a forked child starts with all of it in memory."""
    import numpy as np

    import cosim.cli  # noqa: F401 - the children's entry point and every subcommand
    import cosim.cli.net  # noqa: F401
    import cosim.net.controller_proc  # noqa: F401
    import cosim.net.plant_proc  # noqa: F401
    from controllers.swarm import SwarmController, preset
    from cosim.config.initial import initial_state
    from cosim.config.scenario import load_scenario
    from cosim.loop.compiled import warm_up
    from cosim.net.plant_proc import one_uav
    from cosim.plants.registry import get_plant

    sc = load_scenario(args.scenario)
    dt = 1.0 / sc.sim.control_rate_hz
    init = initial_state(sc, args.seed, args.allow_assumption_violations)
    ctrl = SwarmController(preset(sc.flocking_config(), args.controller), init.pos_m,
                           init.vel_mps)
    warm_up(ctrl, init, dt, (0,))
    spec = get_plant(args.plant)
    warm_up(aircraft=spec.aircraft)
    plant = spec.make(sc, one_uav(init, 0), dt, args.seed, [0])
    try:
        plant.step(np.zeros((1, sc.dim)))
        plant.state()
    finally:
        plant.close()


def _child(req: dict, proto_fds: tuple[int, int]) -> None:
    """In the forked child: become the process ``req`` asks for, and never return."""
    code = 1
    try:
        os.setsid()
        for fd in proto_fds:
            os.close(fd)
        log = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(null)
        for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(s, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        argv = [str(a) for a in req["argv"]]
        try:   # before the environment changes: the title takes argv's and environ's room
            from setproctitle import setproctitle

            setproctitle(" ".join([sys.executable, "-m", "cosim", *argv]))
        except ImportError:  # the title is for ps and supervisors only
            pass
        os.environ.clear()
        os.environ.update(req["env"])
        from cosim.cli import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - printed to the child's log, exit 1
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code if isinstance(code, int) else 1)


class _Server:
    def __init__(self, out_fd: int, in_fd: int):
        self.out_fd, self.in_fd = out_fd, in_fd
        self.children: dict[int, str] = {}
        self._buf = b""

    def send(self, msg: dict) -> None:
        data = (json.dumps(msg) + "\n").encode()
        while data:
            data = data[os.write(self.out_fd, data):]

    def reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            if self.children.pop(pid, None) is not None:
                self.send({"exit": pid, "code": os.waitstatus_to_exitcode(status)})

    def spawn(self, req: dict) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(req, (self.out_fd, self.in_fd))
        self.children[pid] = req["spawn"]
        self.send({"pid": pid, "name": req["spawn"]})

    def serve(self) -> None:
        """Requests until the end of stdin; the children's exits as they come."""
        while True:
            ready, _, _ = select.select([self.in_fd], [], [], 0.02)
            self.reap()
            if not ready:
                continue
            chunk = os.read(self.in_fd, 1 << 16)
            if not chunk:
                return
            self._buf += chunk
            while b"\n" in self._buf:
                line, self._buf = self._buf.split(b"\n", 1)
                if line.strip():
                    self.spawn(json.loads(line))

    def stop(self, grace_s: float = 5.0) -> None:
        for pid in list(self.children):
            for sig in (signal.SIGTERM, signal.SIGCONT):
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        while self.children and time.monotonic() < deadline:
            self.reap()
            time.sleep(0.02)
        for pid in list(self.children):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        while self.children:
            try:
                pid, status = os.waitpid(-1, 0)
            except ChildProcessError:
                break
            self.children.pop(pid, None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.cli.forkserver",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--plant", required=True)
    ap.add_argument("--controller", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--allow-assumption-violations", action="store_true")
    ap.add_argument("--tag", help="HOST:PORT of the run's router (shows in ps; ignored)")
    args = ap.parse_args(argv)
    # the protocol keeps fds 0 and 1; anything printed goes to the log (stderr)
    out_fd = os.dup(1)
    os.dup2(2, 1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the orchestrator stops us (stdin)
    server = _Server(out_fd, 0)
    try:
        os.environ.setdefault("JSBSIM_DEBUG", "0")
        _warm(args)
        server.send({"ready": True})
        server.serve()
    except BrokenPipeError:  # the orchestrator is gone
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

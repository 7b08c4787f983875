"""The processes of a UDP run: spawn, poll, stop (SIGTERM, then SIGKILL), always reap.

They are started either each with ``python -m cosim ...`` (``spawn = "exec"``), or
forked by one fork server that has loaded the stack once (``spawn = "fork"``, the
default: :mod:`cosim.cli.forkserver`, :class:`ForkServer`); the same command line
either way, and the same handle (:class:`ForkedProcess` answers as ``subprocess.Popen``).
"""
from __future__ import annotations

import logging
import contextlib
import json
import os
import select
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

from cosim.errors import SimulationError

__all__ = ["Children", "ForkServer", "ForkedProcess"]

log = logging.getLogger(__name__)

#: the fork server's module (run with ``python -m``; it lives with the command line)
FORKSERVER_MODULE = "cosim.cli.forkserver"


class ForkServer:
    """The fork server (:mod:`cosim.cli.forkserver`) of one run, seen from the orchestrator.

    ``argv``: its options (the scenario, plant, law, seed it loads the kernels for);
    started in a session of its own with ``env`` (which holds no key), its output to
    ``log``. :meth:`wait_ready`, then :meth:`spawn` per child; :meth:`close` at the end.
    """

    def __init__(self, argv: list[str], env: dict, log: Path):
        self._log = open(log, "wb")  # noqa: SIM115 - closed in close()
        self.log_path = log
        with _signals_deferred():
            self.proc = subprocess.Popen(
                [sys.executable, "-m", FORKSERVER_MODULE, *argv], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=self._log, env=env, start_new_session=True)
        self._fd = self.proc.stdout.fileno()
        self._buf = b""
        self.ready = False
        self.exits: dict[int, int] = {}   # pid -> exit code (as subprocess: -SIG)
        self._pids: dict[str, int] = {}
        self.eof = False

    def pump(self, timeout_s: float = 0.0) -> None:
        """Read what the server has said within ``timeout_s``."""
        if self.eof:
            return
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return
        chunk = os.read(self._fd, 1 << 16)
        if not chunk:
            self.eof = True
            return
        self._buf += chunk
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            msg = json.loads(line)
            if "exit" in msg:
                self.exits[int(msg["exit"])] = int(msg["code"])
            elif "pid" in msg:
                self._pids[msg["name"]] = int(msg["pid"])
            elif msg.get("ready"):
                self.ready = True

    def _dead(self, what: str) -> SimulationError:
        return SimulationError(f"the fork server exited (code {self.proc.poll()}) {what} "
                               f"(log: {self.log_path})")

    def wait_ready(self, timeout_s: float, check=lambda: None) -> None:
        """Until the server has loaded the stack; ``check()`` at every turn."""
        deadline = time.monotonic() + timeout_s
        while not self.ready:
            self.pump(0.05)
            check()
            if self.eof or self.proc.poll() is not None:
                raise self._dead("while loading")
            if time.monotonic() > deadline:
                raise SimulationError(f"the fork server was not ready after {timeout_s:g} s "
                                      f"(log: {self.log_path})")

    def spawn(self, name: str, argv: list[str], env: dict, log: Path) -> ForkedProcess:
        req = {"spawn": name, "argv": argv, "env": env, "log": str(log)}
        self.proc.stdin.write((json.dumps(req) + "\n").encode())
        self.proc.stdin.flush()
        while name not in self._pids:
            self.pump(0.5)
            if self.eof:
                raise self._dead(f"starting {name}")
        return ForkedProcess(self, self._pids.pop(name))

    def close(self, grace_s: float = 10.0) -> None:
        """End the server (the end of its stdin); it stops any child still running."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        finally:
            self.proc.stdout.close()
            self._log.close()


class ForkedProcess:
    """A child of the fork server, with the part of ``subprocess.Popen`` that
    :class:`Children` uses (``pid``, ``poll``, ``wait``, ``send_signal``, ``kill``)."""

    def __init__(self, server: ForkServer, pid: int):
        self.server, self.pid = server, pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.pump(0.0)
            if self.pid in self.server.exits:
                self.returncode = self.server.exits[self.pid]
            elif self.server.eof and not _alive(self.pid):
                self.returncode = -1   # the server is gone; the child too, unreported
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
            left = 0.05 if deadline is None else max(0.0, min(0.05, deadline - time.monotonic()))
            if self.server.eof:
                time.sleep(left)
            else:
                self.server.pump(left)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:  # ended, its exit not yet read
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT/SIGTERM that arrive inside the block are delivered when it ends, to the
    handler in force (a Ctrl-C inside ``Popen`` would leave a started child that nobody
    stops)."""
    got = []
    try:
        prev = {s: signal.signal(s, lambda signum, frame: got.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: signals are not ours to handle
        yield
        return
    try:
        yield
    finally:
        for s, h in prev.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)
    if got:
        signal.raise_signal(got[0])


class Children:
    """Started processes (``sys.executable -m cosim ARGV``, each in its own session, output
    to ``LOG_DIR/NAME.log``); the ``external`` ones are not started: their command line is
    printed for whoever starts them (a board, another machine)."""

    def __init__(self, log_dir: Path, external=(), server: ForkServer | None = None):
        self.log_dir = log_dir
        self.external = set(external)
        self.external_cmds: dict[str, str] = {}
        self.procs: dict[str, subprocess.Popen | ForkedProcess] = {}
        self.exited: dict[str, int] = {}
        self.server = server   # None: each child is a fresh interpreter
        self._logs = []

    def spawn(self, name: str, argv: list[str], env: dict) -> None:
        if name in self.external:
            cmd = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "cosim", *argv])
            self.external_cmds[name] = cmd
            log.warning("cosim: udp: waiting for external %s; start it with:\n  %s", name, cmd)
            return
        if self.server is not None:
            with _signals_deferred():  # a child started is a child registered
                self.procs[name] = self.server.spawn(name, argv, env,
                                                     self.log_dir / f"{name}.log")
            return
        out = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        self._logs.append(out)
        with _signals_deferred():  # a child started is a child registered (stopped later)
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "cosim", *argv], stdin=subprocess.DEVNULL, stdout=out,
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
        """SIGTERM every child (they write their reports), SIGKILL those still running after
        ``grace_s``, and reap all. A Ctrl-C (or SIGTERM turned into one) while waiting skips
        the rest of the grace period: the children are killed at once, and still reaped."""
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                    p.send_signal(signal.SIGCONT)  # a stopped child (SIGSTOP) handles it too
                except ProcessLookupError:
                    pass
        try:
            deadline = time.monotonic() + grace_s
            for p in self.procs.values():
                try:
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.kill()
        except KeyboardInterrupt:
            for p in self.procs.values():
                if p.poll() is None:
                    p.kill()
        finally:
            self._reap()

    def _reap(self) -> None:
        for name, p in self.procs.items():
            while True:
                try:
                    code = p.wait()
                    break
                except KeyboardInterrupt:  # a further signal: the kill is under way
                    p.kill()
            self.exited.setdefault(name, code)
        for log in self._logs:
            log.close()
        self._logs = []
        if self.server is not None:
            self.server.close()
            self.server = None

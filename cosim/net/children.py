"""The processes of a UDP run: spawn, poll, stop (SIGTERM, then SIGKILL), always reap."""
from __future__ import annotations

import contextlib
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["Children"]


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
        with _signals_deferred():  # a child started is a child registered (stopped later)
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
        """SIGTERM every child (they write their reports), SIGKILL those still running after
        ``grace_s``, and reap all. A Ctrl-C (or SIGTERM turned into one) while waiting skips
        the rest of the grace period: the children are killed at once, and still reaped."""
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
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

"""The suite's own process hygiene: a pytest ended by SIGTERM (a CI job's time-out) still
runs the ``finally`` blocks that stop the swarms and sweeps its tests started
(tests/conftest.py, ``unwind_on_sigterm``). Without it the default SIGTERM ends Python at
once, and a sweep a test had started ran on for 48 minutes after its pytest was gone."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil

from .conftest import ROOT

WAIT_S = 120.0       # a bound on a failure, never on the order of events

INNER = '''
import os, signal, subprocess, sys, time


def test_long():
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(3600)"],
                         start_new_session=True)
    try:
        with open({tmp!r}, "w") as f:
            f.write(str(p.pid))
        os.replace({tmp!r}, {pidfile!r})
        time.sleep(3600)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
'''


def test_pytest_ended_by_sigterm_stops_what_its_test_started(tmp_path):
    pidfile = tmp_path / "child.pid"
    test = tmp_path / "inner" / "test_long.py"
    test.parent.mkdir()
    test.write_text(INNER.format(tmp=str(pidfile) + ".tmp", pidfile=str(pidfile)))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "tests.conftest",
                             "-p", "no:cacheprovider", str(test)], cwd=test.parent, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while not pidfile.exists():          # the test's child is running and recorded
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, "the inner test never started its child"
            time.sleep(0.05)
        child = psutil.Process(int(pidfile.read_text()))
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    try:
        assert "KeyboardInterrupt" in out, out     # pytest unwound instead of dying
        _, alive = psutil.wait_procs([child], timeout=WAIT_S)
        assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE], out
    finally:
        if child.is_running():
            child.kill()                           # a failed check leaves nothing either

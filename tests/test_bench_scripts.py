"""Every script under bench/ still starts: ``--help`` exits 0.

The benches are how the project's speed and study figures are made (docs/performance.md,
docs/results.md); a script that no longer imports (a name moved or made private) is a
figure nobody can make again. This runs each one's argument parser only.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from .conftest import ROOT

SCRIPTS = sorted((ROOT / "bench").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_a_bench_script_starts(script):
    done = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage" in done.stdout.lower()

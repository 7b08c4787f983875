"""A ``cosim run --transport udp`` whose orchestrator is killed by SIGKILL (the OOM
killer, a pre-emption) keeps every sample up to its last flush, and ``cosim recover``
makes them its outputs (outcome ``killed``). The kill comes once a seeded random number
of samples is on disk (the journal, flushed at every sample), never at a wall time: the
test waits on files; WAIT_S bounds a failure only."""
from __future__ import annotations

import json
import os
import random
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.net.common import free_base_port, processes_mentioning
from cosim.output.journal import START

from .test_net_faults import LONG_S, N, _start, scenario_50hz  # noqa: F401 - the fixture
from .test_recover import journal_samples, sigkill_once_flushed

WAIT_S = 300.0      # a bound on a failure, never on the order of events


def test_a_udp_run_killed_keeps_every_flushed_sample(scenario_50hz, tmp_path):  # noqa: F811
    out = tmp_path / "run"
    want = random.Random(os.getpid()).randint(2, 40)
    base = free_base_port(N)
    proc = _start(scenario_50hz, out, base, LONG_S, "--flush-s", "0")
    seen = sigkill_once_flushed(proc, out, want)
    # the plants and controllers exit by themselves (their orchestrator is gone)
    deadline = time.monotonic() + WAIT_S
    while processes_mentioning(f"127.0.0.1:{base}"):
        assert time.monotonic() < deadline, processes_mentioning(f"127.0.0.1:{base}")
        time.sleep(0.2)
    assert not (out / "summary.json").exists() and not (out / "telemetry.parquet").exists()
    on_disk = journal_samples(out)
    assert on_disk >= seen
    assert main(["recover", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "killed" and s["transport"] == "udp"
    # the sample counter: every output sample from t = 0, none missing, none doubled
    out_every = s["control_rate_hz"] // _output_rate(s)
    steps = pq.read_table(out / "swarm.parquet").column("step").to_numpy()
    assert np.array_equal(steps, np.arange(on_disk) * out_every)
    tel = pq.read_table(out / "telemetry.parquet", columns=["step", "agent", "x_m"])
    assert np.array_equal(tel.column("step").to_numpy(), np.repeat(steps, N))
    assert np.array_equal(tel.column("agent").to_numpy(), np.tile(np.arange(N), on_disk))
    assert np.all(np.isfinite(tel.column("x_m").to_numpy()))
    assert s["sim_time_s"] == pytest.approx(steps[-1] / s["control_rate_hz"])
    assert not list(out.glob("*.arrows")) and not (out / START).exists()


def _output_rate(s: dict) -> int:
    import tomllib

    return int(tomllib.loads(s["scenario_text"])["sim"]["output_rate_hz"])

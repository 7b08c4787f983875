"""Shared helpers: scenario files, edited copies of them, and cached runs."""
from __future__ import annotations

import re
import signal
from pathlib import Path

import pytest

import numpy as np

from cosim.loop.compiled import compile_bytecode
from cosim.plants.registry import PlantSpec, get_plant, register_plant, unregister_plant
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

#: Gamma_k as the paper scenarios first chose it, diag(0.1, 0.1, 1e5) (they ship 1/100 of it
#: now): the tests that show what a fast estimator does use it, as an override and as text
FIRST_GAMMA = [0.1, 0.1, 1.0e5]
FIRST_GAMMA_SET = f"estimator.gamma_diag={FIRST_GAMMA}"


def with_first_gamma(text: str) -> str:
    """A scenario's TOML text with its ``gamma_diag`` line set to :data:`FIRST_GAMMA`."""
    text, n = re.subn(r"(?m)^gamma_diag = .*$", f"gamma_diag = {FIRST_GAMMA}", text)
    assert n == 1, "gamma_diag not found exactly once"
    return text


def _terminated(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def unwind_on_sigterm() -> None:
    """SIGTERM to pytest unwinds it like Ctrl-C, so the ``finally`` blocks and fixture
    finalizers that stop the swarms and sweeps a test started still run (by default
    SIGTERM ends Python at once and leaves those processes running)."""
    signal.signal(signal.SIGTERM, _terminated)


def pytest_sessionstart(session):
    """The project's bytecode, once: the suite starts ~100 ``python -m cosim`` processes,
    which would each compile the project again under PYTHONDONTWRITEBYTECODE=1."""
    compile_bytecode()
    unwind_on_sigterm()


def edited(name: str, **keys) -> "object":
    """Scenario ``name`` with ``key = value`` lines replaced (value as TOML text)."""
    text = (SCENARIOS / name).read_text()
    for key, value in keys.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, f"{key} not found exactly once in {name}"
    return parse_scenario(text, f"{name} (edited)")


def run_scenario(sc, tmp: Path, **opts) -> dict:
    summary, code = execute(sc, RunOptions(out_dir=tmp, **opts))
    summary["exit_code"] = code
    return summary


def inproc_and_udp(sc, tmp: Path, **opts) -> tuple[dict, dict]:
    """``sc`` in process (into ``tmp/inproc``), then over UDP lock step on a free block of
    ports (``tmp/udp``), the same options; both must exit 0. Returns their summaries."""
    from cosim.net.common import free_base_port

    ref, code_ref = execute(sc, RunOptions(out_dir=tmp / "inproc", **opts))
    udp, code_udp = execute(sc, RunOptions(out_dir=tmp / "udp", transport="udp",
                                           net={"base_port": free_base_port(sc.n)}, **opts))
    assert code_ref == code_udp == 0, (ref.get("error"), udp.get("error"))
    return ref, udp


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """paper_13uav at its own step (500 Hz) and at half of it (1000 Hz), run once."""
    out = {}
    for rate in (500, 1000):
        sc = edited("paper_13uav.toml", control_rate_hz=rate) if rate != 500 else \
            load_scenario(SCENARIOS / "paper_13uav.toml")
        out[rate] = run_scenario(sc, tmp_path_factory.mktemp(f"paper{rate}"))
    return out


class RecordingPlant:
    """The ideal plant, keeping a copy of every command it is stepped with."""

    def __init__(self, plant):
        self.plant, self.applied = plant, []
        self.n_agents, self.dim = plant.n_agents, plant.dim

    def state(self, extra: bool = True):
        return self.plant.state(extra)

    def step(self, u):
        self.applied.append(np.array(u, copy=True))
        self.plant.step(u)

    def counters(self):
        return self.plant.counters()

    def close(self):
        self.plant.close()


@pytest.fixture
def recording_plant():
    """A plant "recording" (the ideal plant keeping every command it is stepped with,
    :class:`RecordingPlant`) registered for the test; yields the list of those made."""
    made = []

    def make(sc, init, dt_s, seed, uav_ids):
        made.append(RecordingPlant(get_plant("ideal").make(sc, init, dt_s, seed, uav_ids)))
        return made[-1]

    register_plant(PlantSpec("recording", "the ideal plant, recording its commands", make))
    yield made
    unregister_plant("recording")

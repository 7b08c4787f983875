"""The in-process set-point loss ([sim].setpoint_loss, cosim.loop.loss).

::

    state_n ──► controller ──► u_n ──► lost? ──► [delay line, D] ──► plant
                                        │ held while <= hold_steps old, then zero
                                        └─ counted per UAV: lost, held, fallback

* Against a hand-made loss pattern: which set-point the plant gets, held or zero, alone
  and in front of a delay line.
* A whole run replays the documented stream (SeedSequence(seed, spawn_key=(0x5E7105,)),
  rng.random(N) per period): the plant gets exactly what that stream says; the same seed
  gives the same run, another seed other losses; the losses do not depend on the plant.
* Gilbert-Elliott bursts: the loss rate and the mean burst length asked for.
* p = 0 is the lossless run to the bit; bad values are refused with one line, exit 2.
"""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.loop.delay import DelayedPlant
from cosim.loop.loss import SetpointLoss, hold_steps, loss_rng
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS, run_scenario

FLIGHT = SCENARIOS / "flight_13uav.toml"
SHORT = {"duration_s": 2.0, "record": False, "plant": "ideal"}


class FakePlant:
    """N agents in 1-D that only record the commands they are stepped with."""

    def __init__(self, n: int, dim: int = 1):
        self.n_agents, self.dim, self.applied = n, dim, []

    def state(self, extra: bool = True):
        return None

    def step(self, u):
        self.applied.append(np.array(u, copy=True))

    def counters(self):
        return {"inner": [7] * self.n_agents}

    def close(self):
        pass


def _scripted(plant, pattern, hold: int) -> SetpointLoss:
    """A SetpointLoss whose losses are ``pattern`` ((steps, N) bool) instead of the stream."""
    w = SetpointLoss(plant, 0.5, hold, seed=1)
    rows = iter(np.asarray(pattern, dtype=bool))
    w.lost_now = lambda: next(rows)
    return w


# UAV 0: lost at 0 (nothing delivered yet: zero), delivered at 1, lost 2-4 (held, at most
# 2 periods old: u_1 at 2 and 3; at 4 it is 3 old: zero), delivered 5, lost 6 (u_5 held).
# UAV 1: never lost.
PATTERN = [[1, 0], [0, 0], [1, 0], [1, 0], [1, 0], [0, 0], [1, 0]]
SENT = np.array([[10.0 * n + i + 1 for i in range(2)] for n in range(7)])[..., None]
U0 = [0.0, 11.0, 11.0, 11.0, 0.0, 51.0, 51.0]


def test_held_then_zero_by_hand():
    plant = FakePlant(2)
    w = _scripted(plant, PATTERN, hold=2)
    for u in SENT:
        w.step(u)
    got = np.stack(plant.applied)[..., 0]
    assert got[:, 0].tolist() == U0
    assert got[:, 1].tolist() == SENT[:, 1, 0].tolist()
    c = w.counters()
    assert c["setpoint_lost"] == [5, 0] and c["setpoint_held"] == [3, 0]
    assert c["setpoint_fallback"] == [2, 0] and c["inner"] == [7, 7]   # the plant's own too


def test_hold_zero_falls_back_at_once():
    plant = FakePlant(2)
    w = _scripted(plant, PATTERN, hold=0)
    for u in SENT:
        w.step(u)
    assert np.stack(plant.applied)[:, 0, 0].tolist() == [0.0, 11.0, 0.0, 0.0, 0.0, 51.0, 0.0]
    assert w.counters()["setpoint_fallback"] == [5, 0]


def test_loss_in_front_of_the_delay_line():
    """D = 2: the plant gets zero twice (the delay line), then the loss's decisions."""
    plant = FakePlant(2)
    w = _scripted(DelayedPlant(plant, 2), PATTERN, hold=2)
    for u in SENT:
        w.step(u)
    got = np.stack(plant.applied)[..., 0]
    assert got[:, 0].tolist() == [0.0, 0.0] + U0[:5]
    assert got[:, 1].tolist() == [0.0, 0.0] + SENT[:5, 1, 0].tolist()


def test_hold_steps_as_the_udp_plant():
    assert hold_steps(100.0, 0.02) == 5       # [net].hold_ms's default at 50 Hz
    assert hold_steps(99.0, 0.02) == 4
    assert hold_steps(10.0, 0.02) == 0
    assert hold_steps(60.0, 0.02) == 3        # 0.06 / 0.02 is 2.9999999999999996


@pytest.mark.parametrize("burst", [None, 3.0])
def test_rate_and_burst_length(burst):
    """20000 periods x 13 UAVs, seed 4: the rate is p; bursts are L long on average
    (Bernoulli: 1 / (1 - p))."""
    p, n, steps = 0.3, 13, 20000
    w = SetpointLoss(FakePlant(n), p, 5, seed=4, burst_periods=burst)
    lost = np.stack([w.lost_now() for _ in range(steps)])        # (steps, N)
    assert lost.mean() == pytest.approx(p, abs=0.01)
    runs = []
    for col in lost.T:
        edges = np.diff(np.r_[0, col.astype(int), 0])
        runs += (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).tolist()
    expect = 1.0 / (1.0 - p) if burst is None else burst
    assert np.mean(runs) == pytest.approx(expect, rel=0.05)


# ---- whole runs ---------------------------------------------------------------------


def _computed(run_dir, steps: int, n: int) -> np.ndarray:
    """The telemetry's computed set-points u_0 .. u_(steps-1), (steps, N, 2), as sent."""
    t = {k: np.asarray(v) for k, v in pq.read_table(run_dir / "telemetry.parquet")
         .to_pydict().items()}
    order = np.lexsort((t["agent"], t["step"]))
    u = np.stack([t["ux_mps2"][order], t["uy_mps2"][order]], axis=-1).reshape(-1, n, 2)
    return u[:steps].astype(np.float32).astype(np.float64)


def _expected(u: np.ndarray, p: float, seed: int, hold: int, delay: int) -> np.ndarray:
    """What the plant should get: the module docstring's rules, written out again."""
    rng = loss_rng(seed)
    steps, n, _ = u.shape
    out, last, when = np.zeros_like(u), np.zeros((n, 2)), np.full(n, -1)
    for k in range(steps):
        lost = rng.random(n) < p
        for i in range(n):
            if not lost[i]:
                out[k, i], last[i], when[i] = u[k, i], u[k, i], k
            elif when[i] >= 0 and k - when[i] <= hold:
                out[k, i] = last[i]
    return np.concatenate([np.zeros((delay, n, 2)), out])[:steps]


@pytest.mark.parametrize("delay", [0, 2])
def test_run_replays_the_seeded_stream(recording_plant, tmp_path, delay):
    sc = apply_overrides(load_scenario(FLIGHT), [
        "sim.setpoint_loss=0.3", "sim.setpoint_hold_ms=60", f"sim.delay_steps={delay}",
        "sim.output_rate_hz=50"])
    s = run_scenario(sc, tmp_path, duration_s=1.0, record=False, plant="recording", seed=3)
    assert s["exit_code"] == 0
    applied = np.stack(recording_plant[0].applied)            # (50, N, 2)
    u = _computed(tmp_path, 50, sc.n)
    assert np.array_equal(applied, _expected(u, 0.3, 3, hold=3, delay=delay))
    c = s["counters"]
    lost, held, fb = (np.array(c[k]) for k in ("setpoint_lost", "setpoint_held",
                                                 "setpoint_fallback"))
    assert lost.shape == (sc.n,) and np.array_equal(lost, held + fb)
    assert 0.2 < lost.sum() / (50 * sc.n) < 0.4 and held.sum() > fb.sum() > 0
    assert np.abs(u).max() > 0.1                               # real commands compared


def test_same_seed_same_run_other_seed_other_losses(tmp_path):
    sc = apply_overrides(load_scenario(FLIGHT), ["sim.setpoint_loss=0.2"])
    a = run_scenario(sc, tmp_path / "a", seed=5, **SHORT)
    b = run_scenario(sc, tmp_path / "b", seed=5, **SHORT)
    c = run_scenario(sc, tmp_path / "c", seed=6, **SHORT)
    assert a["final"] == b["final"] and a["counters"] == b["counters"]
    assert a["counters"]["setpoint_lost"] != c["counters"]["setpoint_lost"]
    # the stream is the seed's alone: the point mass (its own saturation counters) loses
    # the same set-points
    pm = run_scenario(sc, tmp_path / "pm", seed=5, **{**SHORT, "plant": "pointmass"})
    for k in ("setpoint_lost", "setpoint_held", "setpoint_fallback"):
        assert pm["counters"][k] == a["counters"][k], k


def test_zero_loss_is_the_lossless_run(tmp_path):
    sc = load_scenario(FLIGHT)
    plain = run_scenario(sc, tmp_path / "plain", **SHORT)
    zero = run_scenario(apply_overrides(sc, ["sim.setpoint_loss=0", "sim.setpoint_hold_ms=20"]),
                        tmp_path / "zero", **SHORT)
    assert zero["final"] == plain["final"] and zero["counters"] == plain["counters"] == {}
    ta = pq.read_table(tmp_path / "plain" / "telemetry.parquet").to_pydict()
    tb = pq.read_table(tmp_path / "zero" / "telemetry.parquet").to_pydict()
    assert ta == tb
    lossy = run_scenario(apply_overrides(sc, ["sim.setpoint_loss=0.1"]), tmp_path / "l", **SHORT)
    assert lossy["final"]["positions_m"] != plain["final"]["positions_m"]


def _refused(tmp_path, capsys, *args) -> str:
    out = tmp_path / "run"
    code = main(["run", str(FLIGHT), "--quiet", "--no-record", "--no-report",
                 "--out", str(out), *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert not out.exists()
    return err


@pytest.mark.parametrize("value", ["-0.1", "1", "1.5", "nan", "abc"])
def test_bad_loss_refused(tmp_path, capsys, value):
    assert "[sim].setpoint_loss" in _refused(tmp_path, capsys, "--setpoint-loss", value)


@pytest.mark.parametrize("setting, key", [
    ("sim.setpoint_hold_ms=0", "[sim].setpoint_hold_ms"),
    ("sim.setpoint_loss_burst_periods=0.5", "[sim].setpoint_loss_burst_periods"),
    # p = 0.8: a burst must be >= p / (1 - p) = 4 periods long on average
    ("sim.setpoint_loss_burst_periods=2.0", "[sim].setpoint_loss_burst_periods must be >= "),
])
def test_bad_loss_settings_refused(tmp_path, capsys, setting, key):
    err = _refused(tmp_path, capsys, "--setpoint-loss", "0.8", "--set", setting)
    assert key in err


def test_loss_over_udp_refused(tmp_path, capsys):
    err = _refused(tmp_path, capsys, "--transport", "udp", "--setpoint-loss", "0.1")
    assert "[sim].setpoint_loss" in err and "in-process only" in err

"""Bounded memory: a run's telemetry buffer holds a window of samples, not the run.

With a journal (cosim.output.journal) the buffer drops the samples the journal has
written and no follower reads any more, and telemetry.parquet and swarm.parquet are made
from the journal's streams a row group at a time (cosim.output.telemetry). What a user
reads must not change: the files are those the buffer would have written holding every
sample, to the bit."""
from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

import cosim.output.telemetry as telemetry
from cosim.config.scenario import load_scenario
from cosim.measure import swarm_metrics
from cosim.output.journal import Journal
from cosim.output.telemetry import TelemetryBuffer, _SeriesPass

from .conftest import SCENARIOS, run_scenario

N, DIM = 5, 2


class _Lagging:
    """A follower that reads its samples ``lag`` behind the newest, and notes how many
    samples the buffer holds after each one."""

    def __init__(self, lag: int):
        self.lag, self.held = lag, []

    def added(self, tel):
        self.held.append(len(tel.pos))
        self.n = len(tel)

    def keep_from(self) -> int:
        return max(0, self.n - self.lag)


def _same(a, b) -> bool:
    """Two tables equal to the bit (NaN too), schema and metadata included."""
    return a.schema.equals(b.schema, check_metadata=True) and a.num_rows == b.num_rows and all(
        a.column(c).to_numpy().tobytes() == b.column(c).to_numpy().tobytes()
        for c in a.column_names)


def _series(pos_m, vel_mps):
    return swarm_metrics.series(pos_m, vel_mps, malicious=0, R_m=30.0,
                                collision_distance_m=1.0)


def _fill(tel, samples: int, seed: int = 3, nan_at: int | None = None) -> None:
    rng = np.random.default_rng(seed)
    for k in range(samples):
        alt = 100.0 + rng.normal(0, 1, N)
        if k == nan_at:
            alt[2] = np.nan
        tel.add(10 * k, 0.1 * k, rng.normal(0, 10, (N, DIM)), rng.normal(20, 1, (N, DIM)),
                rng.normal(0, 1, (N, DIM)), {"alt_m": alt}, {"H": float(k), "x": rng.normal()})


@pytest.mark.parametrize("nan_at", [None, 37])
def test_the_buffer_holds_a_window_and_writes_the_same_files(tmp_path, nan_at):
    whole = TelemetryBuffer(N, DIM, np.array([1, 2, 2, 3, 3]))
    _fill(whole, 200, nan_at=nan_at)
    (tmp_path / "whole").mkdir()
    whole.write(tmp_path / "whole", "r", series=_series)

    (tmp_path / "win").mkdir()
    tel = TelemetryBuffer(N, DIM, np.array([1, 2, 2, 3, 3]))
    tel.journal = Journal(tmp_path / "win", {"n_agents": N, "run_id": "r"}, flush_s=0.0)
    lagging = _Lagging(4)
    tel.followers = [lagging]
    _fill(tel, 200, nan_at=nan_at)
    # at most DROP_EVERY samples held besides the 4 the follower still reads and the last
    assert len(tel) == 200 and max(lagging.held) <= 5 + telemetry.DROP_EVERY
    assert tel.base >= 200 - 5 - telemetry.DROP_EVERY
    dev = tel.altitude_deviation_m()
    assert (np.isnan(dev) if nan_at is not None else dev == whole.altitude_deviation_m())
    tel.write(tmp_path / "win", "r", series=_series)
    for name in ("telemetry.parquet", "swarm.parquet"):
        a, b = (pq.read_table(tmp_path / d / name) for d in ("whole", "win"))
        assert a.num_rows == 200 * (N if name.startswith("t") else 1)
        assert _same(a, b), name
    assert set(swarm_metrics.SERIES) <= set(pq.read_table(tmp_path / "win" /
                                                          "swarm.parquet").column_names)
    with pytest.raises(IndexError):      # a dropped sample is not there to be read
        tel.arrays(0, 10)


def test_truncating_after_a_drop_keeps_the_dropped_samples_in_the_files(tmp_path):
    """An interruption half-way through a sample: the files end at the last whole one,
    also when the journal has written a sample the buffer then cuts."""
    tel = TelemetryBuffer(N, DIM, np.arange(N) % 3 + 1)
    tel.journal = Journal(tmp_path, {"n_agents": N, "run_id": "r"}, flush_s=0.0)
    _fill(tel, 100)
    assert tel.base > 0 and tel.journal.done == 100
    tel.truncate(99)
    assert len(tel) == 99
    tel.write(tmp_path, "r")
    steps = pq.read_table(tmp_path / "swarm.parquet").column("step").to_numpy()
    assert np.array_equal(steps, 10 * np.arange(99))


@pytest.mark.parametrize("samples", [1, 2, 6, 7, 9])
def test_the_series_in_chunks_are_those_of_the_whole_run(monkeypatch, samples):
    """Computed a chunk of samples at a time (3 here; a last chunk of one joined by the
    sample before it), the per-sample series are those of one call on every sample."""
    import pyarrow as pa

    rng = np.random.default_rng(5)
    pos, vel = rng.normal(0, 15, (samples, N, DIM)), rng.normal(20, 2, (samples, N, DIM))
    monkeypatch.setattr(telemetry, "SERIES_CHUNK_ELEMENTS", 3 * N * N)
    sp = _SeriesPass(_series, N, DIM)
    assert sp.chunk == 3
    for lo in range(0, samples, 2):      # batches of 2 samples, across the chunks
        cols = {f"{p}{ax}_{u}": a[lo:lo + 2, :, k].reshape(-1)
                for p, u, a in (("", "m", pos), ("v", "mps", vel)) for k, ax in enumerate("xy")}
        sp.add(pa.RecordBatch.from_pydict(cols))
    got, want = sp.columns(), _series(pos, vel)
    for k in swarm_metrics.SERIES:
        assert np.array_equal(got[k], want[k], equal_nan=True), k


def test_a_run_that_drops_every_sample_writes_what_the_whole_buffer_would(tmp_path,
                                                                         monkeypatch):
    """paper_13uav flushed at every sample (the buffer holds the recording's trail window
    only) against the same run whose buffer keeps every sample and writes the files from
    memory, as before the journal: the same telemetry.parquet, swarm.parquet and summary."""
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    new = run_scenario(sc, tmp_path / "window", duration_s=6.0, flush_s=0.0, record=False,
                       run_id="same")
    real_write = TelemetryBuffer.write

    def from_memory(self, run_dir, run_id=None, series=None):
        self.journal = None
        return real_write(self, run_dir, run_id, series)

    monkeypatch.setattr(TelemetryBuffer, "_drop_consumed", lambda self: None)
    monkeypatch.setattr(TelemetryBuffer, "write", from_memory)
    old = run_scenario(sc, tmp_path / "whole", duration_s=6.0, flush_s=0.0, record=False,
                       run_id="same")
    for name in ("telemetry.parquet", "swarm.parquet"):
        a, b = (pq.read_table(tmp_path / d / name) for d in ("whole", "window"))
        assert a.num_rows > 0 and _same(a, b), name
    skip = {"wall_time_s", "real_time_factor"}
    assert {k: v for k, v in old.items() if k not in skip} == \
        {k: v for k, v in new.items() if k not in skip}
    s = json.loads((tmp_path / "window" / "summary.json").read_text())
    assert s["swarm_metrics"] is not None and s["swarm_metrics"]["order_final"] is not None


def test_a_large_run_with_its_recording_holds_a_bounded_window(tmp_path, monkeypatch):
    """310 UAVs for 120 s at 10 Hz (1201 samples, 372310 rows) with the recording on and no
    flush by wall time (flush_s 1e9): the journal and the recording take a batch whenever
    BATCH_ROWS rows wait, so the buffer never holds more than such a batch, the
    recording's trail window and DROP_EVERY samples; the files hold every sample."""
    from cosim.config.generate import generate
    from cosim.config.scenario import parse_scenario
    from cosim.output.journal import BATCH_ROWS
    from cosim.output.recording import TRAIL_S

    n = 310
    text = generate(n, layout="lattice", seed=1,
                    base_scenario_path=SCENARIOS / "flight_13uav.toml")
    sc = parse_scenario(text.replace('plant = "pointmass"', 'plant = "ideal"'), "generated")
    held = []
    real_drop = TelemetryBuffer._drop_consumed

    def noting(self):
        held.append(len(self.t))
        real_drop(self)
    monkeypatch.setattr(TelemetryBuffer, "_drop_consumed", noting)
    s = run_scenario(sc, tmp_path, duration_s=120.0, flush_s=1e9, record=True)
    assert s["exit_code"] == 0 and s["sim_time_s"] == pytest.approx(120.0)
    bound = BATCH_ROWS // n + round(TRAIL_S * 10) + telemetry.DROP_EVERY + 1
    assert held and max(held) <= bound < 1201
    steps = pq.read_table(tmp_path / "swarm.parquet").column("step").to_numpy()
    assert np.array_equal(steps, 5 * np.arange(1201))        # 50 Hz control, 10 Hz output
    assert (tmp_path / "recording.rrd").is_file()

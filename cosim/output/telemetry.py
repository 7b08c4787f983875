"""Telemetry: every agent's state and control at the output rate, as Parquet.

Two files in the run directory, both readable by ``pandas.read_parquet`` or
``pyarrow.parquet.read_table``:

* ``telemetry.parquet``: one row per (sample, agent), columns ``step``,
  ``t_s``, ``agent``, ``layer`` (1 malicious, 2, 3), ``x_m``, ``y_m`` (``z_m``),
  ``vx_mps``, ``vy_mps`` (``vz_mps``), ``ux_mps2``, ``uy_mps2`` (``uz_mps2``),
  plus any per-agent extras of the plant (``airspeed_mps``, ``bank_rad``...).
* ``swarm.parquet``: one row per sample: ``step``, ``t_s``, ``H``,
  ``k_hat_v``, ``k_hat_a``, ``k_hat_r``, ``velocity_spread_mps``,
  ``containment_error_m``, ``malicious_accel_mps2``, ``max_control_mps2``,
  ``min_separation_m``, ``malicious_n_neighbours`` (the first malicious agent's estimate,
  H and containment error; with several malicious agents also every one's, as
  ``H.<id>``, ``k_hat_v.<id>``, ``k_hat_a.<id>``, ``k_hat_r.<id>``,
  ``containment_error_m.<id>``), and over the normal agents the
  swarm metrics ``order``, ``safety``, ``union``, ``lambda2_norm``
  (cosim.measure.swarm_metrics.series; left out above 300 UAVs, whose Laplacian spectra
  would cost O(N^3) per sample).

Memory: a run's :class:`TelemetryBuffer` has a journal (cosim.output.journal) and holds
only the samples the journal has not written yet or a follower still reads (the
recording's trail window); the files are made at the end from the journal's Arrow IPC
streams, a record batch at a time (:func:`write_streamed`), so neither grows with the
run's duration. They are the files the buffer would write holding every sample, to the
bit (tests/test_bounded_memory.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["TelemetryBuffer", "write_streamed", "write_tables"]

AXES = ("x", "y", "z")


#: the buffer looks for samples to drop when it holds this many more than after its last
#: look (so it holds at most this many besides those its journal and followers need)
DROP_EVERY = 64


class TelemetryBuffer:
    """The samples of a run as they come, in lists of arrays: all of them, or with a
    journal (:class:`cosim.output.journal.Journal`) a bounded window.

    Sample numbers are absolute (0 the run's first sample): ``len(buf)`` is the number
    of samples added; :meth:`arrays` and :meth:`columns` take absolute ranges. With a
    journal, the samples that the journal has written and that no follower needs any
    more (a follower's ``keep_from()``: the first sample it still reads; one without it
    reads the last sample only) are dropped as the run goes, from ``base`` on the buffer
    holds the rest: so a run's memory does not grow with its duration. :meth:`write` then
    makes the Parquet files from the journal's streams, a row group at a time.
    """

    def __init__(self, n_agents: int, dim: int, roles: np.ndarray):
        self.n, self.dim = n_agents, dim
        self.roles = np.asarray(roles, dtype=np.int8)
        self.base = 0            # the absolute number of the first sample held
        self.steps: list[int] = []
        self.t: list[float] = []
        self.pos: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.u: list[np.ndarray] = []
        self.extra: dict[str, list[np.ndarray]] = {}
        self.swarm: dict[str, list[float]] = {}
        #: the run's journal (cosim.output.journal.Journal): told of every sample added
        self.journal = None
        #: likewise, after the journal (``added(self)``): the run's recording as it goes
        #: (cosim.output.live.LiveRecording), a MAVLink viewer (cosim.net.viewer.ViewerOut)
        self.followers: list = []
        self._check_at = DROP_EVERY   # held samples at which to look for some to drop
        self._alt0 = None        # (N,) the first sample's alt_m, m
        self._alt_dropped = None  # max |alt_m - alt0| over the samples dropped, m

    def add(self, step: int, t_s: float, pos, vel, u, extra: dict, swarm: dict) -> None:
        self.steps.append(step)
        self.t.append(t_s)
        self.pos.append(np.array(pos, dtype=float))
        self.vel.append(np.array(vel, dtype=float))
        self.u.append(np.array(u, dtype=float))
        for k, v in extra.items():
            self.extra.setdefault(k, []).append(np.asarray(v, dtype=float))
        for k, v in swarm.items():
            self.swarm.setdefault(k, []).append(float(v))
        if self.journal is not None:
            self.journal.added(self)
        for f in self.followers:
            f.added(self)
        if self.journal is not None and len(self.t) >= self._check_at:
            self._drop_consumed()
            self._check_at = len(self.t) + DROP_EVERY

    def _drop_consumed(self) -> None:
        """Drop the samples the journal has written and no follower reads any more
        (the last sample is always kept)."""
        keep = min(self.journal.done, len(self) - 1)
        for f in self.followers:
            keep_from = getattr(f, "keep_from", None)
            if keep_from is not None:
                keep = min(keep, keep_from())
        k = keep - self.base
        if k <= 0:
            return
        if "alt_m" in self.extra:
            self._fold_altitude(k)
        for lst in (self.steps, self.t, self.pos, self.vel, self.u, *self.extra.values(),
                    *self.swarm.values()):
            del lst[:k]
        self.base = keep

    def _fold_altitude(self, k: int) -> None:
        """Keep max |alt_m - alt_m of sample 0| of the ``k`` samples about to be dropped."""
        alt = np.array(self.extra["alt_m"][:k])
        if self.base == 0:
            self._alt0 = alt[0]
        dev = float(np.abs(alt - self._alt0).max())
        self._alt_dropped = dev if self._alt_dropped is None else float(
            np.max([self._alt_dropped, dev]))   # NaN stays NaN (as numpy's max)

    def altitude_deviation_m(self) -> float | None:
        """Largest |alt_m - alt_m at sample 0| over every sample added and UAV, m
        (:func:`cosim.measure.metrics.altitude_deviation` of the whole run, also of the
        samples dropped); None without ``alt_m``."""
        alt = self.extra.get("alt_m")
        if not alt:
            return self._alt_dropped
        from cosim.measure.metrics import altitude_deviation

        if self.base == 0:
            return altitude_deviation(np.array(alt))
        held = float(np.abs(np.array(alt) - self._alt0).max())
        return float(np.max([self._alt_dropped, held]))

    def truncate(self, n_samples: int) -> None:
        """Keep the first ``n_samples`` samples only (absolute; never fewer than those
        dropped). An interruption inside :meth:`add` (a KeyboardInterrupt between two of
        its appends) leaves the lists of different lengths; the run loop cuts them back to
        the last sample added whole."""
        k = max(0, n_samples - self.base)
        for lst in (self.steps, self.t, self.pos, self.vel, self.u, *self.extra.values(),
                    *self.swarm.values()):
            del lst[k:]
        for columns in (self.extra, self.swarm):   # a name first met in a sample cut off
            for name in [name for name, v in columns.items() if not v and self.base == 0]:
                del columns[name]

    def __len__(self) -> int:
        return self.base + len(self.t)

    def _slice(self, lo: int, hi: int | None) -> slice:
        if lo < self.base:
            raise IndexError(f"samples from {lo} on asked for; the buffer holds them from "
                             f"{self.base} on (the others are in the journal)")
        return slice(lo - self.base, None if hi is None else hi - self.base)

    def arrays(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Stacked arrays of samples ``lo:hi`` (absolute; default all): t_s (S,),
        pos_m/vel_mps/u_mps2 (S, N, m), extras (S, N, ...), ``swarm.<name>`` (S,)."""
        sl = self._slice(lo, hi)
        out = {"step": np.array(self.steps[sl], dtype=np.int64), "t_s": np.array(self.t[sl])}
        pos = self.pos[sl]
        out["pos_m"] = np.array(pos).reshape((0 if not pos else -1, self.n, self.dim))
        out["vel_mps"] = np.array(self.vel[sl]).reshape(out["pos_m"].shape)
        out["u_mps2"] = np.array(self.u[sl]).reshape(out["pos_m"].shape)
        for k, v in self.extra.items():
            out[k] = np.array(v[sl])
        for k, v in self.swarm.items():
            out["swarm." + k] = np.array(v[sl])
        return out

    def columns(self, lo: int = 0, hi: int | None = None) -> tuple[dict, dict]:
        """(telemetry.parquet's columns, swarm.parquet's but the whole-run series) of
        samples ``lo:hi`` (absolute), as arrays."""
        hi = len(self) if hi is None else hi
        sl = self._slice(lo, hi)
        S, N = hi - lo, self.n
        step = np.array(self.steps[sl], dtype=np.int64)
        t = np.array(self.t[sl], dtype=float)
        cols = {
            "step": np.repeat(step, N),
            "t_s": np.repeat(t, N),
            "agent": np.tile(np.arange(N, dtype=np.int16), S),
            "layer": np.tile(self.roles, S),
        }
        for key, pre, unit in (("pos", "", "m"), ("vel", "v", "mps"), ("u", "u", "mps2")):
            v = np.array(getattr(self, key)[sl]).reshape(S, N, self.dim)
            for k, ax in enumerate(AXES[: self.dim]):
                cols[f"{pre}{ax}_{unit}"] = v[:, :, k].reshape(-1)
        for k, values in self.extra.items():
            v = np.array(values[sl])
            if v.ndim == 2:
                cols[k] = v.reshape(-1)
        swarm = {"step": step, "t_s": t}
        swarm.update({k: np.array(v[sl], dtype=float) for k, v in self.swarm.items()})
        return cols, swarm

    def write(self, run_dir: Path, run_id: str | None = None, series=None) -> list[Path]:
        """Write telemetry.parquet and swarm.parquet; returns the paths written.

        ``run_id`` is stored in both files' schema metadata (key ``run_id``), so a
        reader can tell that they belong to the run of summary.json. ``series``: None, or
        ``series(pos_m, vel_mps) -> {name: (S,) array}`` for (S, N, m) samples, the
        per-sample columns added to swarm.parquet (cosim.measure.swarm_metrics.series).
        With a journal that holds samples, the files are made from its streams (the
        journal is flushed first and closed, its files kept: :meth:`Journal.close`);
        else from the buffer, which then holds every sample.
        """
        paths = [Path(run_dir) / "telemetry.parquet", Path(run_dir) / "swarm.parquet"]
        n = len(self)
        if self.journal is not None and n > 0:
            self.journal.flush(self)
            self.journal.close(remove=False)
            tel_batches, swarm = self.journal.read(n, self.n)
        else:
            cols, sw = self.columns()
            import pyarrow as pa

            tel_batches = [pa.RecordBatch.from_pydict(cols)]
            swarm = pa.table(sw)
        write_streamed(paths, tel_batches, swarm, self.n, self.dim, run_id, series)
        return paths


#: a telemetry.parquet of at most this many rows is one row group (as pyarrow's
#: write_table makes it); a larger one is written in row groups of STREAM_ROW_GROUP_ROWS
ROW_GROUP_ROWS = 1024 * 1024
STREAM_ROW_GROUP_ROWS = 1 << 17
#: the per-sample swarm series are computed over chunks of samples of at most this many
#: (sample, agent, agent) elements (a whole short run at once, as it always was)
SERIES_CHUNK_ELEMENTS = 1 << 23


def _series_chunk(n_agents: int) -> int:
    """Samples per chunk of the swarm series (at least 2: a single sample can round
    differently from the same sample among others in numpy's einsum)."""
    return max(2, SERIES_CHUNK_ELEMENTS // max(1, n_agents * n_agents))


class _SeriesPass:
    """The per-sample swarm series over the telemetry's rows as they are read, chunk by
    chunk of :func:`_series_chunk` samples (the last chunk of one sample joined by the
    sample before it)."""

    def __init__(self, series, n_agents: int, dim: int):
        self.series, self.n, self.dim = series, n_agents, dim
        self.chunk = _series_chunk(n_agents)
        self.pending: list = []      # (pos, vel) (k, N, m) arrays not computed yet
        self.held = 0
        self.prev = None             # the last sample computed: (pos, vel) (1, N, m)
        self.out: dict[str, list] = {}

    def add(self, batch) -> None:
        if self.series is None:
            return
        S = batch.num_rows // self.n
        names = [("", "m"), ("v", "mps")]
        pos, vel = (np.stack([batch.column(f"{p}{ax}_{u}").to_numpy().reshape(S, self.n)
                              for ax in AXES[: self.dim]], axis=-1) for p, u in names)
        self.pending.append((pos, vel))
        self.held += S
        while self.held >= self.chunk + 1:    # one left over: never a last chunk of one
            self._compute(self.chunk)

    def _compute(self, k: int) -> None:
        pos = np.concatenate([p for p, _ in self.pending])
        vel = np.concatenate([v for _, v in self.pending])
        lead = 0
        if k == 1 and self.prev is not None:
            pos, vel, lead = np.concatenate([self.prev[0], pos]), np.concatenate(
                [self.prev[1], vel]), 1
        got = self.series(pos[: lead + k], vel[: lead + k])
        for name, v in got.items():
            self.out.setdefault(name, []).append(np.asarray(v, dtype=float)[lead:])
        self.prev = (pos[lead + k - 1: lead + k], vel[lead + k - 1: lead + k])
        self.pending = [(pos[lead + k:], vel[lead + k:])]
        self.held -= k

    def columns(self) -> dict:
        if self.series is None:
            return {}
        if self.held:
            self._compute(self.held)
        return {k: np.concatenate(v) for k, v in self.out.items()}


def write_streamed(paths, tel_batches, swarm, n_agents: int, dim: int, run_id: str | None,
                   series=None) -> None:
    """telemetry.parquet (``paths[0]``) from its record batches (an iterable: read one at
    a time, written in row groups of :data:`ROW_GROUP_ROWS`, as one ``write_table`` would
    make them) and swarm.parquet (``paths[1]``) from the swarm table (a pyarrow Table) plus
    the ``series`` columns (see :meth:`TelemetryBuffer.write`), with the run's id in the
    schema metadata. Each file is written under a temporary name, then renamed."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = None if run_id is None else {"run_id": run_id}
    tmp = [p.with_name(p.name + ".part") for p in paths]
    sp = _SeriesPass(series, n_agents, dim)
    group = ROW_GROUP_ROWS if swarm.num_rows * n_agents <= ROW_GROUP_ROWS else \
        STREAM_ROW_GROUP_ROWS
    writer, held, rows, wrote = None, [], 0, False
    try:
        for batch in tel_batches:
            sp.add(batch)
            if writer is None:
                writer = pq.ParquetWriter(tmp[0], batch.schema.with_metadata(meta))
            held.append(batch)
            rows += batch.num_rows
            if rows >= group:
                table = pa.Table.from_batches(held)
                whole = rows // group * group
                writer.write_table(table.slice(0, whole), row_group_size=group)
                held, rows, wrote = table.slice(whole).to_batches(), rows - whole, True
        if writer is None:   # no batch: an empty table, as write_table makes it
            pq.write_table(pa.table({}, metadata=meta), tmp[0])
        elif rows or not wrote:   # no sample: one empty row group, as write_table makes
            writer.write_table(pa.Table.from_batches(held), row_group_size=group)
        if writer is not None:
            writer.close()
            writer = None
        cols = {c: swarm.column(c) for c in swarm.column_names}
        cols.update(sp.columns())
        pq.write_table(pa.table(cols, metadata=meta), tmp[1])
        for t, p in zip(tmp, paths):
            t.replace(p)
    finally:
        if writer is not None:
            writer.close()
        for t in tmp:
            t.unlink(missing_ok=True)


def write_tables(paths, cols: dict, swarm: dict, run_id: str | None) -> None:
    """telemetry.parquet and swarm.parquet (``paths``) from their columns, with the run's
    id in the schema metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = None if run_id is None else {"run_id": run_id}
    pq.write_table(pa.table(cols, metadata=meta), paths[0])
    pq.write_table(pa.table(swarm, metadata=meta), paths[1])

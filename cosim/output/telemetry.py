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
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["TelemetryBuffer", "write_tables"]

AXES = ("x", "y", "z")


class TelemetryBuffer:
    """Collects samples in memory (lists of arrays) and writes them in one go."""

    def __init__(self, n_agents: int, dim: int, roles: np.ndarray):
        self.n, self.dim = n_agents, dim
        self.roles = np.asarray(roles, dtype=np.int8)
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

    def add_series(self, columns: dict) -> None:
        """Whole-run swarm columns computed after the run, one value per sample each
        (``columns``: name -> (S,) array); written to swarm.parquet like the others."""
        for k, v in columns.items():
            v = np.asarray(v, dtype=float)
            if v.shape != (len(self),):
                raise ValueError(f"swarm column {k!r}: expected {len(self)} samples, got "
                                 f"shape {v.shape}")
            self.swarm[k] = v.tolist()

    def truncate(self, n_samples: int) -> None:
        """Keep the first ``n_samples`` samples only. An interruption inside :meth:`add`
        (a KeyboardInterrupt between two of its appends) leaves the lists of different
        lengths; the run loop cuts them back to the last sample added whole."""
        for lst in (self.steps, self.t, self.pos, self.vel, self.u, *self.extra.values(),
                    *self.swarm.values()):
            del lst[n_samples:]
        for columns in (self.extra, self.swarm):   # a name first met in a sample cut off
            for k in [k for k, v in columns.items() if not v]:
                del columns[k]

    def __len__(self) -> int:
        return len(self.t)

    def arrays(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Stacked arrays of samples ``lo:hi`` (default all): t_s (S,), pos_m/vel_mps/u_mps2
        (S, N, m), extras (S, N, ...)."""
        sl = slice(lo, hi)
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
        """(telemetry.parquet's columns, swarm.parquet's) of samples ``lo:hi``, as arrays."""
        hi = len(self) if hi is None else hi
        S, N = hi - lo, self.n
        step = np.array(self.steps[lo:hi], dtype=np.int64)
        t = np.array(self.t[lo:hi], dtype=float)
        cols = {
            "step": np.repeat(step, N),
            "t_s": np.repeat(t, N),
            "agent": np.tile(np.arange(N, dtype=np.int16), S),
            "layer": np.tile(self.roles, S),
        }
        for key, pre, unit in (("pos", "", "m"), ("vel", "v", "mps"), ("u", "u", "mps2")):
            v = np.array(getattr(self, key)[lo:hi]).reshape(S, N, self.dim)
            for k, ax in enumerate(AXES[: self.dim]):
                cols[f"{pre}{ax}_{unit}"] = v[:, :, k].reshape(-1)
        for k, values in self.extra.items():
            v = np.array(values[lo:hi])
            if v.ndim == 2:
                cols[k] = v.reshape(-1)
        swarm = {"step": step, "t_s": t}
        swarm.update({k: np.array(v[lo:hi], dtype=float) for k, v in self.swarm.items()})
        return cols, swarm

    def write(self, run_dir: Path, run_id: str | None = None) -> list[Path]:
        """Write telemetry.parquet and swarm.parquet; returns the paths written.

        ``run_id`` is stored in both files' schema metadata (key ``run_id``), so a
        reader can tell that they belong to the run of summary.json.
        """
        cols, swarm = self.columns()
        paths = [run_dir / "telemetry.parquet", run_dir / "swarm.parquet"]
        write_tables(paths, cols, swarm, run_id)
        return paths


def write_tables(paths, cols: dict, swarm: dict, run_id: str | None) -> None:
    """telemetry.parquet and swarm.parquet (``paths``) from their columns, with the run's
    id in the schema metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = None if run_id is None else {"run_id": run_id}
    pq.write_table(pa.table(cols, metadata=meta), paths[0])
    pq.write_table(pa.table(swarm, metadata=meta), paths[1])

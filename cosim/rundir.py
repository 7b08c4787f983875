"""Reading a finished run directory back: summary.json and the telemetry as arrays."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["NotARunDir", "load_run"]

AXES = ("x", "y", "z")


class NotARunDir(Exception):
    """The directory is not the output of ``cosim run`` (one-line message)."""


def load_run(run_dir) -> tuple[dict, dict]:
    """(summary, arrays) of a run directory; arrays as TelemetryBuffer.arrays() gives them.

    Raises :class:`NotARunDir` when summary.json or telemetry.parquet is missing
    or unreadable.
    """
    import pyarrow.parquet as pq

    d = Path(run_dir)
    if not d.is_dir():
        raise NotARunDir(f"{d} is not a directory")
    missing = [f for f in ("summary.json", "telemetry.parquet", "swarm.parquet")
               if not (d / f).is_file()]
    if missing:
        raise NotARunDir(f"{d} is not a run directory (no {', '.join(missing)}; "
                         "make one with `cosim run SCENARIO --out DIR`)")
    try:
        summary = json.loads((d / "summary.json").read_text())
        tel = pq.read_table(d / "telemetry.parquet")
        sw = pq.read_table(d / "swarm.parquet")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise NotARunDir(f"{d}: unreadable run output ({type(exc).__name__}: {exc})") from None
    for key in ("scenario", "n_agents", "malicious", "layer2"):
        if key not in summary:
            raise NotARunDir(f"{d}/summary.json has no {key!r}: not a cosim run summary")
    n = int(summary["n_agents"])
    cols = {c: tel.column(c).to_numpy() for c in tel.column_names}
    rows = len(cols["t_s"]) if "t_s" in cols else 0
    if rows % n:
        raise NotARunDir(f"{d}/telemetry.parquet: {rows} rows is not a multiple of {n} agents")
    S = rows // n
    dim = sum(1 for ax in AXES if f"{ax}_m" in cols)
    out = {"step": cols["step"].reshape(S, n)[:, 0], "t_s": cols["t_s"].reshape(S, n)[:, 0]}
    for key, unit in (("pos", "m"), ("vel", "mps"), ("u", "mps2")):
        pre = "" if key == "pos" else ("v" if key == "vel" else "u")
        out[f"{key}_{unit}"] = np.stack(
            [cols[f"{pre}{ax}_{unit}"].reshape(S, n) for ax in AXES[:dim]], axis=-1)
    known = {"step", "t_s", "agent", "layer"} | {f"{p}{ax}_{u}" for ax in AXES
                                                   for p, u in (("", "m"), ("v", "mps"),
                                                                ("u", "mps2"))}
    for c, v in cols.items():
        if c not in known:
            out[c] = v.reshape(S, n)
    for c in sw.column_names:
        if c not in ("step", "t_s"):
            out["swarm." + c] = sw.column(c).to_numpy()
    return summary, out

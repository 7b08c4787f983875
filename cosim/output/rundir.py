"""Run directories: preparing one for a run, and reading a finished one back.

Each run owns its directory. :func:`prepare_run_dir` refuses a non-empty
directory unless it holds a finished run of the same command (then its outputs
are replaced) or ``overwrite`` is given; either way it removes what belonged to
the old run (:data:`RUN_OUTPUTS`, the figures, ``net/``) and nothing else.
:func:`load_run` reads summary.json (checked by :class:`cosim.output.summary.RunSummary`)
and the telemetry as arrays.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from cosim.errors import ScenarioError
from cosim.output.summary import RunSummary, SummaryVersionError

__all__ = ["RUN_OUTPUTS", "NotARunDir", "load_run", "prepare_run_dir", "run_identity",
           "table_arrays"]

#: the files a run writes into its directory (besides the figures, *.png, and net/)
RUN_OUTPUTS = ("summary.json", "telemetry.parquet", "swarm.parquet", "recording.rrd")
#: what makes two runs the same command (compared with a finished run's summary)
IDENTITY_KEYS = ("scenario", "controller", "plant", "transport", "seed", "duration_s",
                 "overrides")


def run_identity(summary: dict) -> dict:
    """The keys of a run summary that say which command made it."""
    return {k: summary.get(k, [] if k == "overrides" else None) for k in IDENTITY_KEYS}


def _describe(ident: dict) -> str:
    sets = ident.get("overrides") or []
    return (f"{ident['scenario']}, {ident['controller']} controller, {ident['plant']} plant, "
            f"{ident['transport']}, seed {ident['seed']}, {ident['duration_s']:g} s"
            + (f", --set {' '.join(sets)}" if sets else ""))


def _ours(p: Path) -> bool:
    """A file or directory that a run (or cosim report) writes."""
    return (p.name in RUN_OUTPUTS or p.suffix == ".png" or p.name == "net"
            or p.name.endswith((".tmp", ".partial.rrd", ".partial.arrows"))
            or p.name == "run.partial.json")   # the journal (cosim.output.journal)


def _refuse_unless_the_same_run(d: Path, identity: dict) -> None:
    """ScenarioError unless the non-empty ``d`` holds a finished run of ``identity``, or the
    journal of one that did not end (cosim.output.journal)."""
    old = None
    try:
        old = RunSummary.from_dict(json.loads((d / "summary.json").read_text())).to_dict()
    except (OSError, ValueError, SummaryVersionError):
        pass
    if old is None and (d / "run.partial.json").is_file():
        killed = None
        try:
            killed = json.loads((d / "run.partial.json").read_text())
        except (OSError, ValueError):
            pass
        if isinstance(killed, dict) and run_identity(killed) == identity:
            return   # the same command again (a sweep's retry): its journal is replaced
        raise ScenarioError(f"--out {d}: holds the journal of another run that did not end "
                            f"(killed): `cosim recover {d}` makes its outputs; pass "
                            "--overwrite to replace it, or choose another --out")
    if old is None:
        raise ScenarioError(f"--out {d}: not empty and not a run of this command (no "
                            "readable summary.json); pass --overwrite to use it anyway, "
                            "or choose another --out")
    if run_identity(old) != identity:
        raise ScenarioError(f"--out {d}: holds another run ({_describe(run_identity(old))}"
                            "); pass --overwrite to replace it, or choose another --out")


def prepare_run_dir(out, identity: dict, overwrite: bool = False) -> Path:
    """Make ``out`` ready for the run ``identity`` (:func:`run_identity` of its summary).

    Refuses (ScenarioError, one line, nothing changed) a path that is a file, a
    directory that cannot be created or written, and a non-empty directory
    that is not a finished run of the same command (or the journal of a killed one),
    unless ``overwrite``. Then removes the old run's outputs. Returns the directory.
    """
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise ScenarioError(f"--out {d}: is a file, not a directory")
    if d.is_dir() and any(d.iterdir()) and not overwrite:
        _refuse_unless_the_same_run(d, identity)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(f"--out {d}: cannot create the directory ({exc.strerror})") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise ScenarioError(f"--out {d}: the directory is not writable")
    for p in d.iterdir():
        if _ours(p):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
    return d

AXES = ("x", "y", "z")


class NotARunDir(Exception):
    """The directory is not the output of ``cosim run`` (one-line message)."""


def _checked_summary(summary, d: Path) -> dict:
    """A cosim run summary of the version read here (RunSummary), as a dict."""
    for key in ("scenario", "n_agents", "malicious", "layer2"):
        if not isinstance(summary, dict) or key not in summary:
            raise NotARunDir(f"{d}/summary.json has no {key!r}: not a cosim run summary")
    try:
        return RunSummary.from_dict(summary, f"{d}/summary.json").to_dict()
    except SummaryVersionError as exc:
        raise NotARunDir(str(exc)) from None


def load_run(run_dir) -> tuple[dict, dict]:
    """(summary, arrays) of a run directory; arrays as TelemetryBuffer.arrays() gives them.

    Raises :class:`NotARunDir` when summary.json or telemetry.parquet is missing
    or unreadable.
    """
    d = Path(run_dir)
    summary, tel, sw = _read_run_files(d)
    summary = _checked_summary(summary, d)
    _check_one_run(d, summary, tel, sw)
    return summary, _run_arrays(d, int(summary["n_agents"]), tel, sw)


def _read_run_files(d: Path) -> tuple:
    """(parsed summary.json, telemetry table, swarm table) of run directory ``d``."""
    import pyarrow.parquet as pq

    if not d.is_dir():
        raise NotARunDir(f"{d} is not a directory")
    missing = [f for f in ("summary.json", "telemetry.parquet", "swarm.parquet")
               if not (d / f).is_file()]
    if missing and (d / "run.partial.json").is_file():
        raise NotARunDir(f"{d} holds the journal of a run that did not end (killed): "
                         f"`cosim recover {d}` makes its outputs")
    if missing:
        raise NotARunDir(f"{d} is not a run directory (no {', '.join(missing)}; "
                         "make one with `cosim run SCENARIO --out DIR`)")
    try:
        summary = json.loads((d / "summary.json").read_text())
        tel = pq.read_table(d / "telemetry.parquet")
        sw = pq.read_table(d / "swarm.parquet")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise NotARunDir(f"{d}: unreadable run output ({type(exc).__name__}: {exc})") from None
    return summary, tel, sw


def _check_one_run(d: Path, summary: dict, tel, sw) -> None:
    """Refuse a directory whose tables carry a run_id other than the summary's."""
    for name, table in (("telemetry.parquet", tel), ("swarm.parquet", sw)):
        rid = (table.schema.metadata or {}).get(b"run_id")
        if rid is not None and rid.decode() != summary.get("run_id"):
            raise NotARunDir(f"{d}: {name} is from run {rid.decode()}, summary.json from run "
                             f"{summary.get('run_id')}: the directory mixes two runs")


def table_arrays(d: Path, n: int, tel, sw) -> dict:
    """The arrays of :func:`load_run` from the two tables (``d`` names them in errors)."""
    return _run_arrays(d, n, tel, sw)


def _run_arrays(d: Path, n: int, tel, sw) -> dict:
    """The telemetry (one row per agent and step) as (S, n[, dim]) arrays, plus the
    swarm table's columns as (S,) arrays under ``swarm.<column>``."""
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
    return out

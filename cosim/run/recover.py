"""``cosim recover DIR``: the outputs of a run that ended without writing them.

A run killed by SIGKILL, the OOM killer, a pre-emption or a power cut leaves its journal
(:mod:`cosim.output.journal`): the start record and every sample up to its last flush.
:func:`recover` turns it into the files a finished run has: telemetry.parquet and
swarm.parquet (the samples of the journal, plus the swarm metrics' columns), and
summary.json with ``outcome`` ``killed``, ``sim_time_s`` the last sample's time and
``error`` the reason, then removes the journal.

The summary's end-of-run keys are those of the last flushed sample, from what the
samples hold: the final state, the containment error, the velocity spread, the minimum
separation, H and k_hat. The sensing graph there is the one of distance below R (a run
keeps an edge until R, and adds one below ``edge_add_radius_m``, so this graph may
hold an edge the run had not yet added). What only the loop counted is None:
``edges_broken_ever``, ``malicious_intrusion``, ``counters`` ({}), ``wall_time_s``,
the detections. ``outcome_estimate`` is the outcome rules' verdict at that sample.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.errors import ScenarioError
from cosim.measure import swarm_metrics
from cosim.measure.metrics import altitude_deviation, final_verdict, per_malicious
from cosim.output.journal import START, journal_files, read_journal
from cosim.output.rundir import table_arrays
from cosim.output.summary import (
    Estimate,
    FinalState,
    Lyapunov,
    RunSummary,
    write_json_atomic,
)
from cosim.output.telemetry import write_streamed
from cosim.measure.metrics import finite_or_none, max_increase
from cosim.run.execute import SWARM_METRICS_MAX_N

__all__ = ["recover"]


def _adjacency(pos: np.ndarray, R_m: float) -> np.ndarray:
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    adj = d < R_m
    np.fill_diagonal(adj, False)
    return adj


def _last(a: dict, key: str):
    v = a.get(key)
    return None if v is None or len(v) == 0 else finite_or_none(float(v[-1]))


def _journal_of(d: Path):
    if not (d / START).is_file():
        raise ScenarioError(f"{d}: no {START} (no journal of a run): nothing to recover")
    try:
        start, tel, sw = read_journal(d)
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{d}/{START}: unreadable ({exc})") from None
    if tel is None:
        raise ScenarioError(f"{d}: the journal holds no whole sample: nothing to recover")
    return start, tel, sw


def recover(run_dir: Path) -> dict:
    """Turn the journal of ``run_dir`` into its Parquet files and summary.json (and the
    recording the run streamed to its last flush into the whole one,
    :func:`cosim.output.recording.record_run_dir`); returns the summary (a dict).
    ScenarioError (one line, nothing changed) when there is no journal or it holds no
    whole sample."""
    d = Path(run_dir)
    start, tel, sw = _journal_of(d)
    rec = start.pop("recovery")
    n, R = int(start["n_agents"]), float(start["sensing_radius_m"])
    a = table_arrays(d, n, tel, sw)
    ids = [int(i) for i in start["malicious"]]
    i_f = ids[0] if len(ids) == 1 else ids
    out = rec["outcome"]
    coll = out["collision_distance_m"]
    series = None
    if n <= SWARM_METRICS_MAX_N:   # over chunks of samples, as a run computes them
        def series(pos_m, vel_mps):
            return swarm_metrics.series(pos_m, vel_mps, malicious=i_f, R_m=R,
                                        collision_distance_m=coll)
    write_streamed([d / "telemetry.parquet", d / "swarm.parquet"], tel.to_batches(), sw, n,
                   a["pos_m"].shape[2], start["run_id"], series)
    metrics = None
    if series is not None:
        import pyarrow.parquet as pq

        col = pq.read_table(d / "swarm.parquet", columns=list(swarm_metrics.SERIES))
        m = swarm_metrics.summarise(
            a["t_s"], None, None, malicious=i_f, R_m=R, collision_distance_m=coll,
            containment_error_m=a.get("swarm.containment_error_m"),
            containment_tol_m=out["containment_tol_m"],
            per_sample={k: col.column(k).to_numpy() for k in swarm_metrics.SERIES})
        metrics = {k: finite_or_none(v) for k, v in m.items()}
    summary = _summary(start, rec, a)
    summary.swarm_metrics = metrics
    write_json_atomic(d / "summary.json", summary.to_dict())
    for p in [*journal_files(d), *d.glob("*.parquet.part")]:   # and a write cut short
        p.unlink(missing_ok=True)
    if (d / "recording.rrd").is_file():   # the run's, to its last flush: the whole one now
        from cosim.output.recording import record_run_dir

        record_run_dir(d)
    return summary.to_dict()


def _per_malicious(rec: dict, a: dict, pos, adj, u) -> list[dict]:
    desired = rec["desired_distances_m"]
    if isinstance(desired, dict):
        desired = {int(k): np.asarray(v) for k, v in desired.items()}
    groups = [(int(i), list(l2)) for i, l2 in rec["groups"]]
    each = per_malicious(pos, adj, groups, desired, rec["outcome"]["containment_tol_m"])
    several = len(groups) > 1
    for k, e in enumerate(each):
        sfx = f".{e['id']}" if several else ""
        e["k_hat"] = ([_last(a, f"swarm.k_hat_{g}{sfx}") for g in "var"]
                      if rec["estimator"] else None)
        e["k_true"] = rec["k_true"][k]
        e["H_bar"] = rec["H_bar"][k]
        e["malicious_accel_mps2"] = float(np.linalg.norm(u[e["id"]]))
        e["cage"] = rec["cage_entries"][k]
    return each


def _summary(start: dict, rec: dict, a: dict) -> RunSummary:
    R = float(start["sensing_radius_m"])
    pos, vel, u = a["pos_m"][-1], a["vel_mps"][-1], a["u_mps2"][-1]
    t_end = float(a["t_s"][-1])
    ids = [int(i) for i in start["malicious"]]
    adj = _adjacency(pos, R)
    each = _per_malicious(rec, a, pos, adj, u)
    alt_dev = altitude_deviation(a["alt_m"]) if "alt_m" in a else None
    sep = np.asarray(a.get("swarm.min_separation_m", []), dtype=float)
    k_min = int(np.nanargmin(sep)) if sep.size and np.isfinite(sep).any() else None
    min_sep = float(sep[k_min]) if k_min is not None else float("inf")
    finite = all(np.isfinite(x).all() for x in (pos, vel, u))
    v = final_verdict(each, pos, vel, adj, ids,
                      np.asarray(start["initial"]["velocities_mps"], dtype=float),
                      diverged=not finite, min_sep_m=min_sep, altitude_dev_m=alt_dev,
                      thresholds=rec["outcome"])
    worst = v["worst"]
    init_adj = np.triu(_adjacency(np.asarray(start["initial"]["positions_m"], float), R), 1)
    H = list(np.asarray(a.get("swarm.H", []), dtype=float))
    k_hat = each[0]["k_hat"]
    return RunSummary(
        **start,
        sim_time_s=t_end, wall_time_s=None, real_time_factor=None, outcome="killed",
        error=(f"killed: the run ended without writing its outputs; recovered from its "
               f"journal up to t = {t_end:.3f} s, the last sample it flushed"),
        outcome_estimate=v["outcome"],
        final=FinalState(
            velocity_spread_mps=v["velocity_spread"],
            containment_error_m=worst["containment_error_m"],
            malicious_accel_mps2=max(e["malicious_accel_mps2"] for e in each),
            max_control_mps2=float(np.max(np.linalg.norm(u, axis=1))),
            malicious_neighbours=[int(j) for j in worst["malicious_neighbours"]],
            components=v["components"], malicious_in_hull=v["enclosed"], per_malicious=each,
            group_speed_ratio=finite_or_none(v["group_speed_ratio"]), positions_m=pos.tolist(),
            velocities_mps=vel.tolist()),
        min_separation_m=min_sep,
        min_separation_t_s=float(a["t_s"][k_min]) if k_min is not None else 0.0,
        altitude_deviation_max_m=None if alt_dev is None else finite_or_none(alt_dev),
        edges_initial=int(init_adj.sum()),
        edges_lost=int((init_adj & ~np.triu(adj, 1)).sum()),
        edges_broken_ever=None, malicious_intrusion={"steps": None, "first_t_s": None},
        lyapunov=Lyapunov(H0=finite_or_none(H[0]) if H else None,
                          H_final=finite_or_none(H[-1]) if H else None,
                          max_increase=finite_or_none(max_increase(H)) if H else None,
                          H_bar=rec["H_bar"][0]),
        estimate=Estimate(k_hat=k_hat, k_true=rec["k_true"][0]),
        counters={})

"""One task of a sweep: one run in its own directory, reduced to one results row.

:func:`run_task` is what a worker executes. It takes plain, picklable inputs
(the validated scenario, the task, the run directory), builds everything else
in the worker process (the plant, JSBSim models included, cannot be pickled),
runs :func:`cosim.run.execute` and returns the row as a dict of scalars.
Everything a run can raise is caught and recorded in the row (``status``
"failed", ``error``), so a failing run never stops the sweep. The row is also
written to ``DIR/row.json`` beside the run's ``summary.json``, which is how
``--resume`` recognises a finished run.

The swarm metrics (:mod:`cosim.measure.swarm_metrics`) are computed here, after the
run, from the run directory's ``telemetry.parquet`` and ``swarm.parquet``.
"""
from __future__ import annotations

import json
import math
import os
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ScenarioError
from cosim.measure import swarm_metrics
from cosim.run.transports import get_transport
from .spec import Task

__all__ = ["UDP_PORT_BLOCKS", "base_row", "read_finished_row", "row_from_run", "run_task",
           "udp_base_port"]

UDP_FIRST_PORT = 20000
UDP_PORT_BLOCKS = 1000     # distinct blocks; task i uses block i mod UDP_PORT_BLOCKS
ROW_FILE = "row.json"


def udp_base_port(index: int, n_agents: int) -> int:
    """Base port of task ``index``'s UDP run: its own block of 2N + 2 ports.

    Blocks are laid out from 20000 and cycle after ``UDP_PORT_BLOCKS`` tasks, so
    tasks that run at the same time never share a port while fewer than that
    many run at once on one host (for N = 13 the ports stay below 48000).
    """
    width = 2 * n_agents + 2
    return UDP_FIRST_PORT + (index % UDP_PORT_BLOCKS) * width


def _finite(x) -> float | None:
    return None if x is None or not isinstance(x, (int, float)) or not math.isfinite(x) \
        else float(x)


def _metrics(run_dir: Path, summary: dict, sc) -> dict:
    """The swarm metrics of a finished run from its Parquet files (NaN if missing)."""
    import pyarrow.parquet as pq

    tel = pq.read_table(run_dir / "telemetry.parquet").to_pydict()
    swarm = pq.read_table(run_dir / "swarm.parquet").to_pydict()
    n = int(summary["n_agents"])
    axes = [a for a in ("x", "y", "z") if f"{a}_m" in tel]
    order = np.lexsort((np.asarray(tel["agent"]), np.asarray(tel["step"])))
    s = len(order) // n

    def stack(cols):
        return np.stack([np.asarray(tel[c], dtype=float)[order] for c in cols],
                        axis=-1).reshape(s, n, len(cols))

    pos = stack([f"{a}_m" for a in axes])
    vel = stack([f"v{a}_mps" for a in axes])
    t = np.asarray(tel["t_s"], dtype=float)[order][::n]
    cont = None
    if "containment_error_m" in swarm:
        cont = np.asarray(swarm["containment_error_m"], dtype=float)[np.argsort(swarm["step"])]
    return swarm_metrics.summarise(
        t, pos, vel, malicious=summary["malicious"], R_m=float(summary["sensing_radius_m"]),
        collision_distance_m=sc.outcome.collision_distance_m,
        containment_error_m=cont, containment_tol_m=sc.outcome.containment_tol_m)


def row_from_run(task: Task, summary: dict, code: int, run_dir: Path, sc) -> dict:
    """The results row of a run that returned ``summary`` and exit ``code``."""
    final = summary.get("final") or {}
    row = {
        # ok: the run reached an outcome (a diverged run exits 1 but has one)
        "status": "interrupted" if code == 130 else ("ok" if summary.get("outcome") else "failed"),
        "outcome": summary.get("outcome"),
        "exit_code": int(code),
        "error": summary.get("error"),
        "containment_error_m": _finite(final.get("containment_error_m")),
        "velocity_spread_mps": _finite(final.get("velocity_spread_mps")),
        "min_separation_m": _finite(summary.get("min_separation_m")),
        "malicious_accel_mps2": _finite(final.get("malicious_accel_mps2")),
        "max_control_mps2": _finite(final.get("max_control_mps2")),
        "edges_lost": summary.get("edges_lost"),
        "intrusion_steps": (summary.get("malicious_intrusion") or {}).get("steps"),
        "sim_time_s": _finite(summary.get("sim_time_s")),
        "run_wall_time_s": _finite(summary.get("wall_time_s")),
        "group_speed_ratio": _finite(final.get("group_speed_ratio")),
    }
    try:
        # summary.json's own swarm metrics when the run loop computes them, else post hoc
        metrics = summary.get("swarm_metrics") or _metrics(run_dir, summary, sc)
        row.update({k: _finite(v) for k, v in metrics.items()})
    except Exception as exc:  # noqa: BLE001 - the run's own figures are kept
        row["metrics_error"] = f"{type(exc).__name__}: {exc}"
    return row


def base_row(task: Task) -> dict[str, Any]:
    row: dict[str, Any] = {"index": task.index, "run_id": task.run_id, "task_key": task.key(),
                           "controller": task.controller, "plant": task.plant,
                           "transport": task.transport, "seed": task.seed,
                           "variant": task.variant}
    for key, value in task.overrides:
        row[key] = json.dumps(value) if isinstance(value, (list, dict)) else value
    return row


def scenario_for(task: Task, sc, run_dir: Path):
    """The scenario object to run; udp runs load it from a file in the run directory."""
    if not get_transport(task.transport).networked:
        return sc
    from cosim.config.scenario import load_scenario

    path = run_dir / "scenario.toml"   # with the [malicious.<id>] tables (Scenario.sections
    path.write_text(sc.resolved_toml())   # has none)
    return load_scenario(path)


def _stop_when_the_worker_closes(stop):
    """A progress callback that asks ``stop`` to end the run once the Dask worker running
    it is closing (None outside a worker).

    A worker asked to close waits for the run in its thread, up to 0.8 x the close's
    timeout (distributed's Nanny.kill: 4 s by default), before it is killed; stopped at its
    next telemetry sample instead, the run ends as interrupted (it has no row, so
    ``--resume`` runs it again) and an interrupted sweep exits at once.
    """
    try:
        from distributed import get_worker
        from distributed.core import Status

        worker = get_worker()
    except (ImportError, ValueError):   # not in a worker
        return None
    # not closing_gracefully: a worker retired that way (a cluster scaling down) lets
    # its running tasks finish
    closing = (Status.closing, Status.closed)

    def progress(t_s, wall_s, swarm):
        if worker.status in closing and not stop.requested:
            stop.request(None)

    return progress


def run_task(task: Task, sc, run_dir: str, record: bool = False) -> dict:
    """Run ``task`` on scenario ``sc`` (the base with the task's overrides) into ``run_dir``.

    Returns the results row (a dict of scalars); never raises for a failing run.
    """
    from cosim.run import RunOptions, execute
    from cosim.loop.runloop import StopRequest

    os.environ.setdefault("JSBSIM_DEBUG", "0")
    t0 = time.perf_counter()
    started_unix_s = time.time()
    out = Path(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = base_row(task)
    row.update(worker_pid=os.getpid(), host=os.uname().nodename)
    try:
        run_sc = scenario_for(task, sc, out)
        net = None
        if get_transport(task.transport).networked:
            net = {"base_port": udp_base_port(task.index, run_sc.n)}
        stop = StopRequest()
        summary, code = execute(run_sc, RunOptions(
            plant=task.plant, controller=task.controller, duration_s=task.duration_s,
            seed=task.seed, out_dir=out, transport=task.transport, net=net,
            record=record, report=False, stop=stop,
            progress=_stop_when_the_worker_closes(stop)))
        row.update(row_from_run(task, summary, code, out, run_sc))
    except KeyboardInterrupt:
        row.update(status="interrupted", error="interrupted", exit_code=130)
    except ScenarioError as exc:   # refused at load (cosim run's exit 2): the condition named
        row.update(status="refused", error=str(exc), exit_code=2)
    except Exception as exc:  # noqa: BLE001 - recorded in the row; the sweep goes on
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" ({last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}{where}", exit_code=1)
    row["task_time_s"] = time.perf_counter() - t0
    # wall-clock span of the task on its worker (Unix s): how bench/bench_sweep.py tells the
    # engine's per-run cost (the gaps between one task and the next) from its per-sweep cost
    row["task_started_unix_s"], row["task_ended_unix_s"] = started_unix_s, time.time()
    if row["status"] != "interrupted":
        tmp = out / (ROW_FILE + ".tmp")
        tmp.write_text(json.dumps(row, default=_json_default) + "\n")
        os.replace(tmp, out / ROW_FILE)
    return row


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def read_finished_row(task: Task, run_dir: Path) -> dict | None:
    """The row of a run already finished in ``run_dir`` (for --resume), else None.

    Finished: ``summary.json`` and ``row.json`` are there, parse, belong to this
    task (same fingerprint) and the run was not interrupted.
    """
    try:
        row = json.loads((run_dir / ROW_FILE).read_text())
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if row.get("task_key") != task.key() or row.get("status") == "interrupted":
        return None
    if "outcome" not in summary or summary.get("seed") != task.seed:
        return None
    return row

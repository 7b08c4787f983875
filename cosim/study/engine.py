"""The sweep engine: a study's runs as tasks on a Dask cluster.

By default a :class:`distributed.LocalCluster` with ``workers`` single-threaded
worker processes (one per core); with ``scheduler`` ("tcp://HOST:PORT") the
tasks go to that existing cluster instead, unchanged. One task is one run
(:func:`cosim.study.task.run_task`) in ``DIR/runs/<run_id>/``.

* The numba cache is loaded (compiled on a cold cache) once in this process
  before any task starts, so workers load cached code instead of several of
  them compiling into the same cache at once (numba#4807).
* A run refused at load (its layout or settings break a condition: cosim run's exit 2) is a
  row with ``status`` "refused" and the condition in ``error``, a result like an outcome.
* A run that fails is a row with ``status`` "failed" and its error; a worker
  that dies under a task (after ``ALLOWED_FAILURES`` retries on another
  worker, local cluster) is a row with ``status`` "worker_died"; the sweep goes on.
* Ctrl-C (or SIGTERM, see :mod:`cosim.cli.sweep`) stops the sweep: the
  running tasks are cancelled, the cluster (and its worker processes) closed,
  and the finished rows written; :func:`run_study` returns 130. A run in flight
  on a worker being closed stops at its next telemetry sample (an interrupted
  run, its data kept, no row: ``resume`` runs it again) rather than holding the
  worker until the close's timeout kills it; on an existing cluster, which the
  sweep does not close, a cancelled run goes on to its end.
* ``resume``: runs whose directory already holds a finished summary of the
  same task (``row.json``, see :func:`cosim.study.task.read_finished_row`)
  are not run again; their rows are reused.

Remote clusters: the run directories are written by the workers on their own
file system (at the same path); every row comes back to this process, so
``results.parquet`` is complete either way.
"""
from __future__ import annotations

import contextlib
import logging
import os
import signal
import uuid
from dataclasses import dataclass
from pathlib import Path

from cosim.plants.registry import get_plant
from .progress import SweepProgress
from .results import results_frame, write_figure, write_markdown, write_results
from .spec import Study, StudyError, Task
from .task import base_row, read_finished_row, run_task

__all__ = ["CONNECT_TIMEOUT_S", "SweepResult", "run_study", "warm_numba_cache"]

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 5.0     # an unreachable --scheduler is reported after this
ALLOWED_FAILURES = 1        # local cluster: a task whose worker died is retried once
#: The local cluster's worker settings. A sweep's tasks are whole runs, CPU-bound in Python
#: and holding the GIL; every periodic thread or callback of the worker process takes it
#: from the run. With Dask's defaults (a statistical profiler walking the task's stack
#: every 10 ms, the event loop's 20 ms tick, a 100 ms memory monitor, a 500 ms system
#: monitor) a run was 24 % slower in a worker than in a bare process, with these not
#: measurably (bench/bench_sweep.py measures both; docs/performance.md). A cluster given
#: by --scheduler keeps its own.
WORKER_SETTINGS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}


@dataclass
class SweepResult:
    rows: list[dict]
    interrupted: bool
    code: int


def warm_numba_cache(study: Study) -> None:
    """Load (or compile) every kernel the study's runs use, and the project's bytecode,
    in this process, once."""
    import copy

    from controllers.swarm import SwarmController, preset

    from cosim.loop.compiled import compile_bytecode, warm_up
    from cosim.config.initial import initial_state

    compile_bytecode()
    # one warm-up per way through the kernels (law, plant kind, and the scenario's choices
    # that select another kernel or path: the cage's shape, the Layer-3 switch), so that no
    # two workers compile one at once (numba's cache is not safe against that)
    seen = set()
    for t in study.tasks:
        sc = study.scenarios[t.variant]
        kind = (t.controller, get_plant(t.plant).aircraft, sc.dim, sc.layer2.shape,
                sc.layer3.switch)
        if kind in seen:
            continue
        seen.add(kind)
        init = initial_state(sc, t.seed, True)
        cfg = preset(copy.deepcopy(sc.flocking_config()), t.controller)
        warm_up(SwarmController(cfg, init.pos_m, init.vel_mps), init,
                1.0 / sc.sim.control_rate_hz, aircraft=kind[1], run_loop=True)


def connect(workers: int | None, scheduler: str | None):
    """(client, cluster or None): a new LocalCluster, or the cluster at ``scheduler``."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f"--scheduler {scheduler}: no Dask scheduler reachable within "
                             f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: {exc})") from None
    n = workers or os.cpu_count() or 1
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          **WORKER_SETTINGS}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        log.info(dashboard_note(cluster))
        return Client(cluster), cluster


def dashboard_note(cluster) -> str:
    """The line naming the local cluster's Dask dashboard (a random free port), or saying
    that it needs bokeh (the ``[dashboard]`` extra)."""
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return ("cosim sweep: the Dask dashboard needs bokeh: pip install "
                "'flocking-cosim[dashboard]'")
    return f"cosim sweep: Dask dashboard at {cluster.dashboard_link}"


def _row_of(future, task: Task) -> dict:
    """The row a finished future holds, or a row saying why it has none."""
    if future.status == "finished":
        return future.result()
    row = base_row(task)
    exc = future.exception() if future.status == "error" else None
    died = type(exc).__name__ == "KilledWorker"
    row.update(status="worker_died" if died else "failed", exit_code=None,
               error=f"{type(exc).__name__}: {exc}" if exc is not None else future.status)
    return row


def _close(client, cluster, futures) -> None:
    """Cancel what is left and stop the cluster; Ctrl-C during this is ignored."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        if futures:
            with contextlib.suppress(Exception):   # closing anyway
                client.cancel(futures)
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=20)
    finally:
        signal.signal(signal.SIGINT, old)


def _write_outputs(rows, study, out: Path, interrupted: bool, command: str | None) -> None:
    write_results(rows, out, study.success)
    df = results_frame(rows, study.success)
    write_markdown(df, study, out, interrupted=interrupted, command=command)
    try:
        write_figure(df, study, out)
    except Exception as exc:  # noqa: BLE001 - the table and the data are kept
        log.error("cosim sweep: study.png not written: %s: %s", type(exc).__name__, exc)


def _submit_all(client, study: Study, todo: list[Task], runs: Path, task_fn) -> dict:
    tag = uuid.uuid4().hex[:8]
    futures = {}
    for task in todo:
        fut = client.submit(task_fn, task, study.scenarios[task.variant],
                            str(runs / task.run_id), study.record,
                            key=f"cosim-run-{task.run_id}-{tag}", pure=False)
        futures[fut] = task
    return futures


def _finished_rows(study: Study, runs: Path) -> dict[int, dict]:
    """The result rows, by task index, of the tasks already finished under ``runs``
    (what ``--resume`` skips)."""
    rows: dict[int, dict] = {}
    for task in study.tasks:
        row = read_finished_row(task, runs / task.run_id)
        if row is not None:
            rows[task.index] = row
    return rows


def _collect(futures: dict, rows: dict[int, dict], progress: SweepProgress, study: Study,
             out: Path) -> None:
    """Each task's row into ``rows`` as its future completes (popped from ``futures``,
    so that what is left is what is still running), results.csv rewritten each time."""
    from distributed import as_completed

    for fut in as_completed(list(futures)):
        task = futures.pop(fut)
        row = _row_of(fut, task)
        rows[task.index] = row
        progress.add(failed=row.get("status") not in ("ok", "refused"))
        write_results(list(rows.values()), out, study.success)


def run_study(study: Study, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, quiet: bool = False,
              command: str | None = None, study_text: str | None = None,
              task_fn=run_task) -> SweepResult:
    """Run every task of ``study`` into ``out_dir``; see the module docstring.

    ``task_fn``: what a worker runs per task, with the signature of
    :func:`cosim.study.task.run_task` (an importable function).
    """
    out = Path(out_dir).resolve()
    runs = out / "runs"
    rows = _finished_rows(study, runs) if resume else {}
    todo = [t for t in study.tasks if t.index not in rows]
    client = cluster = progress = None
    futures: dict = {}
    interrupted = False
    try:
        if todo:
            client, cluster = connect(workers, scheduler)   # before anything is written
        runs.mkdir(parents=True, exist_ok=True)
        if study_text is not None:
            (out / "study.toml").write_text(study_text)
        progress = SweepProgress(out, len(study.tasks), skipped=len(rows), quiet=quiet,
                                 label=study.name)
        if todo:
            warm_numba_cache(study)
            futures = _submit_all(client, study, todo, runs, task_fn)
            _collect(futures, rows, progress, study, out)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if client is not None:
            _close(client, cluster, list(futures))
        if progress is not None:
            progress.close("interrupted" if interrupted else "finished")
    if progress is None:            # interrupted before anything started
        return SweepResult(rows=[], interrupted=True, code=130)
    finished = [r for r in rows.values() if r.get("status") != "interrupted"]
    _write_outputs(finished, study, out, interrupted, command)
    # a layout refused at load is a result of the study (its condition is in the row)
    bad = sum(r.get("status") not in ("ok", "refused") for r in finished)
    return SweepResult(rows=sorted(finished, key=lambda r: r["index"]), interrupted=interrupted,
                       code=130 if interrupted else (1 if bad else 0))

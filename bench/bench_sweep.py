"""Throughput and overhead of the sweep engine (cosim.study.engine).

The same study (RUNS seeds of paper_13uav, paper controller, ideal plant,
DURATION s each), one phase after the other in this run:

1. a plain in-process loop of ``cosim.run.execute`` (the reference);
2. ``cosim sweep`` on a LocalCluster of 1 worker, then of 2 workers: the wall time
   and throughput (runs/s) of each and the ratio 2 workers / 1 worker (target >= 1.7
   on a 2-core machine);
3. the per-run cost of the engine (target < 5 % of a 75 s ideal-plant run), in pairs
   adjacent in time, so that a machine whose speed drifts over minutes (a shared or
   virtual one) does not enter the difference: for each seed, the plain run
   (``execute``) in a bare child process (no Dask in it), then the same task submitted
   to a 1-worker LocalCluster and waited for (``cosim.study.task.run_task``, what the
   engine submits). Per-run cost = the submit-to-result time less the plain run's
   ``execute`` time; of it, the run's slow-down in the worker is its run loop's wall
   time there less the plain run loop's (summary.json ``wall_time_s``, both), and the
   rest is the hand-over (scheduling, the task's arguments, the worker's results row,
   collecting it). Medians over seeds 2..RUNS (the first task of each process also
   imports the project). Measured with Dask's default worker settings and with the
   engine's (``engine.WORKER_SETTINGS``: no statistical profiler, slower periodic
   callbacks).

The per-sweep cost (once, whatever RUNS is: the cluster's start-up, the numba warm-up
before the fan-out, the first task's imports, results.parquet, study.md, study.png,
closing the cluster) is the 1-worker sweep less RUNS plain runs and RUNS per-run costs.

The load average is printed before and after: the machine may be shared, and a figure
measured on a loaded machine says little.

    python bench/bench_sweep.py [--runs 20] [--duration 75] [--no-pairs]

With a shorter ``--duration`` the per-run cost is also given against a 75 s run whose
wall time is the plain runs' scaled by 75 / duration.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.run import RunOptions, execute  # noqa: E402 - after the sys.path insert
from cosim.study import parse_study  # noqa: E402 - after the sys.path insert
from cosim.study import engine  # noqa: E402 - after the sys.path insert
from cosim.study.engine import connect, run_study  # noqa: E402 - after the sys.path insert

BASE = ROOT / "scenarios" / "paper_13uav.toml"


def study(runs: int, duration: float):
    return parse_study(f'[study]\nname = "bench"\nbase = "{BASE}"\nduration_s = {duration}\n'
                       f'[vary]\ncontrollers = ["paper"]\nseeds = {runs}\n', "bench.toml")


def plain_loop(st, tmp: Path) -> tuple[float, dict[int, float]]:
    """(wall time, {seed: that run's wall time})."""
    t0 = time.perf_counter()
    walls = {}
    for task in st.tasks:
        t = time.perf_counter()
        _, code = execute(st.scenarios[task.variant], RunOptions(
            plant=task.plant, controller=task.controller, duration_s=task.duration_s,
            seed=task.seed, out_dir=tmp / task.run_id, record=False, report=False))
        if code == 130:
            raise KeyboardInterrupt
        walls[task.seed] = time.perf_counter() - t
    return time.perf_counter() - t0, walls


def _plain_run(task, sc, out_dir: str) -> tuple[float, float]:
    """In the bare child: (the execute call's wall time, the run loop's wall time), s."""
    t = time.perf_counter()
    summary, _ = execute(sc, RunOptions(plant=task.plant, controller=task.controller,
                                        duration_s=task.duration_s, seed=task.seed,
                                        out_dir=Path(out_dir), record=False, report=False))
    return time.perf_counter() - t, summary["wall_time_s"]


def paired(st, tmp: Path, engine_settings: bool) -> list[dict]:
    """Phase 3 (module docstring): per task, the plain run in a bare child process, then
    the same task on a 1-worker LocalCluster; times in s."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from cosim.study.task import run_task

    setting = engine.WORKER_SETTINGS
    engine.WORKER_SETTINGS = setting if engine_settings else {}
    try:
        client, cluster = connect(1, None)
    finally:
        engine.WORKER_SETTINGS = setting
    out = []
    try:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as bare:
            for task in st.tasks:
                sc = st.scenarios[task.variant]
                plain, plain_loop_s = bare.submit(_plain_run, task, sc,
                                                  str(tmp / f"plain-{task.run_id}")).result()
                t = time.perf_counter()
                row = client.submit(run_task, task, sc, str(tmp / f"worker-{task.run_id}"),
                                    pure=False).result()
                took = time.perf_counter() - t
                assert row["status"] == "ok", row.get("error")
                out.append({"plain": plain, "plain_loop": plain_loop_s,
                            "worker_loop": row["run_wall_time_s"], "submit_to_result": took})
    finally:
        client.close()
        cluster.close()
    return out


def per_run_cost(pairs: list[dict]) -> dict:
    later = pairs[1:]
    cost = [p["submit_to_result"] - p["plain"] for p in later]
    slow = [p["worker_loop"] - p["plain_loop"] for p in later]
    return {"cost": statistics.median(cost), "slowdown": statistics.median(slow),
            "handover": statistics.median(c - s for c, s in zip(cost, slow)),
            "plain": statistics.median(p["plain"] for p in later)}


def cluster_start(workers: int) -> float:
    t0 = time.perf_counter()
    client, cluster = connect(workers, None)
    took = time.perf_counter() - t0
    client.close()
    cluster.close()
    return took


def sweep(st, tmp: Path, workers: int):
    t0 = time.perf_counter()
    res = run_study(st, tmp, workers=workers, quiet=True)
    wall = time.perf_counter() - t0
    assert res.code == 0, [r.get("error") for r in res.rows if r.get("status") != "ok"]
    return wall, res.rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=75.0)
    ap.add_argument("--no-pairs", action="store_true",
                    help="phases 1-2 only (throughput), not the per-run cost's pairs")
    args = ap.parse_args()
    if args.runs < 3:
        ap.error("--runs: at least 3 (the per-run cost is taken over tasks 2..RUNS)")
    st = study(args.runs, args.duration)
    print(f"load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain_wall, plain = plain_loop(st, tmp / "plain")
        start1 = cluster_start(1)
        wall1, _ = sweep(st, tmp / "w1", 1)
        wall2, _ = sweep(st, tmp / "w2", 2)
        costs = {} if args.no_pairs else {
            mine: per_run_cost(paired(st, tmp / f"pairs-{mine}", mine)) for mine in (False, True)}
    n = args.runs
    per_plain = statistics.median(plain.values())
    print(f"study: {n} runs of paper_13uav, ideal plant, paper controller, {args.duration:g} s; "
          f"the engine's worker settings: {engine.WORKER_SETTINGS}")
    print(f"plain in-process loop : {plain_wall:7.1f} s  {n / plain_wall:.3f} runs/s "
          f"(median run {per_plain:.2f} s)")
    print(f"sweep, 1 worker       : {wall1:7.1f} s  {n / wall1:.3f} runs/s")
    print(f"sweep, 2 workers      : {wall2:7.1f} s  {n / wall2:.3f} runs/s")
    print(f"throughput 2 / 1 workers: {wall1 / wall2:.2f}x (target >= 1.7x)")
    for mine in costs:
        c = costs[mine]
        run75 = c["plain"] * 75.0 / args.duration
        print(f"engine cost per run, {'the engine' if mine else 'Dask'}'s worker settings "
              f"(pairs 2-{n}): median {c['cost']:.3f} s = {c['cost'] / c['plain'] * 100:.1f} % "
              f"of a plain run ({c['plain']:.2f} s)"
              + (f", {c['cost'] / run75 * 100:.1f} % of a 75 s run ({run75:.1f} s: scaled by "
                 f"75 / {args.duration:g})" if args.duration != 75.0 else "")
              + " (target < 5 % of a 75 s run)")
        print(f"    hand-over median {c['handover']:.3f} s; the run's slow-down in the worker "
              f"median {c['slowdown']:.3f} s = {c['slowdown'] / c['plain'] * 100:.1f} % of the run")
    per_run = costs[True]["cost"] if costs else 0.0
    print(f"engine cost per sweep (1 worker): {wall1 - n * per_plain - n * per_run:.1f} s, of "
          f"it the cluster's start-up {start1:.1f} s"
          + ("" if costs else " (the per-run cost not measured: --no-pairs)"))
    print(f"load average after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

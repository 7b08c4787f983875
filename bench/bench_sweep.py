"""Throughput and overhead of the sweep engine (cosim.study.engine).

The same study (RUNS seeds of paper_13uav, paper controller, ideal plant,
DURATION s each) three ways, one after the other in this run:

1. a plain in-process loop of ``cosim.run.execute`` (the reference);
2. ``cosim sweep`` on a LocalCluster of 1 worker;
3. ``cosim sweep`` on a LocalCluster of 2 workers.

Prints the wall time and throughput (runs/s) of each and the ratio 2 workers /
1 worker (target >= 1.7 on a 2-core machine). The engine's cost is split in two:

* per run (the target, < 5 % of a 75 s ideal-plant run): on the 1-worker sweep, the
  time from the end of the first task to the end of the last, over the RUNS - 1 tasks
  in it, less the median plain run: scheduling, handing the task over, the worker's
  results row (its swarm metrics) and collecting it. The tasks' start and end times
  come from the rows (``task_started_unix_s``, ``task_ended_unix_s``);
* per sweep (once, whatever RUNS is): the cluster's start-up, the numba warm-up before
  the fan-out, the first task's extra time (the worker process importing the project),
  and the tail (results.parquet, study.md, study.png, closing the cluster).

The load average is printed before and after: the machine may be shared.

    python bench/bench_sweep.py [--runs 20] [--duration 75]

With a shorter ``--duration`` the overhead is also given against a 75 s run
whose wall time is the plain runs' scaled by 75 / duration.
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
from cosim.study.engine import connect, run_study  # noqa: E402 - after the sys.path insert

BASE = ROOT / "scenarios" / "paper_13uav.toml"


def study(runs: int, duration: float):
    return parse_study(f'[study]\nname = "bench"\nbase = "{BASE}"\nduration_s = {duration}\n'
                       f'[vary]\ncontrollers = ["paper"]\nseeds = {runs}\n', "bench.toml")


def plain_loop(st, tmp: Path) -> tuple[float, list[float]]:
    t0 = time.perf_counter()
    walls = []
    for task in st.tasks:
        t = time.perf_counter()
        _, code = execute(st.scenarios[task.variant], RunOptions(
            plant=task.plant, controller=task.controller, duration_s=task.duration_s,
            seed=task.seed, out_dir=tmp / task.run_id, record=False, report=False))
        if code == 130:
            raise KeyboardInterrupt
        walls.append(time.perf_counter() - t)
    return time.perf_counter() - t0, walls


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
    args = ap.parse_args()
    st = study(args.runs, args.duration)
    print(f"load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain_wall, plain_runs = plain_loop(st, tmp / "plain")
        start1 = cluster_start(1)
        wall1, rows1 = sweep(st, tmp / "w1", 1)
        wall2, _ = sweep(st, tmp / "w2", 2)
    n = args.runs
    per_plain = statistics.median(plain_runs)
    rows1 = sorted(rows1, key=lambda r: r["task_ended_unix_s"])
    span = rows1[-1]["task_ended_unix_s"] - rows1[0]["task_ended_unix_s"]
    overhead = span / (n - 1) - per_plain
    task_extra = statistics.median(r["task_time_s"] - r["run_wall_time_s"] for r in rows1)
    first_extra = rows1[0]["task_time_s"] - statistics.median(r["task_time_s"] for r in rows1)
    print(f"study: {n} runs of paper_13uav, ideal plant, paper controller, {args.duration:g} s")
    print(f"plain in-process loop : {plain_wall:7.1f} s  {n / plain_wall:.3f} runs/s "
          f"(median run {per_plain:.2f} s)")
    print(f"sweep, 1 worker       : {wall1:7.1f} s  {n / wall1:.3f} runs/s")
    print(f"sweep, 2 workers      : {wall2:7.1f} s  {n / wall2:.3f} runs/s")
    print(f"throughput 2 / 1 workers: {wall1 / wall2:.2f}x (target >= 1.7x)")
    print(f"engine cost per run (1 worker, tasks 2-{n}): {overhead:.3f} s = "
          f"{overhead / per_plain * 100:.1f} % of a plain run (target < 5 % of a 75 s run); "
          f"of it, the results row in the worker: median {task_extra:.3f} s")
    print(f"engine cost per sweep (1 worker): {wall1 - n * per_plain - n * overhead:.1f} s, of "
          f"it the cluster's start-up {start1:.1f} s and the first task's extra "
          f"{first_extra:.1f} s")
    if args.duration != 75.0:
        run75 = per_plain * 75.0 / args.duration
        print(f"  against a 75 s run (the plain runs' wall scaled by 75 / {args.duration:g}: "
              f"{run75:.1f} s): {overhead / run75 * 100:.1f} %")
    print(f"load average after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

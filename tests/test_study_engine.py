"""The sweep engine on a real Dask LocalCluster (2 workers): studies/smoke.toml.

    studies/smoke.toml ── cosim sweep --workers 2 ──► LocalCluster (2 processes)
         4 runs: seeds 1, 2 x {paper, conventional}, ideal plant, 10 s
                          │
                          ▼  DIR/results.parquet, study.md, study.png, runs/<run_id>/

A run through the sweep equals the same run made directly (cosim.run.execute).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import sweep as cli_sweep
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario
from cosim.study import load_study, parse_study
from cosim.study.engine import run_study
from cosim.study.results import read_results

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "studies" / "smoke.toml"
BASE = ROOT / "scenarios" / "paper_13uav.toml"
WAIT_S = 600.0   # an upper bound for conditions that should hold long before


def col(rows, name):
    return [r.get(name) for r in rows]


def sweep_args(*argv):
    parser = argparse.ArgumentParser()
    cli_sweep.add_parser(parser.add_subparsers())
    return parser.parse_args(["sweep", *map(str, argv)])


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    code = cli_sweep.main(sweep_args(SMOKE, "--workers", 2, "--out", out, "--quiet"))
    return out, code


def test_smoke_runs_every_run_on_two_workers(smoke):
    out, code = smoke
    assert code == 0
    df = read_results(out / "results.parquet")
    assert len(df) == 4 and col(df, "status") == ["ok"] * 4
    assert sorted(zip(col(df, "controller"), col(df, "seed"))) == \
        [("conventional", 1), ("conventional", 2), ("paper", 1), ("paper", 2)]
    assert set(col(df, "plant")) == {"ideal"} and set(col(df, "sim_time_s")) == {10.0}
    pids = set(col(df, "worker_pid"))
    assert len(pids) == 2 and os.getpid() not in pids
    for name in ("outcome", "containment_error_m", "velocity_spread_mps", "min_separation_m",
                "order_final", "safety_min", "union_min", "lambda2_norm_final",
                "t_containment_s", "t_order_s", "run_wall_time_s", "error"):
        assert name in df[0], name
    assert all(-1 <= x <= 1 for x in col(df, "order_final"))
    assert all(0 <= x <= 1 for x in col(df, "safety_min"))
    progress = json.loads((out / "progress.json").read_text())
    assert progress == {**progress, "total": 4, "done": 4, "failed": 0, "state": "finished"}
    md = (out / "study.md").read_text()
    assert "| controller | runs | success | 95 % CI |" in md
    assert (out / "study.png").stat().st_size > 10_000
    for run_id in col(df, "run_id"):
        assert (out / "runs" / run_id / "summary.json").is_file()
        assert not (out / "runs" / run_id / "recording.rrd").exists()


def _swept_summary(out: Path, row: dict) -> dict:
    return json.loads((out / "runs" / row["run_id"] / "summary.json").read_text())


def test_each_row_ran_its_own_controller(smoke):
    """The run behind each row is the row's controller, as its own summary.json says (the
    base scenario's law is paper: a task that lost its controller would run that)."""
    out, _ = smoke
    df = read_results(out / "results.parquet")
    assert {r["controller"] for r in df} == {"paper", "conventional"}
    for r in df:
        s = _swept_summary(out, r)
        assert (s["controller"], s["seed"]) == (r["controller"], r["seed"]), r["run_id"]


@pytest.mark.parametrize("controller, seed", [("paper", 2), ("conventional", 1)])
def test_a_sweep_run_equals_the_same_run_made_directly(smoke, tmp_path, controller, seed):
    """A row and its run directory are the run ``cosim run`` makes with that row's controller
    and seed: outcome, metrics and final positions to the bit (the conventional row is not
    the base scenario's law)."""
    out, _ = smoke
    df = read_results(out / "results.parquet")
    row = next(r for r in df if r["controller"] == controller and r["seed"] == seed)
    summary, code = execute(load_scenario(BASE), RunOptions(
        controller=controller, seed=seed, duration_s=10.0, out_dir=tmp_path, record=False))
    assert code == 0 and row["exit_code"] == 0
    assert row["outcome"] == summary["outcome"]
    assert row["containment_error_m"] == summary["final"]["containment_error_m"]
    assert row["velocity_spread_mps"] == summary["final"]["velocity_spread_mps"]
    assert row["min_separation_m"] == summary["min_separation_m"]
    swept = _swept_summary(out, row)
    assert swept["controller"] == summary["controller"] == controller
    assert swept["final"]["positions_m"] == summary["final"]["positions_m"]


def _md_rows(md: str) -> dict[str, list[str]]:
    """study.md's table: {first cell: the row's cells}."""
    lines = [x for x in md.splitlines() if x.startswith("| ")]
    return {c[0]: c for c in ([x.strip() for x in ln.strip().strip("|").split("|")]
                              for ln in lines)}


def test_study_md_counts_as_success_only_the_studys_outcomes(smoke):
    """Each controller's line of study.md: runs n, success k/n and the outcomes, with k
    counted here from each run's own summary.json against [study].success (contained).
    At 10 s the smoke runs are not contained (not_converged: paper_13uav's cage needs
    longer, the conventional law forms none), so a rule that counted another outcome as a
    success would show."""
    out, _ = smoke
    study = load_study(SMOKE)
    assert study.success == ("contained",)
    df = read_results(out / "results.parquet")
    outcomes = {r["run_id"]: _swept_summary(out, r)["outcome"] for r in df}
    assert not all(o in study.success for o in outcomes.values()), outcomes
    for r in df:
        assert r["outcome"] == outcomes[r["run_id"]]
        assert r["success"] == (outcomes[r["run_id"]] in study.success)
    table = _md_rows((out / "study.md").read_text())
    assert table["controller"][:3] == ["controller", "runs", "success"]
    for controller in ("paper", "conventional"):
        mine = [outcomes[r["run_id"]] for r in df if r["controller"] == controller]
        n, k = len(mine), sum(o in study.success for o in mine)
        cells = table[controller]
        assert cells[1:3] == [str(n), f"{k}/{n} ({100 * k / n:.0f} %)"], cells
        counts = {o: mine.count(o) for o in set(mine)}
        assert cells[-1] == ", ".join(f"{o} {c}" for o, c in sorted(counts.items()))


def test_resume_skips_finished_runs_and_redoes_the_rest(smoke, tmp_path):
    out, _ = smoke
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    df0 = read_results(copy / "results.parquet")
    redo = df0[1]["run_id"]
    (copy / "runs" / redo / "row.json").unlink()          # as if its worker had died
    res = run_study(load_study(SMOKE), copy, workers=1, resume=True, quiet=True)
    assert res.code == 0 and len(res.rows) == 4
    df1 = read_results(copy / "results.parquet")
    # the three finished rows are the old ones (same worker pid, same task time)
    kept = [(r["run_id"], r["worker_pid"], r["task_time_s"]) for r in df1 if r["run_id"] != redo]
    assert kept == [(r["run_id"], r["worker_pid"], r["task_time_s"])
                    for r in df0 if r["run_id"] != redo]
    new = next(r for r in df1 if r["run_id"] == redo)
    old = next(r for r in df0 if r["run_id"] == redo)
    assert new["task_time_s"] != old["task_time_s"]
    assert new["containment_error_m"] == old["containment_error_m"]
    progress = json.loads((copy / "progress.json").read_text())
    assert (progress["skipped"], progress["done"]) == (3, 1)


def test_a_refused_run_is_recorded_with_its_condition_and_the_sweep_goes_on(tmp_path):
    # [swarm].layer2 = [2, 5, 7] passes the schema, but the initial graph gives UAV 6
    # four neighbours: the run is refused in the worker (Assumption check), a result of the
    # study like an outcome (exit 0), its condition in the row and in study.md
    st = parse_study(f'[study]\nname = "f"\nbase = "{BASE}"\nduration_s = 0.5\n'
                     '[grid]\n"swarm.layer2" = [[2, 5, 7], [2, 5, 7, 10]]\n', "f.toml")
    res = run_study(st, tmp_path, workers=1, quiet=True)
    assert res.code == 0
    df = read_results(tmp_path / "results.parquet")
    assert col(df, "status") == ["refused", "ok"]
    assert "[swarm].layer2" in df[0]["error"] and df[0]["exit_code"] == 2
    assert col(df, "swarm.layer2") == ["[2, 5, 7]", "[2, 5, 7, 10]"]
    md = (tmp_path / "study.md").read_text()
    assert "| [2, 5, 7] | 0 | - | - |" in md and "| 1 (" in md


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                         # nothing listens there now
    t0 = time.monotonic()
    code = cli_sweep.main(sweep_args(SMOKE, "--scheduler", f"tcp://127.0.0.1:{port}",
                                     "--out", tmp_path / "o"))
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler" in err and "no Dask scheduler reachable" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
    print(f"unreachable scheduler reported after {took:.1f} s")


def _descendants(pid: int) -> list:
    import psutil

    return psutil.Process(pid).children(recursive=True)


def _wait_for(cond, what: str, proc=None):
    deadline = time.monotonic() + WAIT_S
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"sweep exited ({proc.returncode}) before {what}: "
                                 f"{proc.stderr.read()}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def _rows(path: Path) -> int:
    try:
        return len(read_results(path))
    except (OSError, ValueError):
        return 0


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_interrupt_keeps_finished_runs_and_leaves_no_process(tmp_path, sig, group):
    """One 1-s run and one 100000-s run on 2 workers; interrupt once the first is in.

    SIGINT goes to the sweep's whole process group (as Ctrl-C on a terminal),
    SIGTERM to the sweep process alone. The long run cannot finish first.
    """
    import psutil

    study = tmp_path / "s.toml"
    study.write_text(f'[study]\nname = "i"\nbase = "{BASE}"\n'
                     '[set]\n"sim.output_rate_hz" = 10\n'
                     '[grid]\n"scenario.duration_s" = [1.0, 100000.0]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli.sweep", str(study), "--workers",
                             "2", "--out", str(out), "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _wait_for(lambda: _rows(out / "results.parquet") >= 1, "the first row", proc)
        kids = _descendants(proc.pid)
        assert len(kids) >= 2            # the two worker processes at least
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    _, alive = psutil.wait_procs(kids, timeout=WAIT_S)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE], alive
    df = read_results(out / "results.parquet")
    assert col(df, "status") == ["ok"] and col(df, "scenario.duration_s") == [1.0]
    assert json.loads((out / "progress.json").read_text())["state"] == "interrupted"
    assert "(interrupted)" in (out / "study.md").read_text()
    assert math.isfinite(df[0]["containment_error_m"])
    # the long run was stopped, not killed with its worker: its data up to then are kept
    # (and it has no row, so --resume runs it again)
    (long_run,) = [d for d in (out / "runs").iterdir() if not (d / "row.json").exists()]
    s = json.loads((long_run / "summary.json").read_text())
    assert s["outcome"] == "interrupted" and 0 < s["sim_time_s"] < 100000.0
    assert (long_run / "telemetry.parquet").is_file()


def die_on_seed_2(task, sc, run_dir, record=False):
    """A worker function whose process dies under the task of seed 2."""
    if task.seed == 2:
        os._exit(3)
    from cosim.study.task import run_task

    return run_task(task, sc, run_dir, record)


def test_a_worker_that_dies_is_recorded_and_the_sweep_goes_on(tmp_path):
    st = parse_study(f'[study]\nname = "d"\nbase = "{BASE}"\nduration_s = 0.5\n'
                     '[vary]\nseeds = [1, 2, 3]\n', "d.toml")
    res = run_study(st, tmp_path, workers=2, quiet=True, task_fn=die_on_seed_2)
    assert res.code == 1
    df = read_results(tmp_path / "results.parquet")
    assert col(df, "seed") == [1, 2, 3]
    assert col(df, "status") == ["ok", "worker_died", "ok"]
    assert "KilledWorker" in df[1]["error"]


def test_sweep_on_an_existing_cluster_leaves_it_running(tmp_path):
    from distributed import Client, LocalCluster

    st = parse_study(f'[study]\nname = "x"\nbase = "{BASE}"\nduration_s = 0.5\n'
                     '[vary]\nseeds = [1, 2]\n', "x.toml")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        pids = set(client.run(os.getpid).values())
        res = run_study(st, tmp_path, scheduler=cluster.scheduler_address, quiet=True)
        assert res.code == 0 and col(res.rows, "status") == ["ok", "ok"]
        assert set(col(res.rows, "worker_pid")) == pids
        assert set(client.run(os.getpid).values()) == pids      # still there, unchanged

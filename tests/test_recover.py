"""A run killed by SIGKILL keeps every sample up to its last flush (its journal), and
``cosim recover`` turns the journal into a run directory that report, record and replay
read. The test waits on events (samples on disk), never on time: WAIT_S bounds a
failure only."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.config.scenario import load_scenario
from cosim.output.journal import START, STREAMS, Journal, read_journal
from cosim.output.rundir import load_run
from cosim.output.telemetry import TelemetryBuffer

from .conftest import ROOT, SCENARIOS, run_scenario

WAIT_S = 300.0      # a bound on a failure, never on the order of events
N = 13              # paper_13uav
OUTPUT_EVERY = 10   # 500 Hz control, 50 Hz output


def journal_samples(d) -> int:
    """Whole samples in the journal of ``d`` now (0 before its first flush)."""
    try:
        _, tel, sw = read_journal(d)
    except (OSError, ValueError):     # none yet, or replaced this moment (a retry)
        return 0
    return 0 if sw is None else sw.num_rows


def sigkill_once_flushed(proc, out, want: int) -> int:
    """SIGKILL ``proc`` once the journal of ``out`` holds ``want`` samples (the data
    decides, WAIT_S bounds a failure only); the samples on disk seen before the kill."""
    try:
        deadline = time.monotonic() + WAIT_S
        while (seen := journal_samples(out)) < want:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never flushed its samples"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return seen


@pytest.fixture
def killed(tmp_path):
    """paper_13uav, flushed at every sample, killed by SIGKILL once a random number of
    samples is on disk; (run directory, samples on disk before the kill)."""
    out = tmp_path / "run"
    want = random.Random(os.getpid()).randint(2, 60)
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run",
                             str(SCENARIOS / "paper_13uav.toml"), "--duration", "600",
                             "--flush-s", "0", "--out", str(out), "--no-record", "--no-report",
                             "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    seen = sigkill_once_flushed(proc, out, want)
    assert not (out / "summary.json").exists() and not (out / "telemetry.parquet").exists()
    return out, seen


def test_a_killed_run_keeps_every_flushed_sample(killed):
    out, seen = killed
    on_disk = journal_samples(out)             # the journal, read after the kill
    assert on_disk >= seen
    assert main(["recover", str(out), "--quiet"]) == 0
    tel = pq.read_table(out / "telemetry.parquet")
    sw = pq.read_table(out / "swarm.parquet")
    # the sample counter: every output sample from t = 0, none missing, none doubled
    steps = sw.column("step").to_numpy()
    assert len(steps) == on_disk
    assert np.array_equal(steps, np.arange(on_disk) * OUTPUT_EVERY)
    assert np.array_equal(tel.column("step").to_numpy(), np.repeat(steps, N))
    assert np.array_equal(tel.column("agent").to_numpy(), np.tile(np.arange(N), on_disk))
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "killed" and s["error"].startswith("killed")
    assert s["sim_time_s"] == pytest.approx(steps[-1] / 500.0)
    assert s["outcome_estimate"] in ("contained", "not_converged", "escaped")
    assert not list(out.glob("*.arrows")) and not (out / START).exists()
    summary, arrays = load_run(out)       # a run directory like any other
    assert arrays["pos_m"].shape == (on_disk, N, 2)
    assert np.array_equal(arrays["pos_m"][-1], np.asarray(summary["final"]["positions_m"]))
    assert main(["record", str(out), "--quiet"]) == 0
    assert (out / "recording.rrd").is_file()


def test_a_killed_runs_directory_is_not_taken_for_another_run(killed, capsys):
    """Another command is refused (the journal is kept for cosim recover); the same
    command again (a sweep's retry of its task) replaces it."""
    out, _ = killed
    assert main(["report", str(out), "--quiet"]) == 2
    assert f"cosim recover {out}" in capsys.readouterr().err
    code = main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(out), "--quiet",
                 "--duration", "0.2", "--no-record", "--no-report"])
    assert code == 2 and f"cosim recover {out}" in capsys.readouterr().err
    assert (out / START).is_file()
    same = json.loads((out / START).read_text())
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), out, duration_s=600.0,
                     record=False, flush_s=0.0, stop=_stopped_at_once())
    assert s["exit_code"] == 130 or s["outcome"] == "interrupted"
    assert json.loads((out / "summary.json").read_text())["run_id"] != same["run_id"]
    assert not (out / START).exists()


def _stopped_at_once():
    """A stop request already made: the run ends at its first sample (no wall time)."""
    from cosim.loop.runloop import StopRequest

    stop = StopRequest()
    stop.request(None)
    return stop


def _start():
    return {"n_agents": 2, "run_id": "r"}


def test_a_batch_cut_short_leaves_the_journal_readable(tmp_path):
    tel = TelemetryBuffer(2, 2, np.array([1, 2]))
    j = Journal(tmp_path, _start(), flush_s=0.0)
    tel.journal = j
    for k in range(3):                   # three samples, one batch each
        tel.add(k, 0.1 * k, np.full((2, 2), k), np.ones((2, 2)), np.zeros((2, 2)), {},
                {"H": float(k)})
    j.close(remove=False)
    assert j.batches == 3
    path = tmp_path / STREAMS[0]
    whole = path.read_bytes()
    path.write_bytes(whole[:-40])        # the last batch half written (and no end marker)
    _, t, sw = read_journal(tmp_path)
    assert t.column("step").to_pylist() == [0, 0, 1, 1]
    assert sw.column("step").to_pylist() == [0, 1]   # the shorter stream decides
    path.write_bytes(whole[:7])          # not even the schema
    assert read_journal(tmp_path)[1] is None


def test_the_journal_is_written_at_most_flush_s_apart(tmp_path, monkeypatch):
    """The first sample at once, then the first one flush_s after the last flush (a
    clock of its own: no wall time in the test)."""
    import cosim.output.journal as journal

    now = [0.0]
    monkeypatch.setattr(journal.time, "monotonic", lambda: now[0])
    tel = TelemetryBuffer(2, 2, np.array([1, 2]))
    j = Journal(tmp_path, _start(), flush_s=5.0)
    tel.journal = j
    written = []
    for k in range(12):
        tel.add(k, 0.1 * k, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), {}, {})
        written.append(j.done)
        now[0] += 1.0
    j.close(remove=False)
    assert written == [1, 1, 1, 1, 1, 6, 6, 6, 6, 6, 11, 11]


def test_a_run_that_ends_leaves_no_journal_and_nothing_to_recover(tmp_path, capsys):
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path, duration_s=0.2,
                     record=False)
    assert s["exit_code"] == 0
    assert not list(tmp_path.glob("*.arrows")) and not (tmp_path / START).exists()
    assert main(["recover", str(tmp_path)]) == 2
    assert "nothing to recover" in capsys.readouterr().err


def test_a_sweep_killed_with_its_workers_keeps_the_runs_samples(tmp_path):
    """A sweep's process group killed by SIGKILL (a node pre-empted) while a worker runs:
    that run's journal holds its samples up to the last flush, and recover makes them its
    outputs."""
    import psutil

    study = tmp_path / "s.toml"
    base = SCENARIOS / "paper_13uav.toml"
    study.write_text(f'[study]\nname = "k"\nbase = "{base}"\n'
                     '[set]\n"sim.output_rate_hz" = 10\n'
                     '[grid]\n"scenario.duration_s" = [100000.0]\n')
    out = tmp_path / "out"
    want = random.Random(os.getpid()).randint(1, 2)   # the first flush, or the next one
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli.sweep", str(study), "--workers",
                             "1", "--out", str(out), "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while not [d for d in (out / "runs").glob("*") if journal_samples(d) >= want]:
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, "the sweep's run never flushed its samples"
            time.sleep(0.05)
        kids = psutil.Process(proc.pid).children(recursive=True)
        assert kids                      # the worker (and its nanny) at least
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    _, alive = psutil.wait_procs(kids, timeout=WAIT_S)    # none left running the run
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE], alive
    (run,) = [d for d in (out / "runs").iterdir() if (d / START).is_file()]
    on_disk = journal_samples(run)
    assert on_disk >= want and not (run / "summary.json").exists()
    assert main(["recover", str(run), "--quiet"]) == 0
    steps = pq.read_table(run / "swarm.parquet").column("step").to_numpy()
    assert np.array_equal(steps, np.arange(on_disk) * 50)     # 500 Hz control, 10 Hz output
    assert json.loads((run / "summary.json").read_text())["outcome"] == "killed"


def _running_the_run(sweep_pid: int, run):
    """The sweep's process that has ``run``'s journal open (the worker running it), or
    None."""
    import psutil

    want = str(run / STREAMS[0])
    for p in psutil.Process(sweep_pid).children(recursive=True):
        try:
            if any(f.path == want for f in p.open_files()):
                return p
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return None


def _attempt(run, not_id: str | None, want: int) -> str | None:
    """The run id of the attempt whose journal in ``run`` holds ``want`` samples, if it
    is not ``not_id`` (a retry replaces the killed attempt's journal)."""
    if journal_samples(run) < want:
        return None
    try:
        rid = json.loads((run / START).read_text())["run_id"]
    except (OSError, ValueError):
        return None
    return rid if rid != not_id else None


def test_a_sweep_worker_killed_twice_is_a_row_and_its_run_recovers(tmp_path):
    """The worker running a sweep's run SIGKILLed (the OOM killer takes one process) once
    a seeded random number of samples is on disk: the task is retried on a new worker,
    whose attempt replaces the journal; killed again, the task is a worker_died row and the
    sweep ends. The second attempt's journal holds every sample it flushed: recover gives
    killed, steps contiguous from 0 (none of the first attempt's)."""
    study = tmp_path / "s.toml"
    base = SCENARIOS / "paper_13uav.toml"
    study.write_text(f'[study]\nname = "w"\nbase = "{base}"\n'
                     '[set]\n"sim.output_rate_hz" = 10\n'
                     '[grid]\n"scenario.duration_s" = [100000.0]\n')
    out = tmp_path / "out"
    rng = random.Random(os.getpid())
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli.sweep", str(study), "--workers",
                             "1", "--out", str(out), "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    ids: list[str] = []
    try:
        deadline = time.monotonic() + WAIT_S
        for _ in range(2):
            want = rng.randint(1, 2)     # the first flush, or the next one
            while True:
                runs = [d for d in (out / "runs").glob("*") if (d / START).is_file()]
                rid = _attempt(runs[0], ids[-1] if ids else None, want) if runs else None
                worker = _running_the_run(proc.pid, runs[0]) if rid else None
                if worker is not None:
                    break
                assert proc.poll() is None, proc.communicate()[0]
                assert time.monotonic() < deadline, "the sweep's run never flushed samples"
                time.sleep(0.05)
            ids.append(rid)
            worker.send_signal(signal.SIGKILL)
            worker.wait(timeout=WAIT_S)
        output, _ = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert ids[0] != ids[1]
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["worker_died"], output
    (run,) = runs
    on_disk = journal_samples(run)
    assert json.loads((run / START).read_text())["run_id"] == ids[1]
    assert main(["recover", str(run), "--quiet"]) == 0
    s = json.loads((run / "summary.json").read_text())
    assert s["outcome"] == "killed" and s["run_id"] == ids[1]
    steps = pq.read_table(run / "swarm.parquet").column("step").to_numpy()
    assert len(steps) == on_disk
    assert np.array_equal(steps, np.arange(on_disk) * 50)     # 500 Hz control, 10 Hz output
    tel = pq.read_table(run / "telemetry.parquet", columns=["step"]).column("step")
    assert np.array_equal(tel.to_numpy(), np.repeat(steps, N))

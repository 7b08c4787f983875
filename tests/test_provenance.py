"""Provenance: summary.json says what made a run, and ``cosim rerun`` runs it again from
the summary alone (the scenario file gone, another working directory), to the bit."""
from __future__ import annotations

import json
import shutil
import subprocess
from importlib import metadata
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.config.scenario import apply_overrides, load_scenario, parse_scenario
from cosim.output.provenance import DISTRIBUTION, checkout_state, git_state

from .conftest import ROOT, SCENARIOS

DURATION_S = 3.0
SETS = ["malicious.k_r=90", "sim.delay_steps=2", "flight.physics_rate_hz=500"]
RUN = ["--plant", "pointmass", "--controller", "conventional", "--seed", "7",
       "--duration", str(DURATION_S), "--no-record", "--no-report", "--quiet"]


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """A run of a copy of paper_13uav.toml (options and overrides not its defaults); the
    copy is deleted afterwards."""
    work = tmp_path_factory.mktemp("orig")
    scenario = work / "mine.toml"
    shutil.copy(SCENARIOS / "paper_13uav.toml", scenario)
    out = work / "run"
    args = ["run", str(scenario), "--out", str(out), *RUN]
    for s in SETS:
        args += ["--set", s]
    assert main(args) == 0
    scenario.unlink()
    return out


def _summary(d: Path) -> dict:
    return json.loads((d / "summary.json").read_text())


def _table(path: Path):
    return pq.read_table(path).replace_schema_metadata(None)


def _same_bits(a, b) -> bool:
    """The same columns, types and bytes (a NaN equals itself: H without an estimator)."""
    return a.schema == b.schema and a.num_rows == b.num_rows and all(
        a.column(n).to_numpy().tobytes() == b.column(n).to_numpy().tobytes()
        for n in a.column_names)


def test_summary_records_versions_commit_and_the_scenario(original):
    s = _summary(original)
    assert s["cosim_version"] == metadata.version(DISTRIBUTION)
    assert set(s["versions"]) == {"python", "numpy", "jsbsim", "pymavlink", "rerun"}
    assert s["versions"]["numpy"] == metadata.version("numpy")
    commit, dirty = git_state()
    assert (s["git_commit"], s["git_dirty"]) == (commit, dirty)
    sc = apply_overrides(load_scenario(SCENARIOS / "paper_13uav.toml"), SETS)
    assert parse_scenario(s["scenario_text"]).sections == sc.sections
    assert s["schema_version"] == 1 and s["allow_assumption_violations"] is False


def test_git_commit_is_the_checkouts():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not run from a git checkout")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert git_state()[0] == head and isinstance(git_state()[1], bool)


def test_a_commit_only_for_a_checkouts_top_and_what_makes_it_dirty(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("git is not installed")

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c",
                        "user.email=t@example.org", *args], check=True, capture_output=True)

    assert checkout_state(tmp_path) == (None, None)          # not a checkout
    (tmp_path / "pyproject.toml").write_text("[project]\n")
    (tmp_path / "cosim").mkdir()
    (tmp_path / "cosim" / "a.py").write_text("x = 1\n")
    assert checkout_state(tmp_path) == (None, None)          # not a git work tree
    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "one")
    commit, dirty = checkout_state(tmp_path)
    assert len(commit) == 40 and dirty is False
    (tmp_path / "notes.txt").write_text("scratch\n")         # untracked, not code: clean
    assert checkout_state(tmp_path) == (commit, False)
    (tmp_path / "cosim" / "b.py").write_text("y = 2\n")      # new code: dirty
    assert checkout_state(tmp_path) == (commit, True)
    (tmp_path / "cosim" / "b.py").unlink()
    (tmp_path / "cosim" / "a.py").write_text("x = 2\n")      # a tracked file changed
    assert checkout_state(tmp_path) == (commit, True)
    sub = tmp_path / "inner"                                  # below the top: not cosim's
    sub.mkdir()
    (sub / "pyproject.toml").write_text("[project]\n")
    assert checkout_state(sub) == (None, None)


def test_version_option(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith(f"cosim {metadata.version(DISTRIBUTION)}")


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")))
def test_the_resolved_scenario_reads_back_the_same(name):
    sc = load_scenario(SCENARIOS / name)
    back = parse_scenario(sc.resolved_toml())
    assert back.sections == sc.sections
    assert back.malicious_agents() == sc.malicious_agents()


def test_rerun_gives_the_same_telemetry_to_the_bit(original, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # another working directory; the scenario file is gone
    again = tmp_path / "again"
    assert main(["rerun", str(original), "--out", str(again), "--quiet", "--no-record",
                 "--no-report"]) == 0
    for name in ("telemetry.parquet", "swarm.parquet"):
        a, b = _table(original / name), _table(again / name)
        assert a.num_rows > 0 and _same_bits(a, b), name
    s, r = _summary(original), _summary(again)
    for key in ("plant", "controller", "seed", "duration_s", "overrides", "transport",
                "scenario_text", "outcome", "final", "delay_steps"):
        assert r[key] == s[key], key
    assert (r["plant"], r["controller"], r["seed"], r["overrides"]) == (
        "pointmass", "conventional", 7, SETS)
    assert r["run_id"] != s["run_id"]


def test_rerun_defaults_to_a_directory_next_to_the_run(original, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(original, run)
    assert main(["rerun", str(run), "--quiet", "--no-record", "--no-report"]) == 0
    assert _same_bits(_table(run / "telemetry.parquet"),
                      _table(tmp_path / "run-rerun" / "telemetry.parquet"))


@pytest.mark.parametrize("edit, says", [
    (lambda s: s.pop("schema_version"), "no schema_version"),
    (lambda s: s.update(schema_version=99), "schema_version 99"),
    (lambda s: s.pop("scenario_text"), "no scenario_text"),
    (lambda s: s.update(transport="udp"), "--transport udp run cannot be run again"),
])
def test_rerun_refuses_in_one_line(original, tmp_path, capsys, edit, says):
    run = tmp_path / "run"
    shutil.copytree(original, run)
    s = _summary(run)
    edit(s)
    (run / "summary.json").write_text(json.dumps(s))
    assert main(["rerun", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err
    assert not (tmp_path / "run-rerun").exists()


def test_rerun_never_replaces_the_run_it_repeats(original, capsys):
    before = (original / "telemetry.parquet").read_bytes()
    assert main(["rerun", str(original), "--out", str(original / "."), "--quiet"]) == 2
    assert "is the run being repeated" in capsys.readouterr().err
    assert (original / "telemetry.parquet").read_bytes() == before


def test_rerun_of_a_directory_without_a_summary(tmp_path, capsys):
    assert main(["rerun", str(tmp_path)]) == 2
    assert "no summary.json" in capsys.readouterr().err


def test_a_jsbsim_run_reruns_to_the_bit(tmp_path):
    """The aircraft plant too (JSBSim, the flight computer): the same options, the same
    telemetry, plant extras included."""
    pytest.importorskip("jsbsim")
    run, again = tmp_path / "run", tmp_path / "again"
    assert main(["run", str(SCENARIOS / "flight_13uav.toml"), "--plant", "jsbsim",
                 "--duration", "0.5", "--out", str(run), "--no-record", "--no-report",
                 "--quiet"]) == 0
    assert main(["rerun", str(run), "--out", str(again), "--no-record", "--no-report",
                 "--quiet"]) == 0
    a, b = _table(run / "telemetry.parquet"), _table(again / "telemetry.parquet")
    assert "roll_rad" in a.column_names and _same_bits(a, b)
    assert _same_bits(_table(run / "swarm.parquet"), _table(again / "swarm.parquet"))

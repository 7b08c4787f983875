"""Bad input is one line naming the key (exit 2, nothing created); overrides; run directories.

Each case of issue "Robustness" that gave a traceback, a silently wrong run or an
empty directory, run in process through ``cosim.cli.main``.
"""
from __future__ import annotations

import json

import pytest

from cosim.cli import main
from cosim.errors import ScenarioError
from cosim.run import RunOptions, default_out_dir
from cosim.config.scenario import apply_overrides, load_scenario, parse_scenario

from .conftest import SCENARIOS

PAPER = str(SCENARIOS / "paper_13uav.toml")
TEXT = (SCENARIOS / "paper_13uav.toml").read_text()


def _refused(capsys, argv, key: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert key in err, err
    return err


@pytest.mark.parametrize("args, key", [
    (["--set", "swarm.potential_E=nan"], "[swarm].potential_E must be finite"),
    (["--set", "outcome.divergence_speed_mps=nan"], "[outcome].divergence_speed_mps"),
    (["--set", "outcome.divergence_speed_mps=inf"], "[outcome].divergence_speed_mps"),
    (["--set", "initial.speed_range_mps=[nan, 35]"], "[initial].speed_range_mps[0] must be"),
    (["--set", "layer2.H_bar=-1"], "[layer2].H_bar must be > 0"),
    (["--set", "layer3.switch_width_mps=0"], "[layer3].switch_width_mps must be > 0"),
    (["--set", 'swarm.layer2=[2, "5", 7, 10]'], "[swarm].layer2[1]: expected an integer"),
    (["--set", "swarm.layer2=[2, 5, 7, 99]"], "[swarm].layer2"),
    (["--set", "swarm.layer2=[]"], "[swarm].layer2"),
    (["--set", "malicious.k_r=-inf"], "[malicious].k_r must be finite"),
    (["--set", "estimator.k_hat0=[1, 1]"], "[estimator].k_hat0: expected 3 numbers"),
    # paper_13uav: dt = 2 ms, max eig(Gamma) = 1e5, so sigma must stay below 0.005 1/s
    (["--set", "estimator.leakage_per_s=1e300"], "[estimator].leakage_per_s: 1e+300 1/s is too"),
    (["--set", "estimator.leakage_per_s=0.5"], "dt sigma max eig(Gamma) = 1 must be < 1"),
    (["--set", "sim.control_rate_hz=0"], "[sim].control_rate_hz must be"),
    (["--set", "scenario.seed=-1"], "[scenario].seed must be >= 0"),
    (["--set", "malicious.k_x=1"], "unknown key [malicious].k_x"),
    (["--set", "malicious=1"], "expected section.key=VALUE"),
    (["--seed", "-1"], "--seed: [scenario].seed must be >= 0"),
    (["--duration", "nan"], "--duration: [scenario].duration_s must be finite"),
    (["--duration", "inf"], "--duration: [scenario].duration_s must be finite"),
    (["--duration", "-1"], "--duration: [scenario].duration_s must be in (0, 100000]"),
    (["--duration", "1e-9"], "at least one control period"),
])
def test_bad_values_are_one_line_exit_2_and_nothing_is_created(tmp_path, capsys, args, key):
    out = tmp_path / "o"
    _refused(capsys, ["run", PAPER, "--out", str(out), "--quiet", *args], key)
    assert not out.exists()


@pytest.mark.parametrize("edit, key", [
    (("[  28.559,    5.036]", "[  nan,    5.036]"), "[initial].positions_m[0][0] must be"),
    (("[  28.559,    5.036]", "[  inf,    5.036]"), "[initial].positions_m[0][0] must be"),
    (("H_bar = \"auto\"", "H_bar = -1.0"), "[layer2].H_bar must be > 0"),
    (("switch_width_mps = 0.05", "switch_width_mps = 0"), "[layer3].switch_width_mps"),
    (("layer2 = [2, 5, 7, 10]", 'layer2 = [2, 5, "7", 10]'), "[swarm].layer2[2]"),
    (("potential_E = 10000.0", "potential_E = nan"), "[swarm].potential_E must be finite"),
    (("duration_s = 75.0", "duration_s = 1e-9"), "[scenario].duration_s must be at least"),
])
def test_bad_file_values_are_refused(tmp_path, capsys, edit, key):
    src = tmp_path / "bad.toml"
    assert edit[0] in TEXT
    src.write_text(TEXT.replace(*edit, 1))
    out = tmp_path / "o"
    _refused(capsys, ["run", str(src), "--out", str(out)], key)
    assert not out.exists()


def test_non_utf8_scenario_is_one_line(tmp_path, capsys):
    src = tmp_path / "latin1.toml"
    src.write_bytes(TEXT.replace("CHOICE", "CHOIX \xe9").encode("latin-1"))
    _refused(capsys, ["run", str(src), "--out", str(tmp_path / "o")], "not a UTF-8 text file")
    assert not (tmp_path / "o").exists()


def test_out_an_existing_file_or_an_impossible_path(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("keep me")
    _refused(capsys, ["run", PAPER, "--out", str(f), "--duration", "0.1"], "is a file")
    assert f.read_text() == "keep me"
    _refused(capsys, ["run", PAPER, "--out", str(f / "sub"), "--duration", "0.1"],
             "cannot create the directory")


def test_divergence_guard_cannot_be_switched_off_by_nan():
    """The literal controller diverges at 0.18 s; a NaN threshold would report 'escaped'."""
    with pytest.raises(ScenarioError, match=r"\[outcome\]\.divergence_speed_mps must be finite"):
        parse_scenario(TEXT.replace("divergence_speed_mps = 10000.0",
                                    "divergence_speed_mps = nan"))


# --- --set / apply_overrides ---------------------------------------------------------

def test_apply_overrides_strings_and_mapping_agree():
    sc = load_scenario(PAPER)
    a = apply_overrides(sc, ["malicious.k_r=100", "initial.speed_range_mps=[28, 30]"])
    b = apply_overrides(TEXT, {"malicious.k_r": 100, "initial.speed_range_mps": [28, 30]})
    assert a["malicious"]["k_r"] == 100.0 and a["initial"]["speed_range_mps"] == [28.0, 30.0]
    assert a.sections == b.sections
    assert a.overrides == ["malicious.k_r=100", "initial.speed_range_mps=[28, 30]"]
    assert sc["malicious"]["k_r"] == 450000.0 and sc.overrides == []   # sc unchanged
    c = apply_overrides(a, ["malicious.k_r=5.5"])                       # later wins
    assert c["malicious"]["k_r"] == 5.5 and len(c.overrides) == 3


def test_override_error_names_the_key_and_the_override():
    with pytest.raises(ScenarioError) as info:
        apply_overrides(TEXT, ["layer2.cage_radius_m=30"])
    msg = str(info.value)
    assert "[layer2].cage_radius_m must be in (0, R)" in msg and "--set layer2.cage_radius_m" in msg


def test_run_records_the_overrides_and_applies_them(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", PAPER, "--duration", "0.1", "--no-record", "--no-report", "--quiet",
                 "--out", str(out), "--set", "outcome.containment_tol_m=50",
                 "--set", "outcome.velocity_spread_tol_mps=100", "--set", "scenario.seed=3"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["overrides"] == ["outcome.containment_tol_m=50",
                              "outcome.velocity_spread_tol_mps=100", "scenario.seed=3"]
    assert s["seed"] == 3
    assert s["outcome"] == "contained"   # only with the loose tolerances at t = 0.1 s


# --- run directories -------------------------------------------------------------------

def test_default_directory_names_what_differs():
    sc = load_scenario(PAPER)
    base = default_out_dir(sc, RunOptions())
    assert base.name == "paper_13uav-paper-ideal-seed1"
    assert default_out_dir(sc, RunOptions(duration_s=75.0)) == base
    assert default_out_dir(sc, RunOptions(duration_s=2.0)).name == base.name + "-2s"
    assert default_out_dir(sc, RunOptions(transport="udp")).name == base.name + "-udp"
    o1 = default_out_dir(apply_overrides(sc, ["malicious.k_r=100"]), RunOptions())
    o2 = default_out_dir(apply_overrides(sc, ["malicious.k_r=200"]), RunOptions())
    assert o1.name.startswith(base.name + "-set") and o1 != o2


def test_a_directory_holding_another_run_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "o"
    common = ["run", PAPER, "--quiet", "--out", str(out), "--no-report"]
    assert main([*common, "--duration", "0.1"]) == 0
    first = json.loads((out / "summary.json").read_text())
    assert (out / "recording.rrd").is_file() and first["run_id"]
    (out / "notes.txt").write_text("mine")
    # the same command again: replaced without asking
    assert main([*common, "--duration", "0.1"]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["run_id"] != first["run_id"]
    # another command: refused, nothing touched
    _refused(capsys, [*common, "--duration", "0.2", "--no-record"], "holds another run")
    assert json.loads((out / "summary.json").read_text())["run_id"] == again["run_id"]
    # --overwrite: the old run's outputs go (its recording too), other files stay
    assert main([*common, "--duration", "0.2", "--no-record", "--overwrite"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["duration_s"] == 0.2 and not (out / "recording.rrd").exists()
    assert (out / "notes.txt").read_text() == "mine"


def test_a_directory_of_other_files_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "data.csv").write_text("1,2\n")
    _refused(capsys, ["run", PAPER, "--quiet", "--out", str(out), "--duration", "0.1"],
             "not empty and not a run")
    assert sorted(p.name for p in out.iterdir()) == ["data.csv"]


def test_telemetry_carries_the_run_id_and_a_mixed_directory_is_refused(tmp_path, capsys):
    import shutil

    import pyarrow.parquet as pq

    a, b = tmp_path / "a", tmp_path / "b"
    for d, dur in ((a, "0.1"), (b, "0.2")):
        assert main(["run", PAPER, "--duration", dur, "--no-record", "--no-report", "--quiet",
                     "--out", str(d)]) == 0
    rid = json.loads((a / "summary.json").read_text())["run_id"]
    for name in ("telemetry.parquet", "swarm.parquet"):
        assert pq.read_schema(a / name).metadata[b"run_id"].decode() == rid
    shutil.copy(b / "telemetry.parquet", a / "telemetry.parquet")   # another run's data
    assert main(["report", str(a)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mixes two runs" in err


def test_stdout_closed_by_its_reader_is_no_traceback_and_the_run_is_kept(tmp_path):
    """`cosim run ... | head -3`: the reader leaves before the summary is printed."""
    import subprocess
    import sys

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", PAPER, "--duration", "0.1",
                             "--no-record", "--no-report", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                 # no reader left: the first print is a broken pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 1
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == pytest.approx(0.1)

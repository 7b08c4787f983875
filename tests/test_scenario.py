"""Scenario files are validated on load: errors name the key; assumptions are checked."""
import re
import subprocess
import sys

import pytest

from cosim.errors import ScenarioError
from cosim.config.initial import initial_state
from cosim.config.scenario import apply_overrides, load_scenario, parse_scenario

from .conftest import SCENARIOS, edited, with_first_gamma

TEXT = (SCENARIOS / "paper_13uav.toml").read_text()


def test_shipped_scenarios_load():
    for path in SCENARIOS.glob("*.toml"):
        load_scenario(path)


def test_wrong_type_names_the_key():
    with pytest.raises(ScenarioError, match=r"\[layer2\]\.kappa_v: expected a number, got str"):
        parse_scenario(TEXT.replace("kappa_v = 6.0", 'kappa_v = "six"'))


def test_missing_key_names_the_key():
    with pytest.raises(ScenarioError, match=r"\[malicious\]\.k_r: missing required key"):
        parse_scenario(TEXT.replace("k_r = 450000.0", ""))


def test_unknown_key_names_the_key():
    with pytest.raises(ScenarioError, match=r"unknown key \[swarm\]\.sensing_radius\b"):
        parse_scenario(TEXT.replace("sensing_radius_m =", "sensing_radius ="))


def test_unknown_section_and_bad_choice_are_refused():
    with pytest.raises(ScenarioError, match=r"unknown section \[layer4\]"):
        parse_scenario(TEXT + "\n[layer4]\nx = 1\n")
    with pytest.raises(ScenarioError, match=r"\[estimator\]\.sign: must be one of"):
        parse_scenario(TEXT.replace('sign = "proof"', 'sign = "flipped"'))


def test_wrong_number_of_positions_is_refused():
    with pytest.raises(ScenarioError, match=r"\[initial\]\.positions_m: expected 13 rows"):
        parse_scenario(TEXT.replace("  [  25.394,  -17.781],  # 12 Layer 3\n", ""))


def test_assumption_4_violation_names_agents():
    # push UAV 10 out to 14 m: it stays a neighbour of 6 but is too far from 5.
    sc = edited("paper_13uav.toml", malicious_position='"given"')
    text = (SCENARIOS / "paper_13uav.toml").read_text().replace(
        "[   5.000,   -8.660],  # 10", "[   8.000,  -13.856],  # 10")
    sc = parse_scenario(text)
    with pytest.raises(ScenarioError, match=r"Assumption 4 violated.*\(5, 10\)"):
        initial_state(sc, 1)
    st = initial_state(sc, 1, allow_violations=True)
    assert any("Assumption 4" in v for v in st.violations)


def test_assumption_3_violation_names_the_malicious_agent():
    text = TEXT
    for old, new in (("[   9.093,    5.250],  # 2", "[  40.000,   40.000],  # 2"),
                     ("[  -6.596,    9.420],  # 5", "[  -40.00,   40.000],  # 5"),
                     ("[ -10.239,   -7.170],  # 7", "[  -40.00,  -40.000],  # 7")):
        text = text.replace(old, new)
    sc = parse_scenario(text.replace("layer2 = [2, 5, 7, 10]", "layer2 = [10]"))
    with pytest.raises(ScenarioError, match=r"Assumption 3 violated: malicious agent 6 has 1"):
        initial_state(sc, 1)


def test_same_seed_same_initial_state_and_seed_changes_it():
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    a, b, c = initial_state(sc, 7), initial_state(sc, 7), initial_state(sc, 8)
    assert (a.vel_mps == b.vel_mps).all()
    assert not (a.vel_mps == c.vel_mps).all()
    assert ((a.speed_mps > 27) & (a.speed_mps < 35)).all()


def test_cli_bad_scenario_exits_nonzero_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(TEXT.replace("kappa_x = 2.0", "kappa_x = true"))
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "[layer2].kappa_x" in lines[0]


def test_cli_numerical_blow_up_exits_nonzero_and_keeps_outputs(tmp_path):
    """The printed estimator sign throws UAV 6 out at km/s; with a 200 m/s
    divergence threshold the run stops as "diverged", and writes what it had."""
    import json

    import pyarrow.parquet as pq

    src = tmp_path / "blowup.toml"
    src.write_text(with_first_gamma(TEXT).replace('sign = "proof"', 'sign = "printed"')
                   .replace("divergence_speed_mps = 10000.0", "divergence_speed_mps = 200.0"))
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(src), "--out", str(out),
                        "--duration", "5", "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "divergence_speed_mps" in lines[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "diverged" and 0 < s["sim_time_s"] < 5.0
    t = pq.read_table(out / "telemetry.parquet")
    assert t.num_rows > 0 and max(t.column("t_s").to_pylist()) <= s["sim_time_s"]


def test_gamma_may_be_a_full_positive_definite_matrix():
    full, n = re.subn(r"(?m)^gamma_diag = .*$",
                      "gamma_matrix = [[0.1, 0.01, 0.0], [0.01, 0.1, 0.0], [0.0, 0.0, 1.0e5]]",
                      TEXT)
    assert n == 1
    cfg = parse_scenario(full).flocking_config()
    assert cfg.estimator.gamma[0, 1] == 0.01 and cfg.estimator.gamma[2, 2] == 1.0e5
    indefinite = full.replace("[0.01, 0.1, 0.0]", "[0.01, -0.1, 0.0]")
    with pytest.raises(ScenarioError, match=r"\[estimator\].*positive definite"):
        parse_scenario(indefinite)
    with pytest.raises(ScenarioError, match=r"exactly one of gamma_diag"):
        parse_scenario(re.sub(r"(?m)^gamma_diag = .*$", "", TEXT))


def test_altitude_tolerance_must_be_positive():
    flight = (SCENARIOS / "flight_13uav.toml").read_text()
    assert "altitude_tol_m = 10.0" in flight
    with pytest.raises(ScenarioError, match=r"\[outcome\]\.altitude_tol_m must be > 0"):
        parse_scenario(flight.replace("altitude_tol_m = 10.0", "altitude_tol_m = -1.0"))
    with pytest.raises(ScenarioError, match=r"\[outcome\]\.altitude_tol_m: expected a number"):
        parse_scenario(flight.replace("altitude_tol_m = 10.0", 'altitude_tol_m = "ten"'))


def test_a_section_is_read_as_a_typed_view_with_its_defaults():
    """sc.sim.delay_steps: every section of the schema as a read-only view, its defaults
    filled in also where the file has no such section; a wrong key names the right ones."""
    from cosim.config.scenario import SCHEMA, SectionView, defaults

    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    assert sc.sim.delay_steps == sc["sim"]["delay_steps"] == 0
    assert sc.swarm.sensing_radius_m == sc.R_m
    assert dict(sc.outcome) == sc["outcome"]
    assert sc["wmsr"] is None and dict(sc.wmsr) == defaults("wmsr")
    assert all(isinstance(getattr(sc, name), SectionView) for name in SCHEMA)
    with pytest.raises(AttributeError, match=r"\[sim\] has no key 'delay'.*delay_steps"):
        _ = sc.sim.delay
    with pytest.raises(AttributeError, match="read only"):
        sc.sim.delay_steps = 3
    assert apply_overrides(sc, ["sim.delay_steps=2"]).sim.delay_steps == 2
    import copy
    import pickle

    for view in (copy.deepcopy(sc.outcome), pickle.loads(pickle.dumps(sc.outcome))):
        assert dict(view) == sc["outcome"]   # a copy (a Dask task's) reads the same

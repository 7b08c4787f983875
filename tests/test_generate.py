"""Generated scenarios (cosim.config.generate, ``cosim generate``).

Each layout, for several N and seeds, is checked against Assumptions 2-4 with the
distances and the graph recomputed here (not with the project's checks), then loaded
with cosim.config.scenario.load_scenario; a generated 20-UAV swarm is run for 2 s.
"""
from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

import cosim.cli
from cosim.config.generate import LAYOUTS, MAX_N, generate
from cosim.run import RunOptions, execute
from cosim.config.initial import initial_state
from cosim.config.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_13uav.toml"
FLIGHT = ROOT / "scenarios" / "flight_13uav.toml"


def _connected(adj: np.ndarray) -> bool:
    seen, stack = {0}, [0]
    while stack:
        i = stack.pop()
        for j in np.flatnonzero(adj[i]):
            if int(j) not in seen:
                seen.add(int(j))
                stack.append(int(j))
    return len(seen) == adj.shape[0]


def _check_assumptions(raw: dict) -> None:
    """Assumptions 2-4 and the Layer-3 clearance, from the file's numbers alone."""
    pos = np.asarray(raw["initial"]["positions_m"], dtype=float)
    R = raw["swarm"]["sensing_radius_m"]
    i_f = raw["swarm"]["malicious"]
    d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    adj = (d < R) & ~np.eye(len(pos), dtype=bool)
    normal = [i for i in range(len(pos)) if i != i_f]
    assert _connected(adj[np.ix_(normal, normal)]), "Assumption 2: G' not connected"
    nbrs = np.flatnonzero(adj[i_f])
    assert len(nbrs) >= 2, "Assumption 3"
    assert all(adj[a, b] for a in nbrs for b in nbrs if a != b), "Assumption 4"
    assert sorted(raw["swarm"]["layer2"]) == nbrs.tolist()
    layer3 = [i for i in normal if i not in nbrs]
    assert np.all(d[i_f, layer3] >= R), "a Layer-3 agent inside the malicious agent's disc"
    off = d[~np.eye(len(pos), dtype=bool)]
    assert off.min() > raw["outcome"]["collision_distance_m"]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("n", [5, 13, 57])
@pytest.mark.parametrize("seed", [1, 7])
def test_every_layout_satisfies_the_assumptions_and_loads(layout, n, seed, tmp_path):
    text = generate(n, layout=layout, seed=seed, base_scenario_path=PAPER)
    raw = tomllib.loads(text)
    assert raw["swarm"]["n_agents"] == n == len(raw["initial"]["positions_m"])
    assert raw["scenario"]["seed"] == seed
    _check_assumptions(raw)
    f = tmp_path / "gen.toml"
    f.write_text(text)
    sc = load_scenario(f)
    assert sc.n == n and sc.dim == 2


@pytest.mark.parametrize("base", [PAPER, FLIGHT])
def test_gains_and_settings_are_the_base_scenarios(base):
    raw = tomllib.loads(generate(30, layout="ring", base_scenario_path=base))
    ref = tomllib.loads(base.read_text())
    for section in ("malicious", "layer2", "estimator", "layer3", "sim", "outcome", "flight"):
        assert raw.get(section) == ref.get(section), section
    for key in ("sensing_radius_m", "edge_add_radius_m", "potential_E"):
        assert raw["swarm"][key] == ref["swarm"][key]


def test_random_layout_follows_its_seed():
    a = generate(40, layout="random", seed=3, base_scenario_path=PAPER)
    assert a == generate(40, layout="random", seed=3, base_scenario_path=PAPER)
    b = generate(40, layout="random", seed=4, base_scenario_path=PAPER)
    pa = tomllib.loads(a)["initial"]["positions_m"]
    pb = tomllib.loads(b)["initial"]["positions_m"]
    assert pa[5:] != pb[5:]


def test_lattice_interior_agents_have_eight_neighbours():
    raw = tomllib.loads(generate(200, layout="lattice", base_scenario_path=FLIGHT))
    pos = np.asarray(raw["initial"]["positions_m"])
    R = raw["swarm"]["sensing_radius_m"]
    d = np.sqrt(((pos[:, None] - pos[None]) ** 2).sum(-1))
    degree = ((d < R) & (d > 0)).sum(1)
    assert degree.max() == 8


def _cli(monkeypatch, argv):
    if "cosim.cli.generate" not in cosim.cli.SUBCOMMAND_MODULES:
        monkeypatch.setattr(cosim.cli, "SUBCOMMAND_MODULES",
                            cosim.cli.SUBCOMMAND_MODULES + ("cosim.cli.generate",))
    return cosim.cli.main(argv)


def test_cli_writes_the_file_with_the_command_in_its_header(monkeypatch, tmp_path):
    out = tmp_path / "swarm_30.toml"
    argv = ["generate", "--n", "30", "--layout", "ring", "--seed", "2", "--from", str(PAPER),
            "--write", str(out)]
    assert _cli(monkeypatch, argv) == 0
    text = out.read_text()
    first = text.splitlines()[0]
    assert first.startswith("# Generated: cosim generate --n 30 ") and "--layout ring" in first
    sc = load_scenario(out)
    assert sc.name == "swarm_30" and sc.n == 30 and sc["scenario"]["seed"] == 2
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left behind


def test_cli_notes_the_mavlink_limit_above_255(monkeypatch, tmp_path, capsys):
    out = tmp_path / "big.toml"
    assert _cli(monkeypatch, ["generate", "--n", "300", "--write", str(out)]) == 0
    assert load_scenario(out).n == 300
    assert "255" in capsys.readouterr().err


def test_the_default_base_is_found_outside_the_repository(monkeypatch, tmp_path):
    """`cosim generate --n N --write F` from another directory: the default base (the
    paper's scenario) is the repository's, not a missing file in the current directory."""
    monkeypatch.chdir(tmp_path)
    assert _cli(monkeypatch, ["generate", "--n", "20", "--write", "g.toml"]) == 0
    text = (tmp_path / "g.toml").read_text()
    assert f"copied from {PAPER.resolve()}" in text
    assert load_scenario(tmp_path / "g.toml").n == 20


@pytest.mark.parametrize("extra, words", [
    (["--dim", "4"], "--dim"),
    (["--dim", "3", "--layout", "ring"], "planar"),
    (["--malicious", "3", "--dim", "3"], "--malicious 3 needs 22"),
    (["--dim", "3", "--from", "scenarios/flight_13uav.toml"], "[swarm].climb_damping_per_s"),
    (["--malicious", "0"], "--malicious"),
    (["--n", "3"], "--n"),
    (["--n", str(MAX_N + 1)], "--n"),
    (["--spacing", "25"], "Assumption 2"),
    (["--layout", "random", "--spacing", "1.5"], "collision_distance_m"),
    (["--from", "scenarios/no_such.toml"], "no_such"),
    (["--layer2", "2"], "--layer2: must be in 3..8"),
    (["--layer2", "9"], "--layer2: must be in 3..8"),
    (["--dim", "3", "--layer2", "3"], "--layer2: must be in 4..8 with --dim 3"),
    (["--malicious", "2", "--layer2", "5"], "each Layer 2 has its own"),
    (["--perturb", "1.0"], "--perturb: must be in [0, 1)"),
    (["--perturb", "nan"], "--perturb"),
    (["--dim", "3", "--layer2", "5", "--layout", "random"], "no balance point"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(monkeypatch, tmp_path, capsys,
                                                          extra, words):
    out = tmp_path / "x.toml"
    argv = ["generate", "--n", "20", "--write", str(out)]
    argv = argv + extra if extra[0] != "--n" else ["generate", *extra, "--write", str(out)]
    assert _cli(monkeypatch, argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("dim, sizes", [(2, range(3, 9)), (3, (4, 6, 7, 8))])
def test_layer2_of_any_size_on_a_regular_shape(dim, sizes):
    """--layer2 S: S Layer-2 UAVs at one radius around UAV 0, their offsets summing to zero
    (Lemma 1's (b1)); in 2-D the vertices S equal angles apart; the file loads and its
    initial state passes the checks (5 on the sphere in 3-D has no balance point: refused,
    in test_bad_input_...)."""
    base = PAPER if dim == 2 else ROOT / "scenarios" / "paper_13uav_3d.toml"
    for s in sizes:
        sc = parse_scenario(generate(20, dim, layout="random", seed=2, base_scenario_path=base,
                                     n_layer2=s), f"l2_{s}")
        assert sc["swarm"]["layer2"] == list(range(1, s + 1))
        off = sc.positions_m()[1:s + 1] - sc.positions_m()[0]
        r = np.linalg.norm(off, axis=1)
        np.testing.assert_allclose(r, r[0], rtol=1e-4)
        np.testing.assert_allclose(off.sum(axis=0), 0.0, atol=1e-3 * s)   # mm in the file
        if dim == 2:
            ang = np.sort(np.mod(np.arctan2(off[:, 1], off[:, 0]), 2 * np.pi))
            np.testing.assert_allclose(np.diff(ang), 2 * np.pi / s, atol=1e-3)
        initial_state(sc, 2)


def test_perturb_and_rotate_are_the_scenarios_keys_applied_at_load(tmp_path):
    """--perturb F --rotate write [initial].layer2_perturb / layer2_rotate: the file keeps the
    regular positions; its initial state has Layer 2 moved by F x its radius (each member's
    distance to the layout's own Layer-2 vertex, before the malicious agent's balance), the
    same for the same seed and different for another."""
    text = generate(30, layout="random", seed=2, base_scenario_path=PAPER, perturb=0.2,
                    rotate=True)
    raw = tomllib.loads(text)
    assert raw["initial"]["layer2_perturb"] == 0.2 and raw["initial"]["layer2_rotate"] is True
    assert "--perturb 0.2 --rotate" in text.splitlines()[0]
    sc = parse_scenario(text, "p")
    given = sc.positions_m()
    a, b = initial_state(sc, 2).pos_m, initial_state(sc, 2).pos_m
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[1:5], given[1:5])
    np.testing.assert_array_equal(a[5:], given[5:])      # Layer 3 untouched
    other = None
    for seed in range(3, 12):
        try:
            other = initial_state(sc, seed).pos_m
            break
        except Exception:   # noqa: BLE001 - a draw the checks refuse: try the next seed
            continue
    assert other is not None and not np.array_equal(other[1:5], a[1:5])


def test_a_3d_aircraft_base_with_climb_damping_generates_3d_aircraft_swarms():
    """--dim 3 from flight_13uav_3d (point mass, climb damping): its gains, damping and plant
    are kept and the 3-D checks pass on write."""
    base = ROOT / "scenarios" / "flight_13uav_3d.toml"
    sc = parse_scenario(generate(30, dim=3, base_scenario_path=base))
    ref = load_scenario(base)
    assert sc.dim == 3 and sc.n == 30 and sc["sim"]["plant"] == ref["sim"]["plant"]
    assert sc["swarm"]["climb_damping_per_s"] == ref["swarm"]["climb_damping_per_s"] > 0
    assert sc["layer2"]["kappa_v"] == ref["layer2"]["kappa_v"]
    assert initial_state(sc, 1).violations == []


def test_unwritable_out_is_refused(monkeypatch, tmp_path, capsys):
    missing = tmp_path / "no_dir" / "x.toml"
    assert _cli(monkeypatch, ["generate", "--n", "20", "--write", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert _cli(monkeypatch, ["generate", "--n", "20", "--write", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_an_out_in_a_file_is_refused_even_as_root(monkeypatch, tmp_path, capsys):
    """A file where --write's directory should be: nobody can create a file in it, root
    included (as CI runs, where the read-only directory below is writable): one line that
    says what is wrong, exit 2, the file untouched and nothing else created."""
    blocker = tmp_path / "runs"
    blocker.write_text("keep\n")
    out = blocker / "x.toml"
    assert _cli(monkeypatch, ["generate", "--n", "20", "--write", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{blocker} is not a directory" in err, err
    assert blocker.read_text() == "keep\n" and list(tmp_path.iterdir()) == [blocker]


def test_read_only_out_is_refused(monkeypatch, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root writes anywhere
            pytest.skip("running as root: a read-only directory is writable")
        assert _cli(monkeypatch, ["generate", "--n", "20", "--write", str(ro / "x.toml")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
    assert list(ro.iterdir()) == []


def test_a_generated_20_uav_swarm_runs_in_process(tmp_path):
    f = tmp_path / "swarm_20.toml"
    f.write_text(generate(20, layout="lattice", seed=1, base_scenario_path=PAPER))
    sc = load_scenario(f)
    summary, code = execute(sc, RunOptions(duration_s=2.0, out_dir=tmp_path / "run",
                                           record=False, report=False))
    assert code == 0, summary.get("error")
    assert summary["outcome"] in ("contained", "not_converged"), summary["outcome"]
    assert summary["layer2"] == [1, 2, 3, 4]
    assert summary["min_separation_m"] > sc["outcome"]["collision_distance_m"]
    assert summary["sim_time_s"] == pytest.approx(2.0)


#: what a shipped generated file sets beyond its header command (each explained in the file)
HAND_EDITS = {"flight_100uav.toml": {"estimator": {"leakage_per_s": 0.3}}}


@pytest.mark.parametrize("name, base", [("swarm_100.toml", PAPER),
                                        ("flight_100uav.toml", FLIGHT)])
def test_shipped_100_uav_scenarios_are_what_their_header_command_makes(name, base):
    """Comments aside, the file is the generator's output for the command in its header
    (and the hand edits of :data:`HAND_EDITS`)."""
    text = (ROOT / "scenarios" / name).read_text()
    first = text.splitlines()[0]
    assert first.startswith("# Generated: cosim generate --n 100 ")
    assert "--layout lattice --seed 1" in first and base.name in first
    shipped = tomllib.loads(text)
    made = tomllib.loads(generate(100, layout="lattice", seed=1, base_scenario_path=base))
    for section, keys in HAND_EDITS.get(name, {}).items():
        made[section].update(keys)
    for section in made:
        if section != "scenario":
            assert shipped[section] == made[section], section
    assert shipped["scenario"]["duration_s"] == made["scenario"]["duration_s"]


def test_flight_100uav_first_seconds_on_the_point_mass(tmp_path):
    """A shorter flight_100uav: the first 3 s (the largest transient, the cage forming)."""
    sc = load_scenario(ROOT / "scenarios" / "flight_100uav.toml")
    summary, code = execute(sc, RunOptions(duration_s=3.0, out_dir=tmp_path, record=False,
                                           report=False))
    assert code == 0, summary.get("error")
    assert summary["plant"] == "pointmass"
    assert summary["outcome"] in ("contained", "not_converged"), summary["outcome"]
    assert summary["min_separation_m"] > sc["outcome"]["collision_distance_m"]
    assert summary["malicious_intrusion"]["steps"] == 0
    assert summary["altitude_deviation_max_m"] < sc["outcome"]["altitude_tol_m"]

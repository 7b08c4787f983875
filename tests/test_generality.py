"""Layouts next to the regular ones: each flocks, or is refused at load with its true reason.

Each case failed on the parent of the change that added it:

* a 2-D Layer 2 of four off its square: the balance point solver (undamped Newton) left
  the cage (to ~1e7 m) and the layout was refused for "Assumption 3: 0 neighbours";
* a 3-D octahedron 15 % off regular: the solver stopped on a saddle, from which the
  malicious agent leaves at ~340 1/s (its acceleration x3 every two 2-ms steps);
* two Layer-2 UAVs (the generator's smallest swarm): the balance point between two
  neighbours is a saddle for a repulsive agent; the layout was accepted and diverged;
* a pair of neighbours started 1 cm inside R: flung together at ~1e4 m/s^2 in the first
  steps (omega*dt = 9 at 500 Hz), a collision at 0.09 s;
* a cage whose estimator feed-forward propels the swarm to 4x its initial speed was
  reported as not_converged: it is ``runaway``.
"""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from controllers.balance import NoBalancePoint, balance_point, malicious_potential
from controllers.malicious import MaliciousGains
from controllers.potentials import barrier_potential, barrier_stiffness
from cosim.errors import ScenarioError
from cosim.config.generate import generate
from cosim.config.initial import initial_state
from cosim.config.toml import toml_value
from cosim.measure.metrics import classify, malicious_in_hull
from cosim.run import RunOptions, execute
from cosim.study.results import refusal_condition
from cosim.config.scenario import apply_overrides, load_scenario, parse_scenario

from .conftest import FIRST_GAMMA_SET, SCENARIOS

PAPER = SCENARIOS / "paper_13uav.toml"
R = 25.455844122715710
GAINS = MaliciousGains(0.8, 0.0, 450000.0)


def _generated(n, dim=2, seed=2, **sets):
    text = generate(n, dim=dim, layout="random", seed=seed, base_scenario_path=PAPER)
    sc = parse_scenario(text, f"generated_{n}")
    return apply_overrides(sc, [f"initial.{k}={v}" for k, v in sets.items()]) if sets else sc


def test_the_balance_point_of_an_irregular_square_is_inside_it():
    """Layer 2 of a generated 30-UAV swarm, each vertex ~2.2 m (20 %) off its 10.8-m square:
    the undamped Newton iteration ended at (-1.4e7, 3.3e7) m; the checked solver returns a
    strict minimum inside the quadrilateral, at rest to 1e-9 of the forces."""
    nbrs = np.array([[10.809, 2.160], [-0.635, 8.736], [-11.700, -1.963], [0.097, -8.642]])
    pos = np.vstack([[0.0, 0.0], nbrs])
    b = balance_point(pos, 0, [1, 2, 3, 4], R, 1.0e4, GAINS)
    assert malicious_in_hull(np.vstack([b.x_m, nbrs]), 0, [1, 2, 3, 4])
    assert b.stiffness_per_s2.min() > 1.0e4 and b.residual_mps2 < 1e-6
    _, grad, _ = malicious_potential(b.x_m, nbrs, R, 1.0e4, GAINS.k_a, GAINS.k_r)
    assert np.linalg.norm(grad) < 1e-6                # the agent's own u = 0 there


def test_two_neighbours_hold_a_repulsive_agent_on_a_saddle():
    """Between two neighbours the repulsion's equilibrium is a saddle (it is pushed off the
    line joining them): refused, not run to a divergence."""
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [-10.0, 0.0]])
    with pytest.raises(NoBalancePoint, match="saddle"):
        balance_point(pos, 0, [1, 2], R, 1.0e4, GAINS)
    with pytest.raises(ScenarioError, match="saddle"):
        _two_neighbours()


def _two_neighbours():
    raw = tomllib.loads(PAPER.read_text())
    text = PAPER.read_text()
    pos = raw["initial"]["positions_m"]
    # UAVs 5 and 10 moved out of UAV 6's sensing disc (beyond R, still near the ring)
    for j, p in ((5, [-6.596, 27.0]), (10, [5.0, -27.0])):
        text = text.replace(f"[{pos[j][0]:8.3f}, {pos[j][1]:8.3f}]", f"[{p[0]:8.3f}, {p[1]:8.3f}]")
    text = text.replace("layer2 = [2, 5, 7, 10]", "layer2 = [2, 7]")
    initial_state(parse_scenario(text, "two_neighbours"), 1)


def test_an_irregular_octahedron_is_held_or_refused_for_its_true_reason():
    """A generated 3-D swarm of 20 with its octahedron 5-15 % off regular, turned at random:
    each draw is either accepted with the malicious agent strictly inside its Layer 2 at a
    checked minimum, or refused because no minimum exists (at 15 % none has one: a pure
    repulsion's well in 3-D is shallow); never for a wrong neighbour count."""
    seen = set()
    for seed, level in zip(range(1, 7), (0.05, 0.05, 0.05, 0.15, 0.15, 0.15)):
        sc = _generated(20, dim=3, seed=1, layer2_perturb=level, layer2_rotate="true")
        try:
            ini = initial_state(sc, seed)
        except ScenarioError as exc:
            assert "no balance point" in str(exc) and "Assumption 3" not in str(exc)
            seen.add("refused")
            continue
        l2 = sc["swarm"]["layer2"]
        assert malicious_in_hull(ini.pos_m, 0, l2)
        b = balance_point(ini.pos_m, 0, l2, sc.R_m, 1.0e4, GAINS)
        np.testing.assert_array_equal(b.x_m, ini.pos_m[0])
        seen.add("accepted")
    assert seen == {"accepted", "refused"}


def test_a_pair_started_just_inside_R_is_refused_on_the_ideal_plant(tmp_path):
    """UAV 0 moved to 1 cm inside R of UAV 1: at 500 Hz the pair's omega*dt is ~9 (the
    integrator is stable below 2), and the run, allowed, flings them at ~1e4 m/s^2."""
    raw = tomllib.loads(PAPER.read_text())
    p1 = np.array(raw["initial"]["positions_m"][1])
    p0 = np.array(raw["initial"]["positions_m"][0])
    new0 = p1 + (p0 - p1) / np.linalg.norm(p0 - p1) * (R - 0.01)
    text = PAPER.read_text().replace("[  28.559,    5.036]",
                                     f"[{new0[0]:.6f}, {new0[1]:.6f}]")
    sc = parse_scenario(text, "near_R")
    with pytest.raises(ScenarioError, match=r"UAVs 0 and 1 start 25\.446 m apart.*omega\*dt"):
        execute(sc, RunOptions(duration_s=0.1, out_dir=tmp_path / "a", record=False))
    assert not (tmp_path / "a").exists()
    summary, _ = execute(sc, RunOptions(duration_s=0.1, out_dir=tmp_path / "b", record=False,
                                        allow_violations=True))
    assert any("omega*dt" in v for v in summary["assumption_violations"])
    assert summary["final"]["max_control_mps2"] > 1.0e3 or summary["outcome"] == "diverged"


def test_a_swarm_propelled_by_its_cage_is_a_runaway(tmp_path):
    """The 30-UAV layout with its Layer 2 20 % off regular (seed 2), at Gamma_k = diag(0.1,
    0.1, 1e5) (the scenarios' first choice): the cage holds and the velocities agree while
    the estimator's feed-forward drives the group from ~31 to ~4x that speed: ``runaway``,
    with the ratio in summary.json."""
    sc = apply_overrides(_generated(30, layer2_perturb=0.2), [FIRST_GAMMA_SET])
    summary, _ = execute(sc, RunOptions(duration_s=20.0, seed=2, record=False,
                                        out_dir=tmp_path / "run"))
    assert summary["outcome"] == "runaway"
    assert summary["final"]["group_speed_ratio"] > 3.0
    assert summary["final"]["containment_error_m"] < 0.5


def test_a_layer3_uav_started_at_the_barriers_edge_is_refused_on_the_ideal_plant(tmp_path):
    """paper_13uav's Layer 2 turned and 30 % off regular (seed 46) moves UAV 6's balance
    point so that Layer-3 UAV 11 starts 0.0316 m outside its sensing disc, inside the
    barrier of [layer3].guard where omega*dt = 2.02 at 500 Hz (stable below 2): refused
    at load with the condition; allowed, its first command is ~1.6e4 m/s^2 and the swarm
    diverges within 0.4 s (the one accepted layout of studies/generality_gamma.toml that
    diverged)."""
    sc = apply_overrides(parse_scenario(PAPER.read_text(), "paper_13uav"),
                         ["initial.layer2_rotate=true", "initial.layer2_perturb=0.3"])
    with pytest.raises(ScenarioError, match=r"Layer-3 UAV 11 starts 25\.4874 m from malicious "
                       r"agent 6, 0\.0316 m outside .*barrier of \[layer3\]\.guard is too "
                       r"stiff for the step: omega\*dt = 2\.02 >= 2 at 500 Hz"):
        execute(sc, RunOptions(seed=46, duration_s=1.0, out_dir=tmp_path / "a", record=False))
    assert not (tmp_path / "a").exists()
    summary, _ = execute(sc, RunOptions(seed=46, duration_s=1.0, out_dir=tmp_path / "b",
                                        record=False, allow_violations=True))
    assert any("barrier" in v for v in summary["assumption_violations"])
    assert summary["outcome"] == "diverged" and summary["sim_time_s"] < 0.5
    # the study's table names the condition
    assert refusal_condition(summary["assumption_violations"][0]) == \
        "barrier too stiff for the step"


def test_the_barrier_stiffness_is_the_curvature_of_the_barrier():
    rho = R + 4.0
    d = np.array([R + 0.03, R + 0.5, R + 3.9])
    h = 1e-5
    numeric = (barrier_potential(d + h, R, rho, 1.0) - 2 * barrier_potential(d, R, rho, 1.0)
               + barrier_potential(d - h, R, rho, 1.0)) / h**2
    np.testing.assert_allclose(barrier_stiffness(d, R, rho, 1.0), numeric, rtol=1e-4)
    assert barrier_stiffness(rho + 1.0, R, rho, 1.0) == 0.0
    assert np.isinf(barrier_stiffness(R, R, rho, 1.0))


def test_runaway_is_ruled_before_contained_both_ways():
    base = dict(diverged=False, min_sep_m=5.0, malicious_nbrs_final=[1, 2], layer2=[1, 2],
                containment_m=0.01, spread_mps=0.01,
                thresholds={"collision_distance_m": 1.0, "containment_tol_m": 0.1,
                            "velocity_spread_tol_mps": 0.05, "runaway_speed_ratio": 1.5})
    assert classify(**base, speed_ratio=1.2) == "contained"
    assert classify(**base, speed_ratio=1.6) == "runaway"
    assert classify(**base, speed_ratio=0.6) == "runaway"
    assert classify(**base, speed_ratio=0.7) == "contained"
    assert classify(**base, speed_ratio=None) == "contained"
    assert classify(**base, speed_ratio=float("nan")) == "runaway"


def test_a_cage_held_at_its_start_does_not_propel_the_swarm(tmp_path):
    """The runaway layout above with [layer2].shape = "start" (the desired offsets are the
    members' offsets from the malicious agent's balance point at t = 0): no relative motion
    of the malicious agent and Layer 2's centroid to turn into a common velocity; contained
    at its initial speed, the cage error measured against each member's own distance."""
    sc = _generated(30, layer2_perturb=0.2)
    sc = apply_overrides(sc, ['layer2.shape="start"'])
    summary, _ = execute(sc, RunOptions(duration_s=40.0, seed=2, record=False,
                                        out_dir=tmp_path / "run"))
    assert summary["outcome"] == "contained"
    assert 0.8 < summary["final"]["group_speed_ratio"] < 1.25
    off = np.array(summary["cage"]["offsets_m"])
    start = np.array(summary["initial"]["positions_m"])
    members = summary["cage"]["members"]
    np.testing.assert_array_equal(off, start[members] - start[0])   # the start, held


def test_a_cage_held_at_its_start_needs_the_malicious_agent_at_rest():
    """From its given position (not its balance point) the malicious agent accelerates at
    its start, so holding the cage there contains nothing: refused with its acceleration."""
    sc = apply_overrides(parse_scenario(PAPER.read_text(), "paper_given"),
                         ['layer2.shape="start"', 'initial.malicious_position="given"'])
    with pytest.raises(ScenarioError, match=r'shape = "start": malicious agent 6 is not at '
                                            r'rest at its start \(its acceleration there'):
        initial_state(sc, 1)
    initial_state(apply_overrides(sc, ['initial.malicious_position="balance"']), 1)


def test_the_generality_study_in_a_reduced_form(tmp_path):
    """studies/generality_2d.toml through the sweep engine, reduced to two layouts (seeds
    18 and 29) at two levels (10 and 30 %) with "sat" for 20 s: at 10 % the regular cage
    ends runaway at 3-5x and the cage held at its start contained; at 30 % rows the checks
    refuse name their condition in results and in study.md; nothing else fails."""
    import argparse
    import tomllib

    from cosim.cli import sweep as cli_sweep
    from cosim.study.results import read_results

    from .conftest import ROOT

    raw = tomllib.loads((ROOT / "studies" / "generality_2d.toml").read_text())
    text = (ROOT / "studies" / "generality_2d.toml").read_text()
    text = text.replace('base = "../scenarios/', f'base = "{ROOT}/scenarios/')
    text = text.replace("seeds = 50", "seeds = [18, 29]")
    levels = raw["grid"]["initial.layer2_perturb"]
    text = text.replace(f'"initial.layer2_perturb" = {levels}'.replace("'", '"'),
                        '"initial.layer2_perturb" = [0.1, 0.3]')
    text = text.replace('success = "contained"', 'success = "contained"\nduration_s = 20.0')
    text = text.replace('"layer3.switch" = ["sat", "sat-sampled"]', '"layer3.switch" = ["sat"]')
    study = tmp_path / "generality_2d.toml"
    study.write_text(text)
    parser = argparse.ArgumentParser()
    cli_sweep.add_parser(parser.add_subparsers())
    out = tmp_path / "out"
    args = parser.parse_args(["sweep", str(study), "--workers", "2", "--out", str(out),
                              "--quiet"])
    assert cli_sweep.main(args) == 0
    rows = read_results(out / "results.parquet")
    assert len(rows) == 8 and {r["status"] for r in rows} <= {"ok", "refused"}
    by = {(r["layer2.shape"], r["initial.layer2_perturb"], r["seed"]): r for r in rows}
    for seed in (18, 29):
        assert by[("regular", 0.1, seed)]["outcome"] == "runaway"
        assert by[("regular", 0.1, seed)]["group_speed_ratio"] > 3.0
        assert by[("start", 0.1, seed)]["outcome"] == "contained"
    refused = [r for r in rows if r["status"] == "refused"]
    assert refused and all("no balance point" in r["error"] or "Assumption" in r["error"]
                           or "omega*dt" in r["error"] for r in refused)
    md = (out / "study.md").read_text()
    lines = md.splitlines()
    head = [c.strip() for c in next(ln for ln in lines if "| runs |" in ln).split("|")]
    shape, level = head.index("layer2.shape"), head.index("initial.layer2_perturb")
    row = {}
    for line in lines:
        cells = [c.strip() for c in line.split("|")]
        if len(cells) == len(head) and cells[shape] in ("regular", "start"):
            row[(cells[shape], cells[level])] = line
    assert "runaway 2" in row[("regular", "0.1")] and "contained 2" in row[("start", "0.1")]
    n_refused = sum(r["initial.layer2_perturb"] == 0.3 for r in refused)
    assert n_refused == 4 and "(no balance point 2)" in row[("regular", "0.3")]


@pytest.mark.parametrize("switch, outcome", [("sat", "not_converged"),
                                             ("sat-sampled", "contained")])
def test_layer3_sampled_with_a_boundary_layer_its_gains_can_keep(switch, outcome, tmp_path):
    """paper_13uav's Layer 2 turned and 10 % off regular (seed 6), its cage held at its
    start: with "sat" Layer 3's gains grow (alpha 16 -> 28 m/s^2 over 75 s) until the sampled
    boundary layer of 0.05 m/s is too thin for them, and the flock chatters apart (velocity
    spread 0.07 -> 0.16 m/s); "sat-sampled" widens it with the gains and the flock agrees."""
    sc = apply_overrides(parse_scenario(PAPER.read_text(), "paper_irregular"),
                         ["initial.layer2_perturb=0.1", "initial.layer2_rotate=true",
                          'layer2.shape="start"', f'layer3.switch="{switch}"'])
    summary, _ = execute(sc, RunOptions(seed=6, record=False, out_dir=tmp_path / "run"))
    assert summary["outcome"] == outcome
    assert summary["final"]["containment_error_m"] < 1e-3
    spread = summary["final"]["velocity_spread_mps"]
    assert (spread > 0.1) if switch == "sat" else (spread < 0.02)


THREE_D_TWO = SCENARIOS / "two_malicious_30uav_3d.toml"


def test_two_malicious_agents_in_irregular_octahedra_are_held_in_3d(tmp_path):
    """scenarios/two_malicious_30uav_3d.toml (a repulsive and a collide agent, each in an
    octahedron turned and 5 % off regular, the cages held at their start): 20 s contained,
    both cages to 1e-6 m, both malicious agents inside their hulls, the swarm at its speed;
    with the paper's regular cage at Gamma_k = diag(0.1, 0.1, 1e5) the two groups are kicked
    apart and it diverges."""
    sc = load_scenario(THREE_D_TWO)
    summary, _ = execute(sc, RunOptions(duration_s=20.0, record=False, out_dir=tmp_path / "a"))
    assert summary["outcome"] == "contained"
    each = summary["final"]["per_malicious"]
    assert [e["id"] for e in each] == [0, 1] and all(e["in_hull"] for e in each)
    assert all(e["containment_error_m"] < 1e-6 for e in each)
    assert [e["k_true"] for e in each] == [[0.8, 0.0, 450000.0], [0.8, 40.0, 0.0]]
    assert 0.95 < summary["final"]["group_speed_ratio"] < 1.05
    assert summary["min_separation_m"] > 5.0
    regular = apply_overrides(sc, ['layer2.shape="regular"', FIRST_GAMMA_SET])
    summary, _ = execute(regular, RunOptions(duration_s=8.0, record=False,
                                             out_dir=tmp_path / "b"))
    assert summary["outcome"] == "diverged"


def test_a_malicious_agent_without_a_potential_is_at_rest_anywhere():
    """k_a = k_r = 0 (only its velocity gain falsified): no position is preferred, so the
    balance point is its given position and a cage held at its start accepts it."""
    pos = np.array([[0.5, -0.3], [10.0, 0.0], [-9.0, 4.0], [1.0, -11.0]])
    b = balance_point(pos, 0, [1, 2, 3], R, 1.0e4, MaliciousGains(-0.5, 0.0, 0.0))
    np.testing.assert_array_equal(b.x_m, pos[0])
    sc = apply_overrides(parse_scenario(PAPER.read_text(), "k_v_only"),
                         ["malicious.k_a=0.0", "malicious.k_r=0.0", 'layer2.shape="start"'])
    initial_state(sc, 1)


IDENTIFY = SCENARIOS / "two_malicious_28uav_identify.toml"


def test_two_estimators_identify_their_agents_off_the_balance_point(tmp_path):
    """scenarios/two_malicious_28uav_identify.toml: both agents start 1.8 m off their
    squares' centres, so the regressor is not zero; each estimate moves from k_hat0 toward
    its own k (k_v and k_r; k_a = 0 is not excited), both cages close and the swarm flocks.
    From the balance point (two_malicious_28uav) the estimates stay at k_hat0."""
    sc = load_scenario(IDENTIFY)
    summary, _ = execute(sc, RunOptions(record=False, out_dir=tmp_path / "a"))
    assert summary["outcome"] == "contained"
    assert summary["final"]["velocity_spread_mps"] < 0.05
    k0 = np.array(sc["estimator"]["k_hat0"])
    for each in summary["final"]["per_malicious"]:
        k, k_hat = np.array(each["k_true"]), np.array(each["k_hat"])
        assert each["containment_error_m"] < 1e-6
        assert np.linalg.norm(k_hat - k) < 0.5 * np.linalg.norm(k0 - k)
        assert abs(k_hat[0] - k[0]) < abs(k0[0] - k[0])     # k_v toward 0.8
        assert abs(k_hat[2] - k[2]) < 0.5 * abs(k0[2] - k[2])   # k_r halfway to 10, at least
    at_rest = apply_overrides(sc, ['initial.malicious_position="balance"'])
    summary, _ = execute(at_rest, RunOptions(duration_s=10.0, record=False,
                                             out_dir=tmp_path / "b"))
    for each in summary["final"]["per_malicious"]:
        np.testing.assert_allclose(each["k_hat"], k0, atol=1e-3)


def test_detection_flags_both_agents_of_the_identifying_scenario(tmp_path):
    """paper-detect flags both malicious agents at 0.1 s with no false positive. (What
    follows is documented, not hidden: the two groups, each a leader of its own, close in
    and the swarm diverges at ~1.5 s; docs/generality.md.)"""
    sc = load_scenario(IDENTIFY)
    summary, _ = execute(sc, RunOptions(duration_s=1.0, controller="paper-detect",
                                        record=False, out_dir=tmp_path / "a"))
    flags = {d["agent"]: d for d in summary["detections"]}
    assert sorted(flags) == [0, 1] and all(d["malicious"] for d in flags.values())
    assert all(d["t_s"] <= 0.2 and d["layer2"] for d in flags.values())
    assert summary["detect"]["false_positives"] == 0


#: studies/generality_gamma.toml's [set]: the gentler estimator and the sampled boundary layer
GAMMA_STUDY_SET = tomllib.loads((SCENARIOS.parent / "studies" / "generality_gamma.toml")
                                .read_text())["set"]
SLOW_GAMMA = f"estimator.gamma_diag={toml_value(GAMMA_STUDY_SET['estimator.gamma_diag'])}"


def test_the_estimators_gain_sets_how_far_the_cage_propels_the_swarm(tmp_path):
    """The runaway layout above with Gamma_k / 100: the estimator's first term no longer
    drives k_hat_v to about -10 within a fraction of a second, (b3)'s feed-forward does not
    make Layer 2 track the malicious agent's velocity many times over, and the swarm keeps
    its speed with the paper's regular cage (no other remedy)."""
    sc = apply_overrides(_generated(30, layer2_perturb=0.2), [SLOW_GAMMA])
    summary, _ = execute(sc, RunOptions(duration_s=20.0, seed=2, record=False,
                                        out_dir=tmp_path / "run"))
    assert 0.9 < summary["final"]["group_speed_ratio"] < 1.1
    assert summary["final"]["containment_error_m"] < 0.5
    assert summary["estimate"]["k_hat"][0] > -2.0


def test_a_3d_layer2_of_seven_holds_with_the_slower_estimator(tmp_path):
    """A 20-UAV 3-D swarm, Layer 2 the balanced set of 7 turned and 10 % off (seed 2), the
    cage held at its start and sat-sampled: at Gamma_k = diag(0.1, 0.1, 1e5) it diverges
    within 0.2 s (k_hat_v -> -31), with Gamma_k / 100 (paper_13uav_3d's) it is contained at
    the swarm's speed."""
    text = generate(20, dim=3, layout="random", seed=1,
                    base_scenario_path=SCENARIOS / "paper_13uav_3d.toml", n_layer2=7)
    sc = apply_overrides(parse_scenario(text, "layer2_7"),
                         ['layer2.shape="start"', 'layer3.switch="sat-sampled"',
                          "initial.layer2_rotate=true", "initial.layer2_perturb=0.1"])
    fast, _ = execute(apply_overrides(sc, [FIRST_GAMMA_SET]),
                      RunOptions(duration_s=1.0, seed=2, record=False, out_dir=tmp_path / "a"))
    assert fast["outcome"] == "diverged"
    slow, _ = execute(apply_overrides(sc, [SLOW_GAMMA]),
                      RunOptions(duration_s=30.0, seed=2, record=False, out_dir=tmp_path / "b"))
    assert slow["outcome"] == "contained"
    assert 0.9 < slow["final"]["group_speed_ratio"] < 1.1


@pytest.mark.parametrize("seed", [18, 29])
def test_the_layouts_that_run_away_keep_their_speed_with_the_gentler_estimator(seed, tmp_path):
    """The reduced study's two layouts (paper_13uav's Layer 2 turned, 10 % off regular),
    which run away at 3-5x with the paper's regular cage at Gamma_k = diag(0.1, 0.1, 1e5):
    with studies/generality_gamma.toml's Gamma_k / 100 (and its sat-sampled) the same cage
    contains them at their speed."""
    sets = [f"{k}={toml_value(v)}" for k, v in GAMMA_STUDY_SET.items()]
    sc = apply_overrides(parse_scenario(PAPER.read_text(), "paper_13uav"),
                         [*sets, 'layer2.shape="regular"', "initial.layer2_perturb=0.1"])
    assert sc["estimator"]["gamma_diag"] == [0.001, 0.001, 1000.0]
    summary, _ = execute(sc, RunOptions(seed=seed, record=False, out_dir=tmp_path / "run"))
    assert summary["outcome"] == "contained"      # over the study's 75 s
    assert 0.8 < summary["final"]["group_speed_ratio"] < 1.25   # 3-5x at the larger gain



@pytest.mark.parametrize("name", ["paper_13uav.toml", "paper_13uav_3d.toml"])
def test_the_paper_scenarios_keep_their_speed_at_their_gain(name, tmp_path):
    """The shipped Gamma_k (1/100 of the first choice, diag(0.1, 0.1, 1e5)): over the whole
    run the swarm keeps its initial speed and k_hat_v keeps its sign. At the first choice
    paper_13uav went 31 -> 41 m/s with k_hat_v at -2.9 (true 0.8), and paper_13uav_3d ran
    away (31 -> 54 m/s, k_hat_v -8.1)."""
    summary, _ = execute(load_scenario(SCENARIOS / name),
                         RunOptions(record=False, report=False, out_dir=tmp_path / "run"))
    assert summary["outcome"] == "contained"
    assert 0.9 < summary["final"]["group_speed_ratio"] < 1.1
    assert 0.0 < summary["estimate"]["k_hat"][0] < 1.0     # from k_hat0 = 1 toward 0.8

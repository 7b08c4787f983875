"""3-D flocking: the desired cage in R^3, containment in the hull, paper_13uav_3d, generate.

::

                 3                   paper_13uav_3d: Layer 2 (2, 4, 5, 7, 8, 10) within
                 |                   0.3 m and 1 deg of a regular octahedron around UAV 6;
                 5     4 -- 1        each Layer-3 UAV (0, 1, 3, 9, 11, 12) 31 m out along
                 |   /               one Layer-2 direction, sensing only that UAV
     9 -- 7 ---- 6 ---- 2 -- 0
               / |
         11 - 8  10
                 |
                 12

The cage is built, fitted and checked here against numbers recomputed from the
scenario file; the cause of the planar cage's failure in 3-D (a saddle) is shown on
the malicious agent's own potential; a few seconds of paper_13uav_3d are run.
"""
from __future__ import annotations

import itertools
import tomllib

import numpy as np
import pytest

import cosim.cli
from controllers.cage import make_cage
from controllers.cage3d import (
    _kabsch,
    fit_rotation,
    make_cage_3d,
    template_3d,
)
from controllers.balance import NoBalancePoint, balance_point, stiffness
from controllers.malicious import MaliciousGains
from controllers.potentials import bounded_gradient_factors
from cosim.config.generate import generate
from cosim.config.initial import initial_state
from cosim.measure.metrics import classify, malicious_in_hull
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS

SC3 = SCENARIOS / "paper_13uav_3d.toml"
L2 = [2, 4, 5, 7, 8, 10]
R_PAPER = 25.455844122715710
PAPER = SCENARIOS / "paper_13uav.toml"


def _pairwise(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


# ---------------------------------------------------------------- the cage in R^3
@pytest.mark.parametrize("s", [2, 3, 4, 5, 6, 7, 8, 12])
def test_templates_are_on_the_unit_sphere_and_sum_to_zero(s):
    p = template_3d(s)
    assert p.shape == (s, 3)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-12)   # (bb1)
    np.testing.assert_allclose(p.sum(axis=0), 0.0, atol=1e-12)               # (b1)
    d = _pairwise(p)[~np.eye(s, dtype=bool)]
    assert d.min() > 0.5                                                      # spread out
    if s >= 4:
        assert malicious_in_hull(np.vstack([np.zeros((1, 3)), p]), 0, range(1, s + 1))


def test_tetrahedron_and_octahedron_are_regular():
    d4 = _pairwise(template_3d(4))[~np.eye(4, dtype=bool)]
    np.testing.assert_allclose(d4, np.sqrt(8.0 / 3.0), rtol=1e-12)   # all six edges
    d6 = np.sort(_pairwise(template_3d(6)), axis=1)[:, 1:]
    np.testing.assert_allclose(d6[:, :4], np.sqrt(2.0), rtol=1e-12)  # four neighbours
    np.testing.assert_allclose(d6[:, 4], 2.0, rtol=1e-12)            # one opposite


def test_paper_13uav_3d_cage_is_regular_and_holds_uav_6():
    sc = load_scenario(SC3)
    init = initial_state(sc, 1)
    cage = make_cage(init.pos_m, 6, L2, 12.0)
    off = cage.offsets_m
    assert cage.members == tuple(L2) and off.shape == (6, 3)
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), 12.0, rtol=1e-12)   # (bb1)
    np.testing.assert_allclose(off.sum(axis=0), 0.0, atol=1e-12)                # (b1)
    d = np.sort(_pairwise(off), axis=1)[:, 1:]
    np.testing.assert_allclose(d[:, :4], 12.0 * np.sqrt(2.0), rtol=1e-12)       # regular
    np.testing.assert_allclose(d[:, 4], 24.0, rtol=1e-12)
    assert _pairwise(off).max() < sc.R_m                         # Assumption 4 in the cage
    desired = np.vstack([init.pos_m[6], init.pos_m[6] + off])
    assert malicious_in_hull(desired, 0, range(1, 7))
    k = stiffness(np.zeros(3), off, sc.R_m, 1.0e4, 0.0, 450000.0)
    assert k.min() > 0.0 and np.ptp(k) < 1e-6 * k.max()          # isotropic minimum
    # every member is sent to the vertex nearest to it, less than 3 m away (UAV 6 starts
    # 1.1 m from the octahedron's centre, at its balance point)
    rel = init.pos_m[L2] - init.pos_m[6]
    near = np.linalg.norm(rel[:, None, :] - off[None, :, :], axis=-1)
    assert near.argmin(axis=1).tolist() == list(range(6)) and near.min(axis=1).max() < 3.0


def _best_by_brute_force(y, v):
    best = np.inf
    for perm in itertools.permutations(range(len(y))):
        q = _kabsch(v[list(perm)], y)
        best = min(best, float(np.sum((y - v[list(perm)] @ q.T) ** 2)))
    return best


@pytest.mark.parametrize("s, seed", [(4, 0), (4, 1), (6, 2), (6, 3), (5, 4)])
def test_fit_reaches_the_least_displacement_over_all_assignments(s, seed):
    rng = np.random.default_rng(seed)
    v = 12.0 * template_3d(s)
    y = rng.normal(size=(s, 3)) * 8.0
    q, perm = fit_rotation(y, v)
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(q) == pytest.approx(1.0)
    assert sorted(perm) == list(range(s))
    cost = float(np.sum((y - v[perm] @ q.T) ** 2))
    assert cost <= _best_by_brute_force(y, v) + 1e-9


def test_fit_recovers_a_rotated_shuffled_cage():
    rng = np.random.default_rng(7)
    v = 12.0 * template_3d(6)
    q0 = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    q0[:, 0] *= np.sign(np.linalg.det(q0))              # a rotation (det +1)
    shuffle = rng.permutation(6)
    y = v[shuffle] @ q0.T + rng.normal(scale=0.3, size=(6, 3))
    q, perm = fit_rotation(y, v)
    assert np.linalg.norm(v[perm] @ q.T - v[shuffle] @ q0.T, axis=1).max() < 1.0


def test_a_cage_too_wide_for_R_is_refused():
    pos = np.vstack([np.zeros((1, 3)), 10.0 * template_3d(6)])
    with pytest.raises(ValueError, match="not below R"):
        make_cage_3d(pos, 0, range(1, 7), 13.0, R_m=25.0)   # opposite vertices 26 m apart
    make_cage_3d(pos, 0, range(1, 7), 12.0, R_m=25.0)


# ---------------------------------------------------------------- why the planar cage fails
def _repulsion_hessian(x_if, nbrs, R_m=25.455844122715710, E=1.0e4, k_r=450000.0):
    """Jacobian of the malicious agent's acceleration -k_r sum grad V_r (1/s^2), (3, 3)."""
    def accel(x):
        d = x[None, :] - nbrs
        phi_r, _ = bounded_gradient_factors(np.linalg.norm(d, axis=1), R_m, E)
        return -k_r * (phi_r[:, None] * d).sum(axis=0)

    h = 1e-5
    return np.column_stack([(accel(x_if + h * e) - accel(x_if - h * e)) / (2 * h)
                            for e in np.eye(3)])


def test_a_planar_cage_is_a_saddle_for_the_malicious_agent_and_a_tetrahedron_is_not():
    """In 3-D the planar square cage's centre pushes UAV 6 out along the normal (an
    eigenvalue of the acceleration's Jacobian > 0: growth ~ sqrt(lambda) per second);
    at the tetrahedron's centre every direction pulls it back."""
    square = np.array([[12.0, 0, 0], [0, 12.0, 0], [-12.0, 0, 0], [0, -12.0, 0]])
    lam = np.linalg.eigvalsh(_repulsion_hessian(np.zeros(3), square))
    assert lam.max() > 1.0e4 and np.sum(lam > 0) == 1   # one unstable direction (z)
    lam = np.linalg.eigvalsh(_repulsion_hessian(np.zeros(3), 12.0 * template_3d(4)))
    assert lam.max() < -1.0e4                            # stable, isotropic
    np.testing.assert_allclose(lam, lam[0], rtol=1e-4)
    for nbrs in (square, 12.0 * template_3d(4), 12.0 * template_3d(6)):
        fd = np.sort(-np.linalg.eigvalsh(_repulsion_hessian(np.zeros(3), nbrs)))
        k = stiffness(np.zeros(3), nbrs, 25.455844122715710, 1.0e4, 0.0, 450000.0)
        np.testing.assert_allclose(k, fd, rtol=1e-5)


def _start(pos, nbrs):
    """UAV 6's balance point among ``nbrs`` and its stiffness there (paper gains)."""
    b = balance_point(pos, 6, nbrs, R_PAPER, 1.0e4, MaliciousGains(0.8, 0.0, 450000.0))
    np.testing.assert_allclose(b.stiffness_per_s2,
                               stiffness(b.x_m, pos[nbrs], R_PAPER, 1.0e4, 0.0, 450000.0))
    return b.x_m, b.stiffness_per_s2


def test_paper_13uav_lifted_to_3d_has_no_balance_point():
    """paper_13uav's layout with heights 1-6 m (UAV i at 1 + i mod 6 m): UAV 6's repulsion
    among its four neighbours has no minimum within R (the descent from their centroid
    reaches R; an undamped Newton iteration stops on a saddle there instead, from which it
    diverges within 0.04 s); the planar layout's balance point is a minimum."""
    pos = np.asarray(tomllib.loads(PAPER.read_text())["initial"]["positions_m"], dtype=float)
    l2 = [2, 5, 7, 10]
    _, k2 = _start(pos, l2)
    assert k2.min() > 1.0e5                                   # 2-D: a minimum
    with pytest.raises(NoBalancePoint, match="no balance point among its 4 neighbours"):
        _start(np.column_stack([pos, 1.0 + np.arange(13) % 6]), l2)


def test_an_octahedron_tolerates_irregularity_a_tetrahedron_does_not():
    """Radii 10.2-10.8 m on a tetrahedron's directions leave UAV 6 no balance point within
    R (its repulsion's descent reaches a neighbour's R: NoBalancePoint, not a point outside
    the cage); 10.45-10.55 m still hold it, and 9.9-11.1 m on an octahedron's too."""
    def layout(s, radii):
        pos = np.zeros((7, 3))
        pos[[0, 1, 2, 3, 4, 5][:s]] = template_3d(s) * np.asarray(radii)[:, None]
        return pos, [0, 1, 2, 3, 4, 5][:s]

    with pytest.raises(NoBalancePoint, match="within R"):
        _start(*layout(4, [10.2, 10.8, 10.5, 10.35]))
    x, k = _start(*layout(4, [10.45, 10.55, 10.5, 10.5]))
    assert np.linalg.norm(x) < 0.5 and k.min() > 0.0
    x, k = _start(*layout(6, [9.9, 11.1, 10.5, 10.2, 10.8, 10.5]))
    assert np.linalg.norm(x) < 1.5 and k.min() > 5.0e4


# ---------------------------------------------------------------- containment in the hull
TETRA = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])


@pytest.mark.parametrize("x, inside", [
    ([1.0, 1.0, 1.0], True),                 # inside
    ([2.5, 2.5, 2.5], True),
    ([5.0, 5.0, 5.0], False),                # outside (beyond the slanted face)
    ([-1.0, 1.0, 1.0], False),               # outside
    ([0.0, 2.0, 2.0], False),                # on a face
    ([10.0 / 3, 10.0 / 3, 10.0 / 3], False),  # on the slanted face
    ([0.0, 0.0, 0.0], False),                # on a vertex
    ([5.0, 0.0, 0.0], False),                # on an edge
])
def test_malicious_in_hull_hand_cases(x, inside):
    pos = np.vstack([TETRA, [x]])
    assert malicious_in_hull(pos, 4, [0, 1, 2, 3]) is inside


def test_a_flat_or_small_layer2_holds_nothing():
    square = np.array([[12.0, 0, 0], [0, 12.0, 0], [-12.0, 0, 0], [0, -12.0, 0]])
    pos = np.vstack([square, np.zeros((1, 3))])
    assert not malicious_in_hull(pos, 4, [0, 1, 2, 3])         # flat: no interior
    pos[:, 2] += 1e-12 * np.array([1, -1, 1, -1, 0])           # flat to rounding
    assert not malicious_in_hull(pos, 4, [0, 1, 2, 3])
    assert not malicious_in_hull(np.vstack([TETRA[1:], [[1.0, 1, 1]]]), 3, [0, 1, 2])
    assert not malicious_in_hull(np.vstack([TETRA, [[np.nan, 1, 1]]]), 4, [0, 1, 2, 3])
    # the same test in the plane
    assert malicious_in_hull(np.vstack([square[:, :2], [[0.0, 0.0]]]), 4, [0, 1, 2, 3])


def test_the_outcome_needs_the_hull_when_it_is_given():
    base = dict(diverged=False, min_sep_m=10.0, malicious_nbrs_final=[1, 2, 3, 4],
                layer2=[1, 2, 3, 4], containment_m=0.01, spread_mps=0.01,
                thresholds={"collision_distance_m": 1.0, "containment_tol_m": 0.1,
                            "velocity_spread_tol_mps": 0.05})
    assert classify(**base) == "contained"
    assert classify(**base, enclosed=True) == "contained"
    assert classify(**base, enclosed=False) == "not_converged"


# ---------------------------------------------------------------- the scenario
def test_paper_13uav_3d_satisfies_assumptions_2_to_4():
    """Recomputed from the file's numbers (not with the project's checks)."""
    raw = tomllib.loads(SC3.read_text())
    pos = np.asarray(raw["initial"]["positions_m"], dtype=float)
    R = raw["swarm"]["sensing_radius_m"]
    init = initial_state(load_scenario(SC3), 1)
    pos[6] = init.pos_m[6]                                   # the balance point
    d = _pairwise(pos)
    adj = (d < R) & (d > 0)
    l2 = np.flatnonzero(adj[6])
    assert l2.tolist() == raw["swarm"]["layer2"] == L2
    assert all(adj[a, b] for a in l2 for b in l2 if a != b)                      # A4
    normal = [i for i in range(13) if i != 6]
    sub = adj[np.ix_(normal, normal)]
    reach = np.zeros(12, dtype=bool)
    reach[0] = True
    for _ in range(12):
        reach |= (sub[reach].any(axis=0))
    assert reach.all()                                                           # A2
    assert np.ptp(pos[:, 2]) >= 8.0 and malicious_in_hull(pos, 6, l2)            # 3-D
    # UAV 6 starts in a minimum of its repulsion, not a saddle (every stiffness > 0)
    k = stiffness(pos[6], pos[l2], R, raw["swarm"]["potential_E"],
                          raw["malicious"]["k_a"], raw["malicious"]["k_r"])
    assert k.min() > 0.0
    assert np.linalg.norm(init.pos_m[6]) < 2.0


def test_a_short_run_of_paper_13uav_3d_closes_the_cage(tmp_path):
    """5 s at the scenario's own step: finite, no collision, H below H_bar and rising by less
    than 1e-3 of H0 (the integration error of the 2 ms step, as in 2-D), the containment
    error falls by a third (2.1 -> 1.2 m; 0.6 m at 10 s), UAV 6 stays inside the hull of
    Layer 2 at every output sample."""
    import pyarrow.parquet as pq

    sc = load_scenario(SC3)
    summary, code = execute(sc, RunOptions(duration_s=5.0, out_dir=tmp_path / "run",
                                           record=False, report=False))
    assert code == 0 and summary["outcome"] != "diverged", summary.get("error")
    assert summary["min_separation_m"] > 5.0
    ly = summary["lyapunov"]
    assert ly["H_final"] < ly["H_bar"] and ly["max_increase"] < 1e-3 * ly["H0"]
    sw = pq.read_table(tmp_path / "run" / "swarm.parquet").to_pydict()
    err = np.asarray(sw["containment_error_m"])
    assert err[-1] < 0.65 * err[0] and err[-1] < err[len(err) // 2]
    tel = pq.read_table(tmp_path / "run" / "telemetry.parquet").to_pydict()
    t_s, agent = np.asarray(tel["t_s"]), np.asarray(tel["agent"])
    xyz = np.column_stack([tel["x_m"], tel["y_m"], tel["z_m"]])
    times = np.unique(t_s)
    assert len(times) > 100
    for t in times:
        rows = np.flatnonzero(t_s == t)
        p = xyz[rows[np.argsort(agent[rows])]]
        assert malicious_in_hull(p, 6, L2), t
    assert summary["final"]["malicious_in_hull"] is True


# ---------------------------------------------------------------- bad input
def _cli(monkeypatch, argv):
    if "cosim.cli.generate" not in cosim.cli.SUBCOMMAND_MODULES:
        monkeypatch.setattr(cosim.cli, "SUBCOMMAND_MODULES",
                            cosim.cli.SUBCOMMAND_MODULES + ("cosim.cli.generate",))
    return cosim.cli.main(argv)


@pytest.mark.parametrize("src, dim", [(PAPER, 3), (SC3, 2)])
def test_a_dim_that_does_not_match_the_positions_is_one_line_exit_2(monkeypatch, tmp_path,
                                                                    capsys, src, dim):
    text = src.read_text().replace("dim = 2 ", f"dim = {dim} ").replace("dim = 3 ",
                                                                      f"dim = {dim} ")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "out"
    assert _cli(monkeypatch, ["run", str(bad), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[initial].positions_m" in err, err
    assert f"of {dim} numbers" in err
    assert not out.exists()


def test_a_planar_plant_refuses_3d_in_one_line_before_anything_is_created(monkeypatch,
                                                                         tmp_path, capsys):
    """Every built-in plant flies dim = 3 (tests/test_flight_3d.py for the aircraft); a
    plant registered for dim 2 only is refused before anything is created."""
    from cosim.plants.ideal import IdealPlant
    from cosim.plants.registry import PlantSpec, register_plant, unregister_plant

    register_plant(PlantSpec("planar_only", "a plant of dim 2 only",
                             lambda sc, init, dt_s, seed, uav_ids:
                                 IdealPlant(init.pos_m, init.vel_mps, dt_s), dims=(2,)))
    try:
        out = tmp_path / "out"
        argv = ["run", str(SC3), "--plant", "planar_only", "--out", str(out), "--quiet"]
        assert _cli(monkeypatch, argv) == 2
    finally:
        unregister_plant("planar_only")
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[scenario].dim: 3" in err, err
    assert not out.exists()


def _flight_3d_text() -> str:
    """flight_13uav's gains and aircraft with paper_13uav_3d's layout (dim = 3)."""
    import re

    t = (SCENARIOS / "flight_13uav.toml").read_text()
    t3 = SC3.read_text()
    a3, a = t3.index("positions_m = ["), t.index("positions_m = [")
    b3 = t3.index("]\n", t3.index("# 12 Layer 3")) + 2
    b = t.index("]\n", t.index("# 12 Layer 3")) + 2
    t = t[:a] + t3[a3:b3] + t[b:]
    t = re.sub(r"(?m)^layer2 = .*$", f"layer2 = {L2}", t)
    return re.sub(r"(?m)^dim = .*$", "dim = 3", t)


def test_the_point_mass_flies_3d_on_the_full_inverse(tmp_path):
    """flight_13uav's gains on paper_13uav_3d's layout, point mass, 3 s at 50 Hz: commands
    (N, 3) reach the plant, the heights move with the cage (no altitude hold: the
    flight-path angle is a control), the containment error falls after its peak at ~1 s
    (2.1 -> 4.2 -> 2.1 m), UAV 6 ends inside the hull. Positions are in the scenario's
    frame (z = altitude - [initial].altitude_m); the extra alt_m is the altitude."""
    import pyarrow.parquet as pq

    from cosim.config.scenario import parse_scenario

    sc = parse_scenario(_flight_3d_text(), "flight_13uav_3d")
    summary, code = execute(sc, RunOptions(plant="pointmass", duration_s=3.0,
                                           out_dir=tmp_path / "run", record=False,
                                           report=False))
    assert code == 0 and summary["outcome"] != "diverged", summary.get("error")
    assert summary["final"]["malicious_in_hull"] is True
    tel = pq.read_table(tmp_path / "run" / "telemetry.parquet").to_pydict()
    t_s, z, uz, alt = (np.asarray(tel[k]) for k in ("t_s", "z_m", "uz_mps2", "alt_m"))
    z0, z1 = z[t_s == t_s.min()], z[t_s == t_s.max()]
    init = np.asarray(summary["initial"]["positions_m"])[:, 2]
    np.testing.assert_allclose(z0, init, atol=1e-9)
    np.testing.assert_allclose(alt, sc["initial"]["altitude_m"] + z, atol=1e-9)
    assert np.abs(z1 - z0).max() > 0.5 and np.abs(uz).max() > 0.1
    err = np.asarray(pq.read_table(tmp_path / "run" / "swarm.parquet")["containment_error_m"])
    assert err[-1] < 0.6 * err.max() and err[-1] < err[len(err) // 2]   # past its 1-s peak


# ---------------------------------------------------------------- cosim generate --dim 3
@pytest.mark.parametrize("n, layout, seed", [(6, "lattice", 1), (13, "lattice", 1),
                                             (40, "lattice", 1), (30, "random", 2)])
def test_generate_3d_satisfies_the_assumptions_and_holds_uav_0(n, layout, seed):
    raw = tomllib.loads(generate(n, dim=3, layout=layout, seed=seed, base_scenario_path=PAPER))
    assert raw["scenario"]["dim"] == 3 and raw["swarm"]["n_agents"] == n
    pos = np.asarray(raw["initial"]["positions_m"], dtype=float)
    assert pos.shape == (n, 3) and np.ptp(pos[:, 2]) > 10.0
    R = raw["swarm"]["sensing_radius_m"]
    d = _pairwise(pos)
    adj = (d < R) & (d > 0)
    l2 = np.flatnonzero(adj[0])
    assert l2.tolist() == raw["swarm"]["layer2"] == list(range(1, 7 if n >= 8 else 5))
    assert all(adj[a, b] for a in l2 for b in l2 if a != b)                      # A4
    reach = np.zeros(n, dtype=bool)
    reach[1] = True
    sub = adj.copy()
    sub[0, :] = sub[:, 0] = False
    for _ in range(n):
        reach |= sub[reach].any(axis=0)
    assert reach[1:].all()                                                       # A2
    layer3 = [i for i in range(1, n) if i not in l2]
    assert d[0, layer3].min() >= R + 4.0                      # outside the guard band
    assert d[~np.eye(n, dtype=bool)].min() > raw["outcome"]["collision_distance_m"]
    assert malicious_in_hull(pos, 0, l2)


def test_generate_3d_refusals_are_one_line_exit_2(monkeypatch, tmp_path, capsys):
    out = tmp_path / "x.toml"
    for extra, words in ([["--layout", "ring"], "planar"],
                         [["--n", "5"], "--n"],
                         [["--from", str(SCENARIOS / "flight_13uav.toml")], "[sim].plant"]):
        argv = ["generate", "--n", "20", "--dim", "3", "--write", str(out)]
        argv = argv + extra if extra[0] != "--n" else \
            ["generate", "--dim", "3", *extra, "--write", str(out)]
        assert _cli(monkeypatch, argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
        assert not out.exists()


def test_a_generated_3d_swarm_runs(tmp_path):
    f = tmp_path / "swarm3d.toml"
    f.write_text(generate(20, dim=3, layout="lattice", base_scenario_path=PAPER))
    summary, code = execute(load_scenario(f), RunOptions(duration_s=2.0,
                                                         out_dir=tmp_path / "run",
                                                         record=False, report=False))
    assert code == 0 and summary["outcome"] != "diverged", summary.get("error")
    assert summary["final"]["malicious_in_hull"] is True
    ly = summary["lyapunov"]
    assert ly["H_final"] < ly["H_bar"] and ly["max_increase"] < 1e-3 * ly["H0"]

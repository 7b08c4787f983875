"""The W-MSR baseline (controllers/wmsr.py): the trimming rule by hand, the law, the runs.

The fixed state: agent 0 at the origin, four neighbours at the optimal distance
delta = R / sqrt(2) of (E1), where its gradient vanishes, so agent 0's row is the
trimmed velocity consensus alone::

                 2 (0, d)   v = ( 1,  0)
                    |
    3 (-d, 0) ---- 0 ---- 1 (d, 0)     v0 = (0, 0), v1 = (3, 1), v3 = (-2, 5)
                    |
                 4 (0, -d)  v = (10, -1)

(Only agent 0's row is checked: 1-2, 2-3, ... are at d sqrt(2) = R, on the edge.)
Component x: above 0 are 3 (1), 1 (2), 10 (4); below, -2 (3).
Component y: above 0 are 1 (1), 5 (3); equal, 0 (2); below, -1 (4).
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.conventional import conventional_accel
from controllers.graph import geometry
from controllers.wmsr import kept_mask, trimmed_consensus, wmsr_accel
from cosim.errors import ScenarioError
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS, run_scenario

R_M = 18.0 * np.sqrt(2.0)
E = 1.0e4
D_M = R_M / np.sqrt(2.0)   # 18 m, where (E1)'s gradient is zero
POS_M = np.array([[0.0, 0.0], [D_M, 0.0], [0.0, D_M], [-D_M, 0.0], [0.0, -D_M]])
VEL_MPS = np.array([[0.0, 0.0], [3.0, 1.0], [1.0, 0.0], [-2.0, 5.0], [10.0, -1.0]])


def _geo(vel_mps=VEL_MPS):
    geo = geometry(POS_M, vel_mps, R_M, E=E)
    assert geo.adj[0].tolist() == [False, True, True, True, True]
    return geo


def _kept_of_0(F):
    """Per component, the neighbours agent 0 keeps."""
    keep = kept_mask(_geo(), _geo().adj, F)[0]
    return [sorted(np.flatnonzero(keep[:, c]).tolist()) for c in range(2)]


@pytest.mark.parametrize("F, kept, u0", [
    # x: 10 (agent 4) is the largest above, -2 (agent 3) the only one below: both go.
    # y: 5 (agent 3) the largest above, -1 (agent 4) the only one below; agent 2's 0 stays.
    (1, [[1, 2], [1, 2]], [3.0 + 1.0, 1.0 + 0.0]),
    # x: 10 and 3 go above, -2 below, 1 (agent 2) stays; y: every value but the equal one
    (2, [[2], [2]], [1.0, 0.0]),
    # F above the count on either side: all but the equal values go
    (5, [[], [2]], [0.0, 0.0]),
    # F = 0: nothing trimmed, the conventional (a2) consensus: 3 + 1 - 2 + 10, 1 + 0 + 5 - 1
    (0, [[1, 2, 3, 4], [1, 2, 3, 4]], [12.0, 5.0]),
])
def test_the_trimmed_sets_and_the_law_at_a_state_computed_by_hand(F, kept, u0):
    assert _kept_of_0(F) == kept
    u = wmsr_accel(_geo(), _geo().adj, R_M, E, F)
    assert u[0] == pytest.approx(u0, abs=1e-9)


def test_a_value_equal_to_its_own_is_never_trimmed():
    vel = VEL_MPS.copy()
    vel[1:, 1] = 0.0                       # every neighbour's y equals agent 0's
    for F in (1, 3, 10):
        keep = kept_mask(_geo(vel), _geo(vel).adj, F)[0]
        assert keep[1:, 1].all()


def test_trimming_removes_an_outlier_the_conventional_law_follows():
    """Agent 4's x = 10 m/s pulls (a2) by 10 m/s^2; W-MSR with F = 1 does not see it."""
    vel = VEL_MPS.copy()
    vel[4, 0] = 1000.0
    geo = _geo(vel)
    assert conventional_accel(geo, geo.adj, R_M, E)[0, 0] == pytest.approx(1002.0)
    assert wmsr_accel(geo, geo.adj, R_M, E, 1)[0, 0] == pytest.approx(4.0)


@pytest.mark.parametrize("F", [0, 1, 2, 4])
def test_the_sorted_sum_is_the_sum_over_the_kept_set(F):
    """wmsr_accel sums by sorting; kept_mask is the set it must equal, on random states
    with ties (velocities rounded to 1 m/s) and neighbours in both directions."""
    rng = np.random.default_rng(F)
    for _ in range(5):
        pos = rng.uniform(0.0, 60.0, (12, 2))
        vel = np.round(rng.normal(30.0, 3.0, (12, 2)))
        geo = geometry(pos, vel, R_M, E=E)
        keep = kept_mask(geo, geo.adj, F)
        by_set = np.where(keep, -geo.v_ij, 0.0).sum(axis=1)
        np.testing.assert_allclose(trimmed_consensus(geo, geo.adj, F), by_set, atol=1e-12)
        assert geo.adj.sum() > 12


def test_with_F_0_it_is_the_conventional_law_in_every_row():
    geo = _geo()
    np.testing.assert_allclose(wmsr_accel(geo, geo.adj, R_M, E, 0),
                               conventional_accel(geo, geo.adj, R_M, E), rtol=1e-13, atol=1e-12)
    with pytest.raises(ValueError, match="F must be >= 0"):
        kept_mask(geo, geo.adj, -1)


def test_F_is_a_scenario_key_checked_like_the_others():
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    assert sc.flocking_config().wmsr_F == 1                      # default, no [wmsr] section
    assert apply_overrides(sc, ["wmsr.F=3"]).flocking_config().wmsr_F == 3
    with pytest.raises(ScenarioError, match=r"\[wmsr\]\.F must be >= 0"):
        apply_overrides(sc, ["wmsr.F=-1"])
    with pytest.raises(ScenarioError, match=r"\[wmsr\]\.F"):
        apply_overrides(sc, ["wmsr.F=1.5"])


def test_a_run_is_determined_by_its_seed(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    runs = [run_scenario(sc, tmp_path / f"r{k}", controller="wmsr", duration_s=3.0, seed=seed,
                         record=False) for k, seed in enumerate((4, 4, 5))]
    a, b, c = (r["final"]["velocities_mps"] for r in runs)
    assert runs[0]["controller"] == "wmsr" and runs[0]["estimate"]["k_hat"] is None
    assert a == b and a != c
    assert runs[0]["min_separation_m"] == runs[1]["min_separation_m"]

"""Where the paper's printed equations and its proof disagree (docs/paper_notes.md)."""
import numpy as np
import pyarrow.parquet as pq

from cosim.config.scenario import load_scenario

from .conftest import FIRST_GAMMA, SCENARIOS, edited, run_scenario


def _H(run_dir):
    return np.array(pq.read_table(run_dir / "swarm.parquet").column("H").to_numpy())


def test_printed_estimator_sign_makes_H_rise_and_the_proof_sign_does_not(tmp_path):
    """(estimate) as printed adds the cross term of dH/dt instead of cancelling it. Shown at
    Gamma_k = diag(0.1, 0.1, 1e5), where the estimate moves fast; at the shipped 1/100 of it
    the printed sign's paper_13uav run happens to stay contained (paper note 1)."""
    gamma = str(FIRST_GAMMA)
    proof = run_scenario(edited("paper_13uav.toml", gamma_diag=gamma), tmp_path / "p",
                         duration_s=3.0)
    printed = run_scenario(edited("paper_13uav.toml", sign='"printed"', gamma_diag=gamma),
                           tmp_path / "q", duration_s=3.0)
    assert proof["exit_code"] == 0
    h_p, h_q = _H(tmp_path / "p"), _H(tmp_path / "q")
    assert np.max(h_p) < h_p[0] * (1 + 1e-3)
    assert np.max(h_q) > 100 * h_q[0]
    assert printed["outcome"] in ("escaped", "diverged", "collision")


def test_b3_as_printed_still_contains_a_purely_repulsive_agent(tmp_path):
    """(b3) summing over V_l drops the hat-V_{j i_f} terms the proof needs, yet
    with k_a = 0 < k_r UAV 6 centres itself in the polygon that Layer 2 forms
    among themselves, so the cage still closes (a finding, not a guarantee)."""
    v_g = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path / "g",
                       duration_s=20.0)
    v_l = run_scenario(edited("paper_13uav.toml", sum_over='"V_l"'), tmp_path / "l",
                       duration_s=20.0)
    assert v_g["final"]["containment_error_m"] < 0.5
    assert v_l["final"]["containment_error_m"] < 0.5
    assert v_l["final"]["positions_m"] != v_g["final"]["positions_m"]


def test_new_edges_at_R_break_the_proofs_assumption(tmp_path):
    """With edges created at R (the literal sensing model) a new neighbour is
    pulled in by (E1) near its maximum E: a Layer-3 UAV is flung into UAV 6's
    sensing disc within a second. With the hysteresis (edges form below 22 m)
    N(6) stays Layer 2."""
    lit = run_scenario(edited("paper_13uav.toml", edge_add_radius_m="25.455844122715710",
                              guard='"none"'), tmp_path / "lit", duration_s=3.0)
    hyst = run_scenario(edited("paper_13uav.toml", guard='"none"'), tmp_path / "h",
                        duration_s=3.0)
    assert lit["malicious_intrusion"]["steps"] > 0
    assert lit["malicious_intrusion"]["first_t_s"] < 1.0
    assert lit["outcome"] != "contained"
    assert hyst["malicious_intrusion"]["steps"] == 0
    assert hyst["edges_broken_ever"] == 0

"""flight_100uav's cage on JSBSim: the estimator's leakage keeps k_hat_r from settling
above the true k_r, which made the cage a self-propelled, turning group.

The case is the 5-UAV cage of scenarios/flight_100uav.toml alone (UAV 0 malicious at the
centre, Layer 2 = UAVs 1-4 on a square at 10.8 m, the 95 Layer-3 UAVs deleted) with the
initial velocities the 100-UAV run draws for those five (seed 1)::

              2
              |
        3 --- 0 --- 1        (UAV 0 malicious; 1-4 Layer 2, 10.8 m)
              |
              4

Without the leakage (``[estimator].leakage_per_s = 0``) the cross term of (estimate)
integrates the formation transient into k_hat_r = 12.3 by 6 s (true 10) and the cage
keeps turning right at 3.3 deg/s at 8 s (heading 39.8 -> -20.6 deg by 20 s); with the
shipped sigma = 0.3, k_hat_r is at most 3.9 from 6 s on and the turn 0.96 deg/s at 8 s
(sigma = 1: 1.1 and 0.85; docs/scale.md, "The aircraft swarm at 100 UAVs").
8 simulated seconds on JSBSim, ~10 s of test time.
"""
import numpy as np
import pytest

from controllers.swarm import SwarmController, preset
from cosim.config.initial import InitialState, initial_state
from cosim.plants.registry import make_plant
from cosim.loop.runloop import setpoint_precision
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS

pytest.importorskip("jsbsim")

SEED = 1
CAGE = 5            # UAV 0 and its Layer 2
DURATION_S = 8.0


def _cage_alone(leakage_per_s=None):
    """(k_hat (n, 3), heading of UAV 0 (n,) rad, t (n,) s) of the cage alone on JSBSim."""
    full = load_scenario(SCENARIOS / "flight_100uav.toml")
    ini = initial_state(full, SEED)
    sets = {"swarm.n_agents": CAGE, "initial.positions_m": ini.pos_m[:CAGE].tolist()}
    if leakage_per_s is not None:
        sets["estimator.leakage_per_s"] = leakage_per_s
    sc = apply_overrides(full, sets)
    init = InitialState(ini.pos_m[:CAGE].copy(), ini.vel_mps[:CAGE].copy(),
                        ini.speed_mps[:CAGE].copy(), ini.heading_rad[:CAGE].copy(), [])
    ctrl = SwarmController(preset(sc.flocking_config(), "paper"), init.pos_m, init.vel_mps)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = make_plant("jsbsim", sc, init, dt, SEED)
    k_hat, heading = [], []
    try:
        st = plant.state()
        for _ in range(int(round(DURATION_S / dt)) + 1):
            info = ctrl.step(st.pos_m, st.vel_mps, dt, want_H=False)
            k_hat.append(info.k_hat)
            heading.append(np.arctan2(st.vel_mps[0, 1], st.vel_mps[0, 0]))
            plant.step(setpoint_precision(info.u_mps2))
            st = plant.state(extra=False)
    finally:
        plant.close()
    return np.array(k_hat), np.unwrap(heading), np.arange(len(heading)) * dt, ctrl


def test_flight_100uav_cage_settles_on_jsbsim():
    k_hat, heading, t, ctrl = _cage_alone()
    assert ctrl.cfg.estimator.leakage_per_s == 0.3          # as shipped
    assert list(ctrl.layers.layer2) == [1, 2, 3, 4] and ctrl.k_true[2] == 10.0
    late = t >= 6.0
    # the transient's k_hat_r is let go: below the true k_r from 6 s on (12.3 without)
    assert k_hat[late, 2].max() < 0.5 * ctrl.k_true[2]
    # and the cage stops turning: heading rate of UAV 0 over the last second
    rate_deg_s = np.degrees(heading[-1] - heading[t >= t[-1] - 1.0][0]) / 1.0
    assert abs(rate_deg_s) < 1.5                              # 3.3 deg/s without


def test_leakage_is_sigma_modification_and_zero_is_the_law_unchanged():
    """One step with leakage sigma = the reference step - dt sigma Gamma (k_hat - k_hat0);
    sigma = 0 is the step without the key, to the bit."""
    from controllers.estimator import EstimatorConfig, ParameterEstimator, estimator_step_reference

    rng = np.random.default_rng(3)
    gamma = np.diag([0.001, 0.001, 1.0])
    C, v_if, sum_dv = rng.normal(size=(2, 3)), rng.normal(size=2), rng.normal(size=2)
    C_F0, k0 = rng.normal(size=(2, 3)), np.array([0.7, 1.2, 8.0])     # k0 away from k_hat0
    out = {}
    for sigma in (None, 0.0, 1.5):
        kw = {} if sigma is None else {"leakage_per_s": sigma}
        est = ParameterEstimator(EstimatorConfig(10.0, gamma, np.ones(3), **kw), v_if + 0.3)
        est.k_hat[:], est.C_F[:] = k0, C_F0
        est.step(C, v_if, sum_dv, 0.02)
        out[sigma] = est.k_hat.copy()
    assert np.array_equal(out[None], out[0.0])
    ref = estimator_step_reference(v_if + 0.3, C_F0, k0, C, v_if, sum_dv, 10.0, gamma,
                                   "proof", 0.02)[2]
    np.testing.assert_allclose(out[1.5], ref - 0.02 * 1.5 * gamma @ (k0 - 1.0), rtol=0,
                               atol=1e-12)
    assert abs(out[1.5][2] - ref[2]) > 0.1                    # 0.21: the leakage acts on k_r

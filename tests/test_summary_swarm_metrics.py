"""summary.json's ``swarm_metrics``: the researchers' metrics of the run's own telemetry."""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.measure import swarm_metrics
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario


def test_summary_swarm_metrics_are_those_of_the_written_telemetry(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    s = run_scenario(sc, tmp_path, duration_s=3.0, record=False)
    m = s["swarm_metrics"]
    tel = pq.read_table(tmp_path / "telemetry.parquet")
    t = np.unique(tel.column("t_s").to_numpy())
    n = s["n_agents"]
    pos = np.stack([tel.column(c).to_numpy() for c in ("x_m", "y_m")], -1).reshape(len(t), n, 2)
    vel = np.stack([tel.column(c).to_numpy() for c in ("vx_mps", "vy_mps")],
                   -1).reshape(len(t), n, 2)
    sw = pq.read_table(tmp_path / "swarm.parquet")
    cont = sw.column("containment_error_m").to_numpy()
    ref = swarm_metrics.summarise(t, pos, vel, malicious=s["malicious"][0],
                                  R_m=s["sensing_radius_m"],
                                  collision_distance_m=sc["outcome"]["collision_distance_m"],
                                  containment_error_m=cont,
                                  containment_tol_m=sc["outcome"]["containment_tol_m"])
    assert set(m) == set(ref)
    for k, v in ref.items():
        if np.isfinite(v):
            assert m[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
        else:
            assert m[k] is None, k
    # swarm.parquet carries the same metrics per sample, from the same telemetry
    per = swarm_metrics.series(pos, vel, malicious=s["malicious"][0], R_m=s["sensing_radius_m"],
                               collision_distance_m=sc["outcome"]["collision_distance_m"])
    for k in swarm_metrics.SERIES:
        col = sw.column(k).to_numpy()
        assert col.shape == t.shape and np.all(np.isfinite(col)), k
        np.testing.assert_allclose(col, per[k], rtol=1e-12, atol=1e-12, err_msg=k)
    assert m["order_final"] == pytest.approx(per["order"][-1], abs=1e-12)
    assert m["union_min"] == pytest.approx(per["union"].min(), abs=1e-12)
    assert m["lambda2_norm_min"] == pytest.approx(per["lambda2_norm"].min(), abs=1e-12)
    assert np.ptp(per["order"]) > 1e-3        # a series that moves, not a constant
    # the paper's swarm keeps every normal agent connected and apart
    assert m["union_min"] == 1.0 and m["safety_min"] == 1.0
    assert 0.0 < m["lambda2_norm_final"] <= 1.0 and -1.0 <= m["order_final"] <= 1.0

"""Several malicious agents: the schema, the layers, the generator and a short run.

Layout of the generated scenarios (``cosim generate --malicious 2``), x axis to the right::

        L3  L3  L3  L3  L3  L3
      L2        L3        L2
    L2  M0  L2  L3  L2  M1  L2        M0, M1 malicious, 2 (R + margin) apart;
      L2        L3        L2          each L2 square senses one of them only;
        L3  L3  L3  L3  L3  L3        Layer 3 links the two groups

Each malicious agent has its own Layer 2, cage and estimator; Layer 3 is every other
normal agent. The layers refuse a normal agent within R of two malicious agents and a
malicious agent within R of another.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from controllers.layers import AssumptionViolation, assign_layers, layer_conflicts
from cosim.errors import ScenarioError
from cosim.config.generate import generate
from cosim.config.initial import initial_state
from cosim.measure.metrics import malicious_in_hull
from cosim.config.scenario import load_scenario, parse_scenario

from .conftest import ROOT, SCENARIOS, run_scenario

SHIPPED = SCENARIOS / "two_malicious_28uav.toml"


@pytest.fixture(scope="module")
def text11() -> str:
    """An 11-UAV scenario, UAVs 0 and 1 malicious (generated from paper_13uav's gains)."""
    return generate(11, malicious=2, base_scenario_path=SCENARIOS / "paper_13uav.toml")


def test_generated_two_groups_pass_the_checks_and_are_apart(text11):
    sc = parse_scenario(text11)
    assert sc.malicious_ids() == (0, 1)
    init = initial_state(sc, 1)
    assert init.violations == []
    layers = assign_layers(init.pos_m, [0, 1], sc.R_m)
    (m0, l2a), (m1, l2b) = layers.all_groups()
    assert (m0, m1) == (0, 1) and len(l2a) == len(l2b) == 4 and not set(l2a) & set(l2b)
    assert set(layers.layer3) == set(range(11)) - {0, 1} - set(l2a) - set(l2b)
    d = np.linalg.norm(init.pos_m[:, None] - init.pos_m[None], axis=-1)
    normal = [j for j in range(11) if j not in (0, 1)]
    assert ((d[[0, 1]][:, normal] < sc.R_m).sum(axis=0) <= 1).all()   # one range at most
    assert layers.roles(11).tolist()[:2] == [1, 1]


def test_generator_refuses_what_it_does_not_place():
    base = SCENARIOS / "paper_13uav.toml"
    with pytest.raises(ScenarioError, match=r"--n: --malicious 2 needs 15"):
        generate(14, dim=3, malicious=2, base_scenario_path=SCENARIOS / "paper_13uav_3d.toml")
    with pytest.raises(ScenarioError, match="ring"):
        generate(20, malicious=2, layout="ring", base_scenario_path=base)
    with pytest.raises(ScenarioError, match=r"--n: --malicious 3 needs 16"):
        generate(15, malicious=3, base_scenario_path=base)


def test_generated_two_groups_in_3d_are_octahedra_each_holding_its_malicious_agent():
    """--dim 3 --malicious 2: each malicious agent strictly inside the hull of its own six
    Layer-2 UAVs (a regular octahedron), no normal UAV within R of both."""
    text = generate(20, dim=3, malicious=2, base_scenario_path=SCENARIOS / "paper_13uav_3d.toml")
    sc = parse_scenario(text)
    init = initial_state(sc, 1)
    assert sc.dim == 3 and init.violations == [] and sc.malicious_ids() == (0, 1)
    (m0, l2a), (m1, l2b) = assign_layers(init.pos_m, [0, 1], sc.R_m).all_groups()
    assert len(l2a) == len(l2b) == 6 and not set(l2a) & set(l2b)
    for m, l2 in ((m0, l2a), (m1, l2b)):
        assert malicious_in_hull(init.pos_m, m, list(l2))
        r = np.linalg.norm(init.pos_m[list(l2)] - init.pos_m[m], axis=1)
        assert np.ptp(r) < 1e-9                                   # all on one sphere
        assert np.allclose(init.pos_m[list(l2)].mean(axis=0), init.pos_m[m])  # centred
    d = np.linalg.norm(init.pos_m[:, None] - init.pos_m[None], axis=-1)
    normal = [j for j in range(20) if j not in (0, 1)]
    assert ((d[[0, 1]][:, normal] < sc.R_m).sum(axis=0) <= 1).all()


def test_per_agent_tables_fall_back_to_malicious(text11):
    sc = parse_scenario(text11 + "\n[malicious.1]\nk_a = 40.0\nk_r = 0.0\n")
    a0, a1 = sc.malicious_agents()
    base = sc["malicious"]
    assert (a0.gains.k_v, a0.gains.k_a, a0.gains.k_r) == (base["k_v"], base["k_a"], base["k_r"])
    assert (a1.id, a1.gains.k_v, a1.gains.k_a, a1.gains.k_r) == (1, base["k_v"], 40.0, 0.0)
    cfg = sc.flocking_config()
    assert cfg.malicious_ids() == (0, 1) and cfg.others[0].gains.k_a == 40.0
    sched = "\n[malicious.1]\nschedule = [{t_s = 2.0, k_v = 1.0, k_a = 1.0, k_r = 1.0}]\n"
    a0, a1 = parse_scenario(text11 + sched).malicious_agents()
    assert a0.gains_schedule == () and a1.gains_schedule[0][0] == 2.0


@pytest.mark.parametrize("edit, match", [
    (("", "\n[malicious.1]\nk_r = \"x\"\n"), r"\[malicious\.1\]\.k_r: expected a number"),
    (("", "\n[malicious.7]\nk_r = 1.0\n"), r"\[malicious\.7\]: '7' is not a malicious agent"),
    (("malicious = [0, 1]", "malicious = [0, 1, 0]"), r"\[swarm\]\.malicious: id\(s\) \[0\] "
                                                       "listed more than once"),
    (("malicious = [0, 1]", "malicious = [0, 11]"), r"\[swarm\]\.malicious: id 11 is not in"),
    (("", "\n[malicious.1]\nk_q = 1.0\n"), r"unknown key \[malicious\.1\]\.k_q"),
])
def test_bad_input_names_the_key(text11, edit, match):
    old, new = edit
    text = text11.replace(old, new) if old else text11 + new
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(text)


def test_cli_refuses_bad_input_in_one_line_and_creates_nothing(tmp_path, text11):
    bad = tmp_path / "bad.toml"
    bad.write_text(text11 + "\n[malicious.1]\nk_r = \"x\"\n")
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(bad), "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "[malicious.1].k_r" in lines[0]
    assert not out.exists()


def _moved(text: str, uav: int, xy: tuple[float, float]) -> str:
    """The scenario text with UAV ``uav``'s initial position row replaced."""
    rows = text.split("\n")
    k = next(i for i, r in enumerate(rows) if r.strip().startswith("[") and f"# {uav:<4d}" in r)
    rows[k] = f"  [{xy[0]:10.3f}, {xy[1]:10.3f}],  # {uav:<4d} moved"
    return "\n".join(rows)


def test_layers_refuse_a_normal_agent_in_two_ranges(text11):
    sc = parse_scenario(text11)
    pos = sc.positions_m()
    mid = 0.5 * (pos[0] + pos[1])
    pos_bad = pos.copy()
    pos_bad[1] = pos[0] + [sc.R_m + 5.0, 0.0]   # UAV 1 near enough for UAV 0's square
    msgs = layer_conflicts(pos_bad, [0, 1], sc.R_m)
    assert msgs and "two malicious agents' sensing ranges" in msgs[0] and "agent 2" in msgs[0]
    with pytest.raises(AssumptionViolation, match="agent 2 senses"):
        assign_layers(pos_bad, [0, 1], sc.R_m)
    # through the scenario: a one-line ScenarioError naming the agents, not waivable
    text = _moved(text11, 1, tuple(pos_bad[1]))
    with pytest.raises(ScenarioError, match=r"\[swarm\]\.malicious: normal agents in two"):
        initial_state(parse_scenario(text), 1, allow_violations=True)
    assert np.linalg.norm(mid - pos[0]) > sc.R_m   # the generated one was apart


def test_layers_refuse_a_malicious_agent_in_anothers_range(text11):
    sc = parse_scenario(text11)
    pos = sc.positions_m()
    pos[1] = pos[0] + [0.5 * sc.R_m, 0.0]
    msgs = layer_conflicts(pos, [0, 1], sc.R_m)
    assert "malicious agents sense each other at t = 0: [(0, 1)]" in msgs[0]


@pytest.fixture(scope="module")
def shipped_run(tmp_path_factory):
    sc = load_scenario(SHIPPED)
    out = tmp_path_factory.mktemp("two")
    return sc, run_scenario(sc, out, duration_s=4.0) | {"out": out}


def test_shipped_scenario_closes_both_cages(shipped_run):
    sc, s = shipped_run
    assert s["exit_code"] == 0 and s["malicious"] == [0, 1]
    init = np.array(s["initial"]["positions_m"])
    each = s["final"]["per_malicious"]
    assert [e["id"] for e in each] == [0, 1]
    radius = s["cage"]["radius_m"]
    for e in each:
        d0 = np.linalg.norm(init[e["layer2"]] - init[e["id"]], axis=1)
        assert e["containment_error_m"] < 0.2 * float(np.max(np.abs(d0 - radius)))
        assert not e["escaped"] and len(e["layer2"]) == 4 and len(e["k_hat"]) == 3
        assert sorted(e["cage"]["members"]) == e["layer2"]
    # the single-agent keys are the worst of the two
    assert s["final"]["containment_error_m"] == max(e["containment_error_m"] for e in each)
    assert s["min_separation_m"] > sc["outcome"]["collision_distance_m"]
    assert each[0]["k_true"] != each[1]["k_true"]    # two types of malicious agent


def test_recording_and_figure_show_each_cage(shipped_run):
    from cosim.output.report import _cages

    from .test_recording import _contents

    _, s = shipped_run
    entities = _contents(s["out"] / "recording.rrd")[0]
    assert {"/world/cage", "/world/cage_uav1", "/world/cage_uav1/vertices"} <= set(entities)
    assert [i for i, _ in _cages(s)] == [0, 1]


def test_recording_has_each_malicious_agents_plots(shipped_run):
    """The recording's Distance and Estimate, H tabs have Fig. 5, k_hat and H of each
    malicious agent, titled with its id, their values those of swarm.parquet's
    ``<name>.<id>`` columns; each agent's containment error is a metric of its own."""
    import pyarrow.parquet as pq

    from .test_recording import _blueprint_views, _contents, _logged, _series_names

    _, s = shipped_run
    path = s["out"] / "recording.rrd"
    entities = _contents(path)[0]
    views, containers = _blueprint_views(path)
    by_origin = {v["origin"]: v for v in views.values() if v["class"] == "TimeSeries"}
    sw = pq.read_table(s["out"] / "swarm.parquet").to_pydict()
    for e in s["final"]["per_malicious"]:
        i = e["id"]
        fig5 = by_origin[f"/plots/distance_to_malicious/uav{i}"]
        assert fig5["name"] == f"Fig. 5: distance from UAV {i} (m)"
        names = _series_names(path, entities, fig5["origin"])
        assert {f"UAV {j}" for j in e["layer2"]} <= set(names) and f"UAV {i}" not in names
        for c, gain in zip("var", ("k_v", "k_a", "k_r")):
            view = by_origin[f"/plots/estimate/uav{i}/{gain}"]
            assert view["name"].startswith(f"UAV {i}: {gain}")
            got = _logged(path, f"/plots/estimate/uav{i}/{gain}/k_hat", "Scalars:scalars")
            assert [v[0] for _, v in sorted(got.items())] == sw[f"k_hat_{c}.{i}"]
        H = _logged(path, f"/plots/lyapunov/uav{i}/H", "Scalars:scalars")
        assert [v[0] for _, v in sorted(H.items())] == sw[f"H.{i}"]
        assert by_origin[f"/plots/lyapunov/uav{i}"]["name"].startswith(f"UAV {i}: ")
        cont = by_origin[f"/plots/metrics/containment_error_m.{i}"]
        assert cont["name"] == f"containment error (m), UAV {i}"
    # the first agent's unsuffixed copies are not drawn a second time
    assert "/plots/estimate/k_v" not in by_origin and "/plots/lyapunov" not in by_origin
    assert "/plots/metrics/containment_error_m" not in by_origin
    assert {"Distance", "Estimate, H", "Metrics"} <= set(containers)


def test_telemetry_and_figure_have_every_malicious_agents_estimate(shipped_run, monkeypatch):
    """swarm.parquet: k_hat, H and the containment error of each malicious agent as
    ``<name>.<id>`` (the unsuffixed columns are the first's); the last sample's equal the
    summary's per-agent values; Fig. estimate draws one estimate per agent."""
    import pyarrow.parquet as pq
    from matplotlib.figure import Figure

    from cosim.output import report

    _, s = shipped_run
    sw = pq.read_table(s["out"] / "swarm.parquet").to_pydict()
    for e in s["final"]["per_malicious"]:
        i = e["id"]
        assert [sw[f"k_hat_{c}.{i}"][-1] for c in "var"] == e["k_hat"]
        assert sw[f"containment_error_m.{i}"][-1] == pytest.approx(e["containment_error_m"],
                                                                    rel=1e-9)
        assert np.all(np.isfinite(sw[f"H.{i}"]))
    assert sw["k_hat_v.0"] == sw["k_hat_v"] and sw["H.0"] == sw["H"]
    assert sw["H.0"] != sw["H.1"]   # two groups (their k_hat barely moves here: the scenario)
    labels = []
    real = Figure.savefig

    def savefig(self, *a, **kw):
        labels.extend(t.get_text() for ax in self.axes if ax.get_legend()
                      for t in ax.get_legend().get_texts())
        return real(self, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    sv, a = report._load_for_figures(s["out"])
    report.fig_estimate(sv, a, s["out"] / "estimate_check.png")
    for i in (0, 1):
        assert any(x.startswith("estimate") and x.endswith(f"UAV {i}") for x in labels), labels
        assert f"containment error (m), UAV {i}" in labels
    # Fig. 5: each malicious agent's distances to its own Layer 2 in colour
    labels.clear()
    report.fig5(sv, a, s["out"] / "fig5_check.png")
    for e in s["final"]["per_malicious"]:
        for j in e["layer2"]:
            assert f"UAV {e['id']}-{j} (Layer 2)" in labels, labels


def test_one_malicious_summary_has_one_entry_equal_to_its_keys(tmp_path):
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path,
                     duration_s=0.2, record=False)
    (e,) = s["final"]["per_malicious"]
    assert e["id"] == s["malicious"][0] == 6 and e["layer2"] == s["layer2"]
    assert e["containment_error_m"] == s["final"]["containment_error_m"]
    assert e["k_hat"] == s["estimate"]["k_hat"]
    json.dumps(s)   # JSON-clean


def test_guard_force_is_the_kernels_barrier():
    """The barrier of the malicious agents after the first (controllers.adaptive.guard_force)
    is the one the Layer-3 kernel applies for the first."""
    from controllers.adaptive import guard_force, layer3_accel
    from controllers.graph import geometry

    rng = np.random.default_rng(3)
    pos = rng.uniform(-40.0, 40.0, (9, 2))
    vel = rng.uniform(-2.0, 2.0, (9, 2))
    R, rho = 25.0, 29.0
    geo = geometry(pos, vel, R, None, None, 10000.0)
    rows = np.arange(1, 9)
    cols = np.ones(9, dtype=bool)
    cols[0] = False

    def accel(guard):
        return layer3_accel(geo, rows, cols, np.zeros((9, 9)), 1.0, R, 10000.0, "sat", 0.05,
                            0.01, None, guard)

    with_guard, without = accel((0, rho, 1.0)), accel(None)
    f = guard_force(geo, rows, 0, R, rho, 1.0)
    assert np.abs(f).max() > 0.0
    assert np.allclose(without - f, with_guard, rtol=1e-12, atol=1e-12)

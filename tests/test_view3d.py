"""A 3-D run's recording and figures show the height; a planar run's stay planar.

paper_13uav_3d for 1 s (ideal plant, R^3)::

         z
         |   Layer 3 (six, ~31 m out)
         |  /
    Layer 2 octahedron (six) around UAV 6
         |
         +------ x

Read back: every logged 3-D position against telemetry (x, y, z), the desired
cage's octahedron edges, the altitude series, the 3-D views of the blueprint
(none in a planar run); the figures' 3-D panel and altitude row by their artists.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim.output.recording import cage_edges
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario

pytest.importorskip("rerun")
from .test_recording import _blueprint_views, _contents, _logged, _telemetry  # noqa: E402

DURATION_S = 1.0


@pytest.fixture(scope="module")
def run3d(tmp_path_factory):
    out = tmp_path_factory.mktemp("v3d")
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav_3d.toml"), out,
                     duration_s=DURATION_S, report=False)
    assert s["exit_code"] == 0
    return out, s


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    out = tmp_path_factory.mktemp("v2d")
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), out, duration_s=0.2,
                     report=False)
    assert s["exit_code"] == 0
    return out, s


def _xyz(tel) -> np.ndarray:
    return np.stack([tel["x_m"], tel["y_m"], tel["z_m"]], axis=2).astype(np.float32)


def test_every_logged_3d_position_is_the_telemetry(run3d):
    """UAVs, velocity arrows' origins and the trails' ends equal telemetry (x, y, z) at
    every sample; the view around UAV 6 holds the same positions relative to it."""
    out, s = run3d
    path = out / "recording.rrd"
    t_ns, tel = _telemetry(out)
    want = _xyz(tel)                                                      # (S, N, 3)
    assert np.ptp(want[..., 2]) > 10.0                                   # z really varies
    got = _logged(path, "/world/uav", "Points3D:positions")
    assert sorted(got) == t_ns.tolist()
    np.testing.assert_array_equal(np.array([got[k] for k in t_ns], np.float32), want)
    arrows = _logged(path, "/world/uav/velocity", "origins")
    np.testing.assert_array_equal(np.array([arrows[k] for k in t_ns], np.float32), want)
    trails = _logged(path, "/world/uav/trail", "strips")
    for n, k in enumerate(t_ns):
        ends = np.array([strip[-1] for strip in trails[k]], np.float32)
        np.testing.assert_array_equal(ends, want[n])
    i_f = s["malicious"][0]
    rel = _logged(path, "/follow/uav", "positions")
    np.testing.assert_allclose(np.array([rel[k] for k in t_ns]), want - want[:, i_f:i_f + 1],
                               atol=1e-3)


def test_the_3d_cage_is_the_octahedron_around_uav6(run3d):
    """The cage's strips are the octahedron's 12 edges (never a pair of opposite
    vertices), placed at UAV 6 + the desired offsets at every sample."""
    out, s = run3d
    off = np.asarray(s["cage"]["offsets_m"])
    pairs = cage_edges(off)
    assert len(pairs) == 12
    d = np.linalg.norm(off[pairs[:, 0]] - off[pairs[:, 1]], axis=1)
    np.testing.assert_allclose(d, np.sqrt(2) * s["cage"]["radius_m"], rtol=1e-9)
    t_ns, tel = _telemetry(out)
    pos = _xyz(tel).astype(float)
    i_f = s["malicious"][0]
    strips = _logged(out / "recording.rrd", "/world/cage", "strips")
    verts = _logged(out / "recording.rrd", "/world/cage/vertices", "positions")
    for n in (0, len(t_ns) - 1):
        segs = np.array(strips[t_ns[n]])                                 # (12, 2, 3)
        want = pos[n, i_f] + off[pairs]
        np.testing.assert_allclose(segs, want, atol=1e-3)
        np.testing.assert_allclose(np.array(verts[t_ns[n]]), pos[n, i_f] + off, atol=1e-3)


def test_altitude_series_and_3d_views(run3d):
    """An Altitude tab plots every UAV's z (the telemetry's own); the map and the view
    around UAV 6 are 3-D views, and no 2-D view is left."""
    out, s = run3d
    path = out / "recording.rrd"
    t_ns, tel = _telemetry(out)
    z = _logged(path, "/plots/altitude/z", "scalars")
    np.testing.assert_array_equal([z[k] for k in t_ns], tel["z_m"])
    names = _logged(path, "/plots/altitude/z", "SeriesLines:names")[None][0]
    assert names == [f"UAV {i}" for i in range(s["n_agents"])]
    views, containers = _blueprint_views(path)
    assert "Altitude" in containers
    assert any(v["origin"] == "/plots/altitude/z" for v in views.values())
    spatial = {v["origin"]: v for v in views.values() if v["class"] in ("2D", "3D")}
    assert {o: v["class"] for o, v in spatial.items()} == {"/world": "3D", "/follow": "3D"}
    assert "z up" in spatial["/world"]["name"]
    assert f"UAV {s['malicious'][0]}" in spatial["/follow"]["name"]


def test_a_planar_run_has_no_3d_view_and_no_altitude(run2d):
    out, _ = run2d
    path = out / "recording.rrd"
    views, containers = _blueprint_views(path)
    assert {v["class"] for v in views.values() if v["class"] in ("2D", "3D")} == {"2D"}
    assert "Altitude" not in containers
    entities, _, _ = _contents(path)
    assert not [e for e in entities if e.startswith("/plots/altitude")]
    got = _logged(path, "/world/uav", "positions")
    assert {np.shape(v)[-1] for v in got.values()} == {2}


def _figures(monkeypatch, run_dir) -> dict:
    """{file name: Figure} of the report, drawn but not rendered (savefig captured)."""
    from matplotlib.figure import Figure

    from cosim.output.report import write_report

    figs = {}
    monkeypatch.setattr(Figure, "savefig",
                        lambda self, path, *a, **kw: figs.__setitem__(
                            path.name.replace(".partial", ""), self) or path.write_bytes(b""))
    write_report(run_dir)
    return figs


def _axes3d(fig):
    return [ax for ax in fig.axes if ax.name == "3d"]


def test_report_of_a_3d_run_draws_its_height(run3d, monkeypatch):
    """Fig. 6 gets a 3-D panel with each UAV at its (x, y, z) at the snapshot, the
    octahedron's 12 edges; Fig. 4 an altitude row with every UAV's z over time."""
    pytest.importorskip("matplotlib")
    from cosim.output.rundir import load_run

    out, s = run3d
    _, a = load_run(out)
    figs = _figures(monkeypatch, out)
    (ax,) = _axes3d(figs["fig6_flocking_t4.png"])
    k = len(a["t_s"]) - 1                                     # the run ends before 4 s
    for i in range(s["n_agents"]):
        (sc,) = [c for c in ax.collections if c.get_gid() == f"uav{i}"]
        np.testing.assert_allclose(np.ravel(sc._offsets3d), a["pos_m"][k, i])
    cage = [ln for ln in ax.lines if ln.get_gid() == "cage"]
    assert len(cage) == 12
    assert ax.get_zlabel() == "z (m, up)"
    assert [ln for ln in ax.lines if ln.get_gid() == "edge_malicious"]
    fig4 = figs["fig4_velocities_controls.png"]
    top = fig4.axes[0]
    assert top.get_title() == "altitude z"
    z = np.array([ln.get_ydata() for ln in top.lines]).T                 # (S, N), draw order
    assert sorted(map(tuple, z.T.round(9))) == sorted(map(tuple, a["pos_m"][:, :, 2].T.round(9)))


def test_report_of_a_planar_run_has_no_3d_panel(run2d, monkeypatch):
    out, _ = run2d
    figs = _figures(monkeypatch, out)
    assert not _axes3d(figs["fig6_flocking_t4.png"])
    assert len(figs["fig6_flocking_t4.png"].axes) == 1
    assert "altitude" not in figs["fig4_velocities_controls.png"].axes[0].get_title()

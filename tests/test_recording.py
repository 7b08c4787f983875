"""The rerun recording of a short run reads back with rerun's own reader."""
from __future__ import annotations

import numpy as np
import pytest

from cosim.recording import recording_id
from cosim.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

DURATION_S = 1.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    out = tmp_path_factory.mktemp("rec")
    summary = run_scenario(sc, out, duration_s=DURATION_S)
    assert summary["exit_code"] == 0
    return out, summary


def _contents(path):
    """entity paths, timelines, and the sim_time range (s) of a recording."""
    entities, timelines, t = set(), set(), []
    for ch in RrdReader(path).store().stream():
        entities.add(ch.entity_path)
        timelines |= set(ch.timeline_names)
        rb = ch.to_record_batch()
        if "sim_time" in rb.schema.names:
            col = rb.column(rb.schema.names.index("sim_time"))
            t.append(col.cast("int64").to_numpy() / 1e9)
    t = np.concatenate(t)
    return entities, timelines, (float(t.min()), float(t.max()))


def test_recording_reads_back(recorded):
    out, s = recorded
    path = out / "recording.rrd"
    assert path.is_file()
    entities, timelines, (t0, t1) = _contents(path)
    for i in range(s["n_agents"]):
        assert f"/world/uav/{i:02d}" in entities
        assert f"/world/uav/{i:02d}/trail" in entities
        for series in ("velocity/x", "velocity/y", "control/x", "control/y"):
            assert f"/plots/{series}/uav{i:02d}" in entities
    for j in s["layer2"]:
        assert f"/plots/distance_to_malicious/uav{j:02d}" in entities
    for name in ("/world/edges", "/world/cage", "/plots/distance_to_malicious/target",
                 "/plots/estimate/k_v/k_hat", "/plots/estimate/k_a/k_hat",
                 "/plots/estimate/k_r/k_hat", "/plots/estimate/k_r/k_true",
                 "/plots/lyapunov/H", "/plots/metrics/velocity_spread_mps",
                 "/plots/metrics/containment_error_m", "/plots/metrics/min_separation_m"):
        assert name in entities, name
    # only simulated time: no wall-clock log_time / log_tick
    assert timelines == {"sim_time", "step"}
    assert t0 == 0.0
    assert t1 == pytest.approx(s["sim_time_s"], abs=1e-9)
    assert t1 == pytest.approx(DURATION_S, abs=1e-9)


def test_recording_id_is_stable_and_blueprint_included(recorded):
    out, s = recorded
    r = RrdReader(out / "recording.rrd")
    (entry,) = r.recordings()
    assert entry.recording_id == recording_id(s["scenario"], s["controller"], s["plant"],
                                              s["seed"])
    assert entry.recording_id == recording_id("paper_13uav", "paper", "ideal", 1)
    assert entry.recording_id != recording_id("paper_13uav", "conventional", "ideal", 1)
    (bp,) = r.blueprints()
    origins = set()
    for ch in r.store(store=bp).stream():
        rb = ch.to_record_batch()
        if "ViewBlueprint:space_origin" in rb.schema.names:
            col = rb.column(rb.schema.names.index("ViewBlueprint:space_origin"))
            origins.update(x for row in col.to_pylist() for x in (row or []))
    # the default layout: the map, the view around the malicious agent, the time series
    for origin in ("/world", "/world/follow", "/plots/velocity/x", "/plots/control/x",
                   "/plots/distance_to_malicious", "/plots/estimate/k_r", "/plots/lyapunov"):
        assert origin in origins, origin


def test_no_record(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    run_scenario(sc, tmp_path, duration_s=0.1, record=False)
    assert (tmp_path / "summary.json").is_file()
    assert not (tmp_path / "recording.rrd").exists()


def test_replay_says_how_to_install_a_missing_viewer(recorded, monkeypatch, capsys):
    from cosim import cli_report
    from cosim.cli import main

    out, _ = recorded
    monkeypatch.setattr(cli_report, "find_viewer", lambda: None)
    assert main(["replay", str(out)]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install rerun-sdk" in err


def test_replay_starts_the_viewer_on_the_recording(recorded, monkeypatch):
    from cosim import cli_report
    from cosim.cli import main

    out, _ = recorded
    calls = []
    monkeypatch.setattr(cli_report, "find_viewer", lambda: "/usr/bin/rerun-viewer")
    monkeypatch.setattr(cli_report.subprocess, "call", lambda argv: calls.append(argv) or 0)
    assert main(["replay", str(out)]) == 0
    assert calls == [["/usr/bin/rerun-viewer", str(out / "recording.rrd")]]


def test_replay_of_a_dir_without_recording(tmp_path, capsys):
    from cosim.cli import main

    assert main(["replay", str(tmp_path)]) != 0
    assert "no recording.rrd" in capsys.readouterr().err


def test_jsbsim_recording_shows_attitude(tmp_path):
    """For JSBSim runs the scene carries each UAV's attitude (its wing, by roll and yaw),
    and the attitude angles are time series too."""
    pytest.importorskip("jsbsim")
    s = run_scenario(load_scenario(SCENARIOS / "flight_13uav.toml"), tmp_path, plant="jsbsim",
                     duration_s=0.5)
    assert s["exit_code"] == 0
    entities, _, (t0, t1) = _contents(tmp_path / "recording.rrd")
    for i in range(s["n_agents"]):
        assert f"/world/uav/{i:02d}/wings" in entities
    assert any("roll_rad" in e for e in entities) and any("yaw_rad" in e for e in entities)
    assert t1 == pytest.approx(0.5)

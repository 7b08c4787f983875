"""The rerun recording of a short run reads back with rerun's own reader.

What is read back: the logged values (positions, velocities, controls, metrics)
against telemetry.parquet / swarm.parquet, and the default blueprint (views,
origins, bounds, the north-up mirror, legends, time axes) a user opens it with.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections import defaultdict

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.output.recording import FOLLOW_HALF_M, TRAIL_S, recording_id, recording_name
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario

pytest.importorskip("rerun")
from rerun.chunk import RrdReader

DURATION_S = 3.0


@pytest.fixture(scope="module")
def recorded_by_run(tmp_path_factory):
    """A short run that writes its own recording."""
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    out = tmp_path_factory.mktemp("rec")
    summary = run_scenario(sc, out, duration_s=DURATION_S, report=False)
    assert summary["exit_code"] == 0
    return out, summary


@pytest.fixture(scope="module")
def recorded_from_disk(tmp_path_factory):
    """The same run with --no-record, then ``cosim record DIR`` from its files."""
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    out = tmp_path_factory.mktemp("rec_disk")
    summary = run_scenario(sc, out, duration_s=DURATION_S, report=False, record=False)
    assert summary["exit_code"] == 0 and not (out / "recording.rrd").exists()
    assert main(["record", str(out), "--quiet"]) == 0
    return out, summary


@pytest.fixture(scope="module", params=["run", "record"])
def recorded(request):
    """Every test of the recording's content, on the run's and on cosim record's."""
    return request.getfixturevalue("recorded_by_run" if request.param == "run"
                                   else "recorded_from_disk")


def _canonical(path):
    """Every logged value of a recording as sorted text rows (entity, static, index values,
    component, value): what a viewer shows, without the row and chunk ids that are new in
    every recording, or how the rows fall into chunks."""
    out = []
    for ch in RrdReader(path).store().stream():
        rb = ch.to_record_batch()
        kinds = [(rb.schema.field(i).metadata or {}).get(b"rerun:kind", b"").decode()
                 for i in range(rb.num_columns)]
        index = [i for i, k in enumerate(kinds) if k == "index"]
        cols = {i: rb.column(i).to_pylist() for i, k in enumerate(kinds)
                if k in ("index", "data")}
        for row in range(rb.num_rows):
            key = tuple((rb.schema.names[i], cols[i][row]) for i in index)
            out += [repr((ch.entity_path, ch.is_static, key, rb.schema.names[i], v))
                    for i, k in enumerate(kinds) if k == "data"
                    for v in (cols[i][row],) if v is not None]
    return sorted(out)


def _canonical_blueprint(path):
    """The blueprint's views and containers (:func:`_blueprint_views`) without their ids,
    which are new in every recording."""
    views, containers = _blueprint_views(path)
    return sorted(repr(sorted(v.items())) for v in views.values()), sorted(map(repr, containers))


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


def _column(rb, suffix):
    names = [n for n in rb.schema.names if n.endswith(suffix)]
    assert len(names) == 1, (suffix, rb.schema.names)
    return rb.column(rb.schema.names.index(names[0])).to_pylist()


def _logged(path, entity, suffix):
    """{sim_time (ns): value} of one component of one entity, over all its chunks."""
    out = {}
    for ch in RrdReader(path).store().stream():
        if ch.entity_path != entity:
            continue
        rb = ch.to_record_batch()
        if not any(n.endswith(suffix) for n in rb.schema.names):
            continue
        if "sim_time" not in rb.schema.names:
            out[None] = _column(rb, suffix)
            continue
        t = rb.column(rb.schema.names.index("sim_time")).cast("int64").to_pylist()
        out.update(zip(t, _column(rb, suffix)))
    return out


def _static(path, entity, suffix):
    """The (first) static value of one component of one entity."""
    return _logged(path, entity, suffix)[None][0]


def _telemetry(out):
    """(t_ns (S,), {column: (S, N)}) of telemetry.parquet, rows sorted by (step, agent)."""
    import pyarrow.compute as pc

    tab = pq.read_table(out / "telemetry.parquet")
    tab = tab.take(pc.sort_indices(tab, sort_keys=[("step", "ascending"),
                                                   ("agent", "ascending")]))
    n = len(pc.unique(tab.column("agent")))
    cols = {c: tab.column(c).to_numpy().reshape(-1, n) for c in tab.column_names}
    return np.round(cols["t_s"][:, 0] * 1e9).astype(np.int64), cols


def test_recording_reads_back(recorded):
    out, s = recorded
    path = out / "recording.rrd"
    assert path.is_file()
    entities, timelines, (t0, t1) = _contents(path)
    # one entity per kind of thing (all UAVs as its instances), one per plot
    for name in ("/world/uav", "/world/uav/trail", "/world/uav/path", "/world/uav/velocity",
                 "/plots/velocity/x", "/plots/velocity/y", "/plots/control/x",
                 "/plots/control/y", "/plots/distance_to_malicious/uav",
                 "/world/edges", "/world/edges/malicious", "/world/cage", "/world/grid",
                 "/follow/grid", "/plots/distance_to_malicious/target",
                 "/plots/estimate/k_v/k_hat", "/plots/estimate/k_a/k_hat",
                 "/plots/estimate/k_r/k_hat", "/plots/lyapunov/H",
                 "/plots/metrics/velocity_spread_mps",
                 "/plots/metrics/containment_error_m", "/plots/metrics/min_separation_m"):
        assert name in entities, name
    # only simulated time: no wall-clock log_time / log_tick
    assert timelines == {"sim_time", "step"}
    assert t0 == 0.0
    assert t1 == pytest.approx(s["sim_time_s"], abs=1e-9)
    assert t1 == pytest.approx(DURATION_S, abs=1e-9)


def test_logged_values_are_the_telemetry(recorded):
    """Every UAV's logged position (x east, y north: not mirrored, not swapped), velocity
    and control equal telemetry.parquet at every sample (positions as float32, the
    type rerun stores them in); the metrics equal swarm.parquet."""
    out, s = recorded
    path = out / "recording.rrd"
    t_ns, tel = _telemetry(out)
    n = s["n_agents"]
    got = _logged(path, "/world/uav", "positions")
    assert sorted(got) == t_ns.tolist()
    xy = np.array([got[k] for k in t_ns])                                # (S, N, 2)
    want = np.stack([tel["x_m"], tel["y_m"]], axis=2).astype(np.float32)
    assert xy.shape == (len(t_ns), n, 2)
    np.testing.assert_array_equal(xy.astype(np.float32), want)
    assert not np.allclose(xy[..., 0], xy[..., 1])                      # a swap would show
    for key, col in (("velocity/x", "vx_mps"), ("velocity/y", "vy_mps"),
                     ("control/x", "ux_mps2"), ("control/y", "uy_mps2")):
        v = _logged(path, f"/plots/{key}", "scalars")
        np.testing.assert_array_equal([v[k] for k in t_ns], tel[col])
    arrows = _logged(path, "/world/uav/velocity", "origins")
    np.testing.assert_array_equal(np.array([arrows[k] for k in t_ns]).astype(np.float32), want)
    # each UAV's trail ends at its position, and is at most TRAIL_S long
    trails = _logged(path, "/world/uav/trail", "strips")
    last = t_ns[-1]
    assert len(trails[last]) == n
    for i, strip in enumerate(trails[last]):
        np.testing.assert_array_equal(np.float32(strip[-1]), want[-1, i])
        np.testing.assert_array_equal(np.float32(strip[0]),
                                      want[np.searchsorted(t_ns, last - TRAIL_S * 1e9), i])
    sw = pq.read_table(out / "swarm.parquet")
    for name in ("containment_error_m", "velocity_spread_mps", "min_separation_m"):
        v = _logged(path, f"/plots/metrics/{name}", "scalars")
        np.testing.assert_array_equal([v[k][0] for k in t_ns], sw.column(name).to_numpy())
    # the view around the malicious agent: its own data, relative to UAV 6
    i_f = s["malicious"][0]
    rel = _logged(path, "/follow/uav", "positions")
    got = np.array([rel[k] for k in t_ns])                                # (S, N, 2)
    np.testing.assert_allclose(got, want - want[:, i_f:i_f + 1], atol=1e-3)
    np.testing.assert_array_equal(got[:, i_f], 0.0)


def _y_sign_in_view(path, origin, entity):
    """The sign a 2-D view with this origin gives ``entity``'s y, by rerun's rule: the
    transforms on the path below the origin down to the entity apply (the origin's own
    does not, nor any above it); a moving transform there would fail the test."""
    assert entity == origin or entity.startswith(origin.rstrip("/") + "/"), (origin, entity)
    parts = entity.strip("/").split("/")
    depth = len([p for p in origin.strip("/").split("/") if p])
    sign = 1.0
    for n in range(depth + 1, len(parts) + 1):
        scale = _logged(path, "/" + "/".join(parts[:n]), "scale")
        assert set(scale) <= {None}, ("moving transform", parts[:n])
        if scale:
            sign *= scale[None][0][0][1]
    return sign


def _blueprint_views(path):
    """{view id: {class, name, origin, legend, bounds, y_range, x_end_s, contents}}."""
    r = RrdReader(path)
    (bp,) = r.blueprints()
    views = defaultdict(dict)
    keys = {"ViewBlueprint:class_identifier": "class", "ViewBlueprint:display_name": "name",
            "ViewBlueprint:space_origin": "origin", "PlotLegend:visible": "legend",
            "VisualBounds2D:range": "bounds", "ScalarAxis:range": "y_range",
            "TimeAxis:view_range": "x_range", "ViewContents:query": "contents"}
    containers = []
    for ch in r.store(store=bp).stream():
        rb = ch.to_record_batch()
        parts = ch.entity_path.strip("/").split("/")
        if parts[0] == "container" and "ContainerBlueprint:display_name" in rb.schema.names:
            containers += [x for row in _column(rb, "ContainerBlueprint:display_name")
                           for x in (row or [])]
        if parts[0] != "view":
            continue
        for col, key in keys.items():
            if col in rb.schema.names:
                (val,) = rb.column(rb.schema.names.index(col)).to_pylist()
                views[parts[1]][key] = val[0] if key not in ("contents",) else val
    return dict(views), containers


def test_recording_id_name_and_blueprint(recorded):
    out, s = recorded
    path = out / "recording.rrd"
    r = RrdReader(path)
    (entry,) = r.recordings()
    # the run's own id: another run of the same scenario and seed is another recording
    assert s["run_id"] and entry.recording_id == s["run_id"]
    assert recording_id(None, "paper_13uav", "paper", "ideal", 1) != \
        recording_id(None, "paper_13uav", "conventional", "ideal", 1)
    # listed by name, not "<unknown>"
    name = _static(path, "/__properties", "name")
    assert name == [recording_name("paper_13uav", "paper", "ideal", 1)]
    assert name == ["paper_13uav / paper / ideal / seed 1"]

    views, containers = _blueprint_views(path)
    by_origin = defaultdict(list)
    for v in views.values():
        by_origin[v["origin"]].append(v)
    scenes = {v["name"].split(" ")[0]: v for v in views.values() if v["class"] == "2D"}
    map_view, follow = scenes["Map"], scenes["Around"]
    assert map_view["contents"] == ["+ /world/**"]
    assert follow["contents"] == ["+ /follow/**"]
    assert f"UAV {s['malicious'][0]}" in follow["name"]
    # the view around UAV 6: fixed bounds, no trails or paths (only UAVs, edges, cage, grid)
    assert follow["bounds"] == {"x_range": [-FOLLOW_HALF_M, FOLLOW_HALF_M],
                                "y_range": [-FOLLOW_HALF_M, FOLLOW_HALF_M]}
    assert FOLLOW_HALF_M == 35.0
    entities, _, _ = _contents(path)
    under_follow = {e for e in entities if e.startswith("/follow/")}
    assert not [e for e in under_follow if e.endswith(("/trail", "/path"))]
    assert {"/follow/uav", "/follow/edges", "/follow/edges/malicious", "/follow/cage",
            "/follow/grid"} <= under_follow
    # north up, as the viewer applies transforms: every data entity of both views lies
    # under the view's origin, and the transforms between them mirror y exactly once
    for view in (map_view, follow):
        root = view["contents"][0][2:-3]                                  # "/world"
        shown = [e for e in entities if e.startswith(root + "/")]
        assert shown
        for e in shown:
            assert _y_sign_in_view(path, view["origin"], e) == -1, (view["name"], e)
    # UAV 6's edges over the other edges, the UAVs over both (draw order, 2-D)
    for root in ("/world", "/follow"):
        order = {k: _static(path, f"{root}/{k}", "draw_order")
                 for k in ("edges", "edges/malicious", "uav")}
        assert order["edges"] < order["edges/malicious"] < order["uav"], order
    # the time series: the whole run on every time axis, one tab per group, run text first
    series = [v for v in views.values() if v["class"] == "TimeSeries"]
    assert len(series) >= 14
    for v in series:
        assert v["x_range"]["start"] == 0
        assert v["x_range"]["end"] >= round(s["sim_time_s"] * 1e9)
    text = [v for v in views.values() if v["class"] == "TextDocument"]
    assert [v["origin"] for v in text] == ["/info"]
    for tab in ("Velocity", "Control", "Distance", "Estimate, H", "Metrics"):
        assert tab in containers
    for origin in ("/plots/velocity/x", "/plots/velocity/y", "/plots/control/x",
                   "/plots/distance_to_malicious", "/plots/estimate/k_r", "/plots/lyapunov"):
        assert origin in by_origin, origin


def _series_names(path, entities, origin):
    """The names of every line series a plot with this origin shows (all instances of
    every entity at or under it), in order."""
    ents = sorted(e for e in entities if e == origin or e.startswith(origin + "/"))
    out = []
    for e in ents:
        got = _logged(path, e, "SeriesLines:names")
        if None in got:
            out += got[None][0]
    return out


def test_every_legend_lists_every_uav_and_leaves_the_data_alone(recorded):
    """A plot that shows a legend names each of its series (every UAV in Fig. 4), and its
    time axis runs past the run's end, so the legend (top right) sits beside the data."""
    out, s = recorded
    path = out / "recording.rrd"
    views, _ = _blueprint_views(path)
    entities, _, _ = _contents(path)
    shown = [v for v in views.values() if v["class"] == "TimeSeries" and v.get("legend")]
    assert {v["origin"] for v in shown} >= {"/plots/velocity/y", "/plots/control/y",
                                            "/plots/distance_to_malicious"}
    for v in shown:
        assert v["x_range"]["end"] >= 1.2 * s["sim_time_s"] * 1e9, v["name"]
        names = _series_names(path, entities, v["origin"])
        assert all(names) and len(set(names)) == len(names), names
        if v["origin"].startswith(("/plots/velocity", "/plots/control")):
            assert names == [f"UAV {i}" for i in range(s["n_agents"])]
    (fig5,) = [v for v in shown if v["origin"] == "/plots/distance_to_malicious"]
    names = _series_names(path, entities, fig5["origin"])
    assert {f"UAV {j}" for j in s["layer2"]} <= set(names) and "target 12 m" in names
    # a plot without a legend needs none: one series, or the same UAVs as its shown twin
    for v in views.values():
        if v["class"] == "TimeSeries" and not v.get("legend"):
            twin = v["origin"][:-1] + "y" if v["origin"].endswith("/x") else None
            assert (len(_series_names(path, entities, v["origin"])) <= 1
                    or twin in {w["origin"] for w in shown}), v["name"]


def test_axes_are_not_set_by_the_start_up_transient(recorded):
    """The control effort's t = 0 transient (hundreds of m/s^2) is left off the axis, which
    still holds everything after the first 30 % of this short run; k_r's true value, orders
    of magnitude from its estimate, gets no line of its own on the estimate's axis."""
    out, _ = recorded
    path = out / "recording.rrd"
    views, _ = _blueprint_views(path)
    _, tel = _telemetry(out)
    t = tel["t_s"][:, 0]
    (ux,) = [v for v in views.values() if v["origin"] == "/plots/control/x"]
    lo, hi = ux["y_range"]
    assert tel["ux_mps2"].min() < lo or tel["ux_mps2"].max() > hi     # the transient is off
    late = tel["ux_mps2"][t >= 0.3 * t[-1]]
    assert lo <= late.min() and late.max() <= hi
    entities, _, _ = _contents(path)
    assert "/plots/estimate/k_r/k_true" not in entities               # 4.5e5 vs ~1e2
    assert "/plots/estimate/k_v/k_true" in entities
    (kr,) = [v for v in views.values() if v["origin"] == "/plots/estimate/k_r"]
    assert "4.5e+05" in kr["name"]


def test_cosim_record_writes_the_recording_the_run_wrote(recorded_by_run, tmp_path):
    """The run's own recording and cosim record's from its files: the same recording id,
    the same logged values and the same blueprint."""
    import shutil

    out, s = recorded_by_run
    d = tmp_path / "run"
    shutil.copytree(out, d)
    (d / "recording.rrd").unlink()
    assert main(["record", str(d), "--quiet"]) == 0
    a, b = RrdReader(out / "recording.rrd"), RrdReader(d / "recording.rrd")
    assert a.recordings()[0].recording_id == b.recordings()[0].recording_id == s["run_id"]
    assert _canonical(out / "recording.rrd") == _canonical(d / "recording.rrd")
    assert _canonical_blueprint(out / "recording.rrd") == \
        _canonical_blueprint(d / "recording.rrd")
    assert not list(d.glob("*.partial.rrd")) and not list(d.glob("*.part"))


def test_cosim_record_writes_an_interrupted_runs_recording(tmp_path):
    """A run stopped at a sample (as by Ctrl-C) writes no recording; cosim record writes
    it from what the run kept, up to the sample it stopped at."""
    from cosim.loop.runloop import StopRequest

    stop = StopRequest()

    def progress(t_s, wall_s, swarm):
        if t_s >= 0.5:
            stop.request(None)

    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    s = run_scenario(sc, tmp_path, duration_s=2.0, report=False, stop=stop, progress=progress)
    assert s["outcome"] == "interrupted" and not (tmp_path / "recording.rrd").exists()
    assert 0.5 <= s["sim_time_s"] < 2.0
    assert main(["record", str(tmp_path), "--quiet"]) == 0
    _, _, (t0, t1) = _contents(tmp_path / "recording.rrd")
    assert t0 == 0.0 and t1 == pytest.approx(s["sim_time_s"], abs=1e-9)


def test_cosim_record_refuses_a_directory_that_is_not_a_run(tmp_path, capsys):
    assert main(["record", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a run directory" in err
    assert not (tmp_path / "recording.rrd").exists()


def test_no_record(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    run_scenario(sc, tmp_path, duration_s=0.1, record=False)
    assert (tmp_path / "summary.json").is_file()
    assert not (tmp_path / "recording.rrd").exists()


def test_replay_says_how_to_install_a_missing_viewer(recorded_by_run, monkeypatch, capsys):
    from cosim.cli import report as cli_report
    from cosim.cli import main

    out, _ = recorded_by_run
    monkeypatch.setattr(cli_report, "find_viewer", lambda: None)
    assert main(["replay", str(out)]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install rerun-sdk" in err


def test_replay_starts_the_viewer_on_the_recording(recorded_by_run, monkeypatch):
    from cosim.cli import report as cli_report
    from cosim.cli import main

    out, _ = recorded_by_run
    calls = []
    monkeypatch.setattr(cli_report, "find_viewer", lambda: "/usr/bin/rerun-viewer")
    monkeypatch.setattr(cli_report.subprocess, "call", lambda argv: calls.append(argv) or 0)
    assert main(["replay", str(out)]) == 0
    assert calls == [["/usr/bin/rerun-viewer", str(out / "recording.rrd")]]


def test_replay_of_a_dir_without_recording(tmp_path, capsys):
    from cosim.cli import main

    assert main(["replay", str(tmp_path)]) != 0
    err = capsys.readouterr().err
    assert "no recording.rrd" in err and f"cosim record {tmp_path}" in err


def test_replay_web_refuses_a_bad_port(recorded_by_run, capsys):
    from cosim.cli import main

    out, _ = recorded_by_run
    assert main(["replay", str(out), "--web", "--port", "70000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port" in err


def _free_port() -> int:
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return sk.getsockname()[1]


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_replay_web_serves_the_viewer_and_stops_on_ctrl_c(recorded_by_run):
    """``cosim replay DIR --web`` prints the URL, serves rerun's web viewer page on it,
    and on SIGINT stops the viewer, exits 130 without a traceback, leaves no process."""
    from cosim.cli.report import find_viewer

    if find_viewer() is None:
        pytest.skip("no rerun viewer")
    out, _ = recorded_by_run
    port, data_port = _free_port(), _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "replay", str(out), "--web", "--bind", "127.0.0.1",
         "--port", str(port), "--data-port", str(data_port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        first = proc.stdout.readline()
        url = proc.stdout.readline().strip()
        assert "serving" in first and url.startswith(f"http://127.0.0.1:{port}/?url=")
        assert f"127.0.0.1%3A{data_port}%2Fproxy" in url
        deadline = time.monotonic() + 120                 # generous: a loaded machine
        page = None
        while page is None:
            assert proc.poll() is None, proc.stderr.read()
            try:
                with urllib.request.urlopen(url, timeout=10) as resp:
                    page = resp.read().decode("utf-8", "replace")
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)                           # poll: retry until it answers
        assert "<html" in page.lower() and "rerun" in page.lower()
        kids = _children(proc.pid)
        assert kids, "the viewer runs as a child process"
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 130
    assert "Traceback" not in err and "stopped" in err
    assert not [k for k in kids if _alive(k)]
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


def test_jsbsim_recording_shows_attitude(tmp_path):
    """For JSBSim runs the scene carries each UAV's attitude (its wing, by roll and yaw),
    and the attitude angles are time series too, grouped in the plant's tabs."""
    pytest.importorskip("jsbsim")
    s = run_scenario(load_scenario(SCENARIOS / "flight_13uav.toml"), tmp_path, plant="jsbsim",
                     duration_s=0.5, report=False)
    assert s["exit_code"] == 0
    path = tmp_path / "recording.rrd"
    entities, _, (_, t1) = _contents(path)
    assert "/world/uav/wings" in entities
    wings = _logged(path, "/world/uav/wings", "strips")
    assert {len(v) for v in wings.values()} == {s["n_agents"]}
    assert any("roll_rad" in e for e in entities) and any("yaw_rad" in e for e in entities)
    assert t1 == pytest.approx(0.5)
    views, containers = _blueprint_views(path)
    assert {"Plant state", "Plant commands"} <= set(containers)
    assert len(containers) - containers.count(None) <= 12
    plant = [v for v in views.values() if v["origin"].startswith("/plots/plant/")]
    assert len(plant) >= 8
    assert all(v["name"] for v in plant)
    # cosim record from the files: the plant's extras come back from telemetry.parquet
    (tmp_path / "recording.rrd").rename(tmp_path / "by_run.rrd")
    assert main(["record", str(tmp_path), "--quiet"]) == 0
    for same in (_canonical, _canonical_blueprint):
        assert same(tmp_path / "by_run.rrd") == same(tmp_path / "recording.rrd")

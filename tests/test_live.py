"""The recording as the run goes (cosim.output.live): batch by batch to recording.rrd and,
with ``--live ADDRESS``, to a rerun gRPC server.

    cosim run --live rerun+http://127.0.0.1:P/proxy
        │  one rerun stream, two sinks
        ├─► DIR/recording.rrd            (the file: what cosim record DIR writes)
        └─► rerun --serve-grpc --port P --save received.rrd   (started by the test)

What is checked: a recording logged one sample at a time is the one written at once
(every logged value and the blueprint); the server receives the run's recording id, the
positions of telemetry.parquet and the file's blueprint; a run killed by SIGKILL leaves a
recording readable up to its last flush, every position in it the journal's.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from cosim.cli import main
from cosim.output.live import find_viewer, parse_live
from cosim.errors import ScenarioError

from .conftest import SCENARIOS
from .test_recording import _canonical, _canonical_blueprint, _column, _telemetry

pytest.importorskip("rerun")
from rerun.chunk import RrdReader

#: only a generous limit on a wait for a file another process writes (never a timing)
HANG_S = 300.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _chunks(path, store=None):
    """The chunks of one store of an .rrd that may have no footer (a server's --save, a
    killed run's recording): the first recording's, or ``store``'s."""
    return RrdReader(path).stream(store=store).to_chunks()


def _read_stream(path):
    """The chunks of ``path``'s recording, or None while it cannot be read yet."""
    try:
        return _chunks(path)
    except Exception:  # noqa: BLE001 - not written far enough yet
        return None


def _positions(path, entity="/world/uav"):
    """{sim_time ns: (N, m) positions} of ``entity`` (footer or not)."""
    out = {}
    for ch in _chunks(path):
        rb = ch.to_record_batch()
        if ch.entity_path != entity or "sim_time" not in rb.schema.names or not any(
                n.endswith("positions") for n in rb.schema.names):
            continue
        t = rb.column(rb.schema.names.index("sim_time")).cast("int64").to_pylist()
        out.update(zip(t, (np.asarray(v) for v in _column(rb, "positions"))))
    return out


def _tolerant_positions(path, readable):
    """:func:`_positions` of ``path`` as rerun's own tools read a file that may end in a
    message cut short (a write in progress, or one a kill ended): ``rerun rrd merge
    --continue-on-error`` into ``readable`` first."""
    readable.unlink(missing_ok=True)
    done = subprocess.run([find_viewer(), "rrd", "merge", "--continue-on-error", str(path),
                           "-o", str(readable)], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)
    if done.returncode or not readable.exists():   # not even the file's header yet
        return {}
    try:
        return _positions(readable)
    except ValueError as exc:   # the header, but no store yet: nothing to read so far
        if "No recording store" not in str(exc):
            raise
        return {}


def _views(path):
    """Each blueprint's views as sorted (name, origin) pairs (footer or not): a live
    viewer gets the one of the run's start and the run's own."""
    out = []
    for bp in RrdReader(path).blueprints():
        rows = []
        for ch in _chunks(path, bp):
            rb = ch.to_record_batch()
            if "ViewBlueprint:display_name" in rb.schema.names:
                (name,) = _column(rb, "ViewBlueprint:display_name")
                (origin,) = _column(rb, "ViewBlueprint:space_origin")
                rows.append((name[0], origin[0]))
        out.append(sorted(rows))
    return out


def test_a_recording_logged_sample_by_sample_is_the_one_written_at_once(tmp_path):
    """--flush-s 0: every sample its own batch (trails over batches, edge hysteresis
    carried on); cosim record from the run's files writes it at once: the same. Its
    sim_time is telemetry's t_s to the nanosecond (5 s: from 4.1 s on, float seconds given to
    rerun were truncated, 4.099999999 s)."""
    d = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(d), "--quiet",
                 "--duration", "5", "--no-report", "--flush-s", "0"]) == 0
    again = tmp_path / "again"
    shutil.copytree(d, again)
    assert main(["record", str(again), "--quiet"]) == 0
    a, b = d / "recording.rrd", again / "recording.rrd"
    assert _canonical(a) == _canonical(b)
    assert _canonical_blueprint(a) == _canonical_blueprint(b)
    t_ns, cols = _telemetry(d)
    pos = _positions(a)
    assert sorted(pos) == list(t_ns)


def test_live_bad_values_are_refused_in_one_line(tmp_path, capsys):
    for argv in (["--live", "nowhere"], ["--live-port", "9000"],
                 ["--live", "web", "--live-port", "0"],
                 ["--live", "rerun+http://127.0.0.1:9/proxy", "--live-bind", "0.0.0.0"],
                 ["--live", f"rerun+http://127.0.0.1:{_free_port()}/proxy"]):   # nobody there
        assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(tmp_path / "x"),
                     "--duration", "0.1", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--live" in err
        assert not (tmp_path / "x").exists()
    assert parse_live("web").bind == "127.0.0.1"
    with pytest.raises(ScenarioError):
        parse_live("spawn", port=70000)


@pytest.fixture
def grpc_server(tmp_path):
    """A headless rerun gRPC server that saves what it receives: (url, received.rrd)."""
    viewer = find_viewer()
    if viewer is None:
        pytest.skip("no rerun executable")
    port = _free_port()
    saved = tmp_path / "received.rrd"
    proc = subprocess.Popen([viewer, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                             "--save", str(saved)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + HANG_S
    while True:   # its port decides when it is up (a run refuses a viewer that is not)
        try:
            socket.create_connection(("127.0.0.1", port), timeout=2.0).close()
            break
        except OSError:
            assert proc.poll() is None and time.monotonic() < deadline, "no gRPC server"
            time.sleep(0.1)
    try:
        yield f"rerun+http://127.0.0.1:{port}/proxy", saved
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=HANG_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait_for_blueprint(path, views):
    """Wait until ``path`` holds the blueprint ``views`` (the last thing a run sends)."""
    deadline = time.monotonic() + HANG_S
    while time.monotonic() < deadline:
        if path.exists() and _read_stream(path) is not None:
            try:
                if views in _views(path):
                    return
            except Exception:  # noqa: BLE001 - not there yet
                pass
        time.sleep(0.2)   # polling a file another process writes; the data decides
    raise AssertionError(f"not the run's blueprint in {path} after {HANG_S} s")


def test_live_run_streams_the_recording_to_a_grpc_server(tmp_path, grpc_server):
    """The server receives the run's id, the positions of telemetry.parquet, the file's
    blueprint; the file is still written, the recording cosim record writes."""
    url, saved = grpc_server
    d = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(d), "--quiet",
                 "--duration", "1", "--no-report", "--live", url]) == 0
    assert_the_server_got_the_run(d, saved, tmp_path)


def assert_the_server_got_the_run(d, saved, tmp_path) -> None:
    """What the server of a live run in run directory ``d`` saved (``saved``): the file's
    blueprint (waited for), the run's id, every position of telemetry.parquet; and the
    file is the recording ``cosim record`` writes from ``d``."""
    (views,) = _views(d / "recording.rrd")      # the file: one blueprint, the run's
    assert views
    _wait_for_blueprint(saved, views)
    import json

    run_id = json.loads((d / "summary.json").read_text())["run_id"]
    assert RrdReader(saved).recordings()[0].recording_id == run_id
    t_ns, cols = _telemetry(d)
    received = _positions(saved)
    assert sorted(received) == list(t_ns)
    for k, t in enumerate(t_ns):
        want = np.stack([cols["x_m"][k], cols["y_m"][k]], axis=1).astype(np.float32)
        assert np.array_equal(np.asarray(received[t], dtype=np.float32), want)
    again = tmp_path / "again"
    shutil.copytree(d, again)
    assert main(["record", str(again), "--quiet"]) == 0
    assert _canonical(d / "recording.rrd") == _canonical(again / "recording.rrd")


def test_a_killed_run_leaves_its_recording_to_the_last_flush(tmp_path):
    """SIGKILL once the recording holds samples: rerun reads it back to its last whole
    message (without its footer) and every position in it is the journal's (cosim
    recover's telemetry) at that time."""
    if find_viewer() is None:
        pytest.skip("no rerun executable")
    d = tmp_path / "run"
    env = {**os.environ, "JSBSIM_DEBUG": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run",
                             str(SCENARIOS / "paper_13uav.toml"), "--out", str(d), "--quiet",
                             "--no-report", "--flush-s", "0", "--duration", "600"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rrd = d / "recording.rrd"
    readable = tmp_path / "readable.rrd"
    deadline = time.monotonic() + HANG_S
    try:
        while time.monotonic() < deadline:   # the data decides: 20 samples in the file
            if rrd.exists() and len(_tolerant_positions(rrd, readable)) >= 20:
                break
            assert proc.poll() is None, "the run ended before it was killed"
            time.sleep(0.2)
        else:
            raise AssertionError("the recording got no samples")
    finally:
        proc.kill()
        proc.wait()
    # a write cut short by the kill ends the file: rerun's tools read what comes before
    pos = _tolerant_positions(rrd, readable)
    assert len(pos) >= 20
    assert main(["recover", str(d), "--quiet"]) == 0
    t_ns, cols = _telemetry(d)
    rows = {t: k for k, t in enumerate(t_ns)}
    for t, p in pos.items():
        k = rows[t]
        want = np.stack([cols["x_m"][k], cols["y_m"][k]], axis=1).astype(np.float32)
        assert np.array_equal(np.asarray(p, dtype=np.float32), want)
    # recover made the whole recording of what the journal kept (a footer, a blueprint)
    assert len(_positions(rrd)) == len(t_ns) and _views(rrd)[0]

"""--live over UDP: the recording streamed to a rerun gRPC server while a lock-stepped
UDP run goes, the same positions as its telemetry.parquet (tests/test_live.py has the
in-process run and the server)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from cosim.cli import main
from cosim.net.common import free_base_port

from .conftest import SCENARIOS
from .test_live import _positions, _views, _wait_for_blueprint, grpc_server  # noqa: F401
from .test_recording import _canonical, _telemetry

pytest.importorskip("rerun")
from rerun.chunk import RrdReader


def test_live_udp_run_streams_the_recording(tmp_path, grpc_server):  # noqa: F811
    url, saved = grpc_server
    d = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(d), "--quiet",
                 "--duration", "0.5", "--no-report", "--transport", "udp", "--base-port",
                 str(free_base_port(13)), "--live", url]) == 0
    (views,) = _views(d / "recording.rrd")
    _wait_for_blueprint(saved, views)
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

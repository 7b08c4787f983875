"""--live over UDP: the recording streamed to a rerun gRPC server while a lock-stepped
UDP run goes, the same positions as its telemetry.parquet (tests/test_live.py has the
in-process run and the server)."""
from __future__ import annotations

import pytest

from cosim.cli import main
from cosim.net.common import free_base_port

from .conftest import SCENARIOS
from .test_live import assert_the_server_got_the_run, grpc_server  # noqa: F401

pytest.importorskip("rerun")


def test_live_udp_run_streams_the_recording(tmp_path, grpc_server):  # noqa: F811
    url, saved = grpc_server
    d = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(d), "--quiet",
                 "--duration", "0.5", "--no-report", "--transport", "udp", "--base-port",
                 str(free_base_port(13)), "--live", url]) == 0
    assert_the_server_got_the_run(d, saved, tmp_path)

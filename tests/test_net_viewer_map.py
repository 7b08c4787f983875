"""--telemetry-out puts the swarm on a ground station's map, in process and over UDP.

    cosim run --telemetry-out 127.0.0.1:V  ──UDP──►  a plain pymavlink listener on V
    (in process: the run loop sends; udp: the router)    (common dialect, no key)

Each UAV is system UAV + 1. Every GLOBAL_POSITION_INT's latitude and longitude must be
its telemetry position at that time through the scenario's geodetic origin
([initial].origin_lat_deg / origin_lon_deg, the local tangent plane of cosim.flight.frames)
to the int32 1e-7 deg quantisation (a rounding: at most 1 unit); its altitude the
origin's height plus the altitude; HOME_POSITION the first sample's position;
GPS_GLOBAL_ORIGIN the origin; VFR_HUD and SYS_STATUS there for every UAV. The listener
drains its socket after the run has ended (no timing); a datagram lost on the loopback
would only shorten the list checked, never pass a wrong one.
"""
from __future__ import annotations

import math
import os
import socket
import threading

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.flight.frames import LocalTangentPlane
from cosim.net.common import free_base_port

from .conftest import SCENARIOS

os.environ.setdefault("MAVLINK20", "1")

ORIGIN = (47.397742, 8.545594, 488.0)   # --set initial.origin_*: not the default


class _Listener:
    """A UDP socket on a free port, read by a thread until :meth:`stop` (then drained)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sock.settimeout(0.2)
        self.data: list[bytes] = []
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            try:
                self.data.append(self.sock.recv(65536))
            except TimeoutError:
                if self.done.is_set():
                    return

    def stop(self) -> list:
        """Every message received (pymavlink's common dialect)."""
        self.done.set()
        self.thread.join()
        self.sock.close()
        from pymavlink.dialects.v20 import common

        mav = common.MAVLink(None)
        mav.robust_parsing = True
        msgs = []
        for d in self.data:
            msgs += [m for m in (mav.parse_buffer(d) or []) if m.get_type() != "BAD_DATA"]
        return msgs


def _scenario(tmp_path):
    """paper_13uav with the origin ORIGIN (a file: the UDP processes load it)."""
    text = (SCENARIOS / "paper_13uav.toml").read_text()
    assert text.count("\n[initial]\n") == 1
    text = text.replace("\n[initial]\n", f"\n[initial]\norigin_lat_deg = {ORIGIN[0]}\n"
                        f"origin_lon_deg = {ORIGIN[1]}\norigin_alt_m = {ORIGIN[2]}\n")
    path = tmp_path / "paper_13uav.toml"
    path.write_text(text)
    return path


def _run(tmp_path, *extra):
    lis = _Listener()
    try:
        code = main(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "run"),
                     "--quiet", "--no-record", "--no-report", "--duration", "1",
                     "--telemetry-out", f"127.0.0.1:{lis.port}", *extra])
    finally:
        msgs = lis.stop()
    assert code == 0
    return msgs, pq.read_table(tmp_path / "run" / "telemetry.parquet").to_pydict()


def _check_map(msgs, tel, n=13, altitude_m=100.0):
    plane = LocalTangentPlane.at(ORIGIN[0], ORIGIN[1])
    pos = {(int(a) + 1, round(t * 1000)): (x, y)
           for t, a, x, y in zip(tel["t_s"], tel["agent"], tel["x_m"], tel["y_m"])}
    by = {}
    for m in msgs:
        by.setdefault((m.get_srcSystem(), m.get_type()), []).append(m)
    checked = 0
    for sysid in range(1, n + 1):
        for kind in ("HEARTBEAT", "SYS_STATUS", "VFR_HUD", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"):
            assert by.get((sysid, kind)), f"no {kind} from system {sysid}"
        (o, *_) = by[(sysid, "GPS_GLOBAL_ORIGIN")]
        assert (o.latitude, o.longitude, o.altitude) == (
            round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7), round(ORIGIN[2] * 1000))
        for m in by[(sysid, "GLOBAL_POSITION_INT")]:
            x, y = pos[(sysid, m.time_boot_ms)]
            lat, lon = (math.degrees(v) * 1e7 for v in plane.geodetic_from_enu(x, y))
            assert abs(m.lat - lat) <= 0.5 + 1e-6 and abs(m.lon - lon) <= 0.5 + 1e-6
            assert m.alt == round((ORIGIN[2] + altitude_m) * 1000)
            checked += 1
        (home, *_) = by[(sysid, "HOME_POSITION")]
        x0, y0 = pos[(sysid, 0)]
        lat, lon = (math.degrees(v) * 1e7 for v in plane.geodetic_from_enu(x0, y0))
        assert abs(home.latitude - lat) <= 0.5 + 1e-6 and abs(home.longitude - lon) <= 0.5 + 1e-6
        assert np.allclose((home.x, home.y), (y0, x0), atol=1e-3)     # NED
    assert checked >= n   # at least one position of each; at most every sample
    return checked


def test_in_process_run_puts_each_uav_on_the_map(tmp_path):
    msgs, tel = _run(tmp_path, "--telemetry-pace", "off")
    _check_map(msgs, tel)


def test_in_process_viewer_output_paced_to_real_time(tmp_path):
    """--telemetry-pace realtime (the default) sends the same messages."""
    msgs, tel = _run(tmp_path)
    _check_map(msgs, tel)


def test_udp_run_puts_each_uav_on_the_map(tmp_path):
    sc_n = 13
    msgs, tel = _run(tmp_path, "--transport", "udp", "--base-port",
                     str(free_base_port(sc_n)), "--telemetry-pace", "off")
    _check_map(msgs, tel)


@pytest.mark.parametrize("option", [
    ["--kill", "controller3@0.5"], ["--clock", "realtime"], ["--base-port", "20000"],
    ["--host", "127.0.0.1"], ["--plant-hosts", "127.0.0.1"], ["--controller-hosts", "127.0.0.1"],
    ["--key-file", "k"], ["--no-signing"], ["--external", "plant1"], ["--hang-s", "10"],
    ["--hold-ms", "50"]])
def test_an_option_that_does_nothing_in_process_is_refused(tmp_path, capsys, option):
    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(out), "--quiet",
                 "--duration", "0.1", *option]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and option[0] in err and "--transport inproc" in err
    assert "--transport udp" in err and not out.exists()


@pytest.mark.parametrize("transport", ["inproc", "udp"])
@pytest.mark.parametrize("addr", ["127.0.0.1:99999", "127.0.0.1:0", "nonsense"])
def test_a_wrong_viewer_address_is_refused_before_anything_is_created(tmp_path, capsys,
                                                                      transport, addr):
    """In process the port was handed to sendto in the loop: a traceback after the run."""
    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(out), "--quiet",
                 "--duration", "0.1", "--transport", transport, "--telemetry-out", addr]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and repr(addr) in err and not out.exists()


def test_a_transport_without_options_refuses_the_viewer_too(tmp_path, capsys):
    """A registered transport takes the network options its entry lists, no others."""
    from cosim.run.transports import (TransportSpec, TRANSPORTS, get_transport,
                                      unregister_transport)

    TRANSPORTS.register(TransportSpec("bare", get_transport("inproc").start))
    try:
        assert main(["run", str(SCENARIOS / "paper_13uav.toml"), "--out", str(tmp_path / "r"),
                     "--duration", "0.1", "--transport", "bare",
                     "--telemetry-out", "127.0.0.1:14550"]) == 2
    finally:
        unregister_transport("bare")
    err = capsys.readouterr().err
    assert "--telemetry-out" in err and "--transport bare" in err


def test_the_jsbsim_plant_flies_at_the_scenarios_origin():
    """[initial].origin_*: JSBSim's reference point; z stays the height above the origin,
    JSBSim's own height is the origin's plus it (the air it flies in)."""
    pytest.importorskip("jsbsim")
    from cosim.flight.jsbsim_props import FT_M, PROP
    from cosim.flight.jsbsim_uav import JsbsimUav

    uav = JsbsimUav(pos_enu_m=(100.0, -50.0), alt_m=120.0, ref_lat_deg=ORIGIN[0],
                    ref_lon_deg=ORIGIN[1], ref_alt_m=ORIGIN[2])
    assert uav.pos_m == pytest.approx([100.0, -50.0, 120.0], abs=1e-6)
    assert uav.fdm[PROP.H] * FT_M == pytest.approx(ORIGIN[2] + 120.0, abs=1e-6)
    lat, lon = LocalTangentPlane.at(ORIGIN[0], ORIGIN[1]).geodetic_from_enu(100.0, -50.0)
    assert uav.fdm[PROP.LAT] == pytest.approx(lat, abs=1e-12)
    assert uav.fdm[PROP.LON] == pytest.approx(lon, abs=1e-12)
    assert uav.state().pos_m == pytest.approx([100.0, -50.0, 120.0], abs=1e-6)


def test_mavproxy_places_each_vehicle_of_an_in_process_run(tmp_path):
    """MAVProxy (the test extra), headless, as the ground station of an in-process run:
    it detects the 13 vehicles and its telemetry log holds each one's GLOBAL_POSITION_INT
    through the scenario's origin, HOME_POSITION and GPS_GLOBAL_ORIGIN."""
    import importlib.util

    if not all(importlib.util.find_spec(m) is not None for m in ("MAVProxy", "future")):
        pytest.skip("MAVProxy or future not installed (the test extra)")
    from .test_net_attitude import _start_ground_station, _stop_ground_station, _tlog

    master, sink = free_base_port(0), free_base_port(0)
    gs = _start_ground_station(tmp_path / "gs", master, sink)
    try:
        code = main(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "run"),
                     "--quiet", "--no-record", "--no-report", "--duration", "1",
                     "--telemetry-out", f"127.0.0.1:{master}", "--telemetry-pace", "off"])
    finally:
        gs_out = _stop_ground_station(gs)
    assert code == 0
    import re

    detected = {int(s) for s, _ in re.findall(r"Detected vehicle (\d+):(\d+)", gs_out)}
    assert detected == set(range(1, 14)), gs_out
    log = _tlog(tmp_path / "gs" / "gs.tlog")
    msgs = [m for msgs in log.values() for m in msgs]
    tel = pq.read_table(tmp_path / "run" / "telemetry.parquet").to_pydict()
    _check_map(msgs, tel)

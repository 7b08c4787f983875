"""Hosts and ports of ``--transport udp`` from the scenario's ``[net]`` section.

Parse errors name ``[net].key``; the command line overrides the scenario key by
key (``cosim run`` and the ``cosim plant`` / ``cosim controller`` processes);
a lock-stepped UDP run whose ports come from a scenario's ``[net]`` section
reproduces the in-process run; a process that cannot bind its host here is
refused before anything starts.
"""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.net.common import free_base_port, processes_mentioning
from cosim.net.orchestrator import NetOptions
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario, parse_scenario

from .conftest import SCENARIOS

TEXT = (SCENARIOS / "paper_13uav.toml").read_text()


def with_net(body: str):
    return parse_scenario(TEXT + "\n[net]\n" + body + "\n", "paper_13uav.toml (net)")


def test_no_net_section_means_none_and_loopback_defaults():
    sc = parse_scenario(TEXT)
    assert sc["net"] is None
    net = NetOptions.merged(sc["net"], {})
    assert (net.host, net.base_port, net.clock, net.hold_ms) == ("127.0.0.1", 14600,
                                                                  "lockstep", 100.0)


def test_net_section_defaults_are_filled_in():
    sc = with_net('plant_hosts = "127.0.0.1"')
    assert sc["net"] == {"host": "127.0.0.1", "base_port": 14600, "plant_hosts": "127.0.0.1",
                         "controller_hosts": None, "clock": "lockstep", "hold_ms": 100.0,
                         "telemetry_out": None, "uavs_per_process": 1}


@pytest.mark.parametrize("body, message", [
    ('base_port = "14600"', r"\[net\]\.base_port: expected an integer, got str"),
    ("host = 1", r"\[net\]\.host: expected a string, got int"),
    ("hold_ms = true", r"\[net\]\.hold_ms: expected a number, got bool"),
    ("plant_hosts = 3", r"\[net\]\.plant_hosts: expected a string or a list, got int"),
    ("hots = 'a'", r"unknown key \[net\]\.hots\b"),
    ('clock = "fast"', r"\[net\]\.clock: must be one of 'lockstep', 'realtime'"),
    ("uavs_per_process = 0", r"\[net\]\.uavs_per_process must be in \[1, 10000\], got 0"),
    ("base_port = 80", r"\[net\]\.base_port: the run needs ports 80\.\.106 within 1024\.\.65535"),
    ("base_port = 65530", r"\[net\]\.base_port: the run needs ports"),
    ('controller_hosts = ["a", "b"]',
     r"\[net\]\.controller_hosts: expected one host string or a list of 13"),
    ('plant_hosts = ""', r"\[net\]\.plant_hosts: expected a host name or address"),
    ('telemetry_out = "localhost"', r'\[net\]\.telemetry_out: expected "HOST:PORT"'),
    ('telemetry_out = "h:99999"', r'\[net\]\.telemetry_out: expected "HOST:PORT"'),
    ("hold_ms = 0", r"\[net\]\.hold_ms must be > 0"),
    ('host = ""', r"\[net\]\.host: expected a host name or address"),
])
def test_parse_errors_name_the_key(body, message):
    with pytest.raises(ScenarioError, match=message):
        with_net(body)


def _run_parser():
    from cosim import cli
    from cosim.cli import net as cli_net

    ap = argparse.ArgumentParser(prog="cosim")
    sub = ap.add_subparsers(dest="command", required=True)
    cli._add_run(sub)
    cli_net.add_parsers(sub)
    return ap


def test_command_line_overrides_the_scenario_key_by_key():
    sc = with_net('host = "127.0.0.2"\nbase_port = 15000\nclock = "realtime"\nhold_ms = 40\n'
                  'controller_hosts = "127.0.0.3"\ntelemetry_out = "127.0.0.1:14550"')
    args = _run_parser().parse_args(["run", "x.toml", "--transport", "udp", "--base-port",
                                     "20000", "--clock", "lockstep",
                                     "--plant-hosts", "127.0.0.4,127.0.0.5"])
    cli_net = {k[4:]: v for k, v in vars(args).items()  # as cosim.cli passes them on
               if k.startswith("net_") and v is not None}
    net = NetOptions.merged(sc["net"], cli_net)
    assert net.base_port == 20000 and net.clock == "lockstep"          # the command line
    assert net.host == "127.0.0.2" and net.hold_ms == 40.0             # the scenario
    assert net.controller_hosts == "127.0.0.3" and net.telemetry_out == "127.0.0.1:14550"
    assert net.plant_hosts == "127.0.0.4,127.0.0.5"


def _scenario_file(tmp_path, body: str):
    path = tmp_path / "paper_net.toml"
    path.write_text(TEXT + "\n[net]\n" + body + "\n")
    return path


def test_plant_and_controller_processes_take_their_addresses_from_the_scenario(tmp_path):
    from cosim.net.controller_proc import ControllerNode
    from cosim.net.plant_proc import PlantServer

    base = free_base_port(13)
    path = _scenario_file(tmp_path, f'base_port = {base}\nclock = "realtime"\nhold_ms = 60\n'
                                    'plant_hosts = "127.0.0.1"')
    ap = _run_parser()
    plant = PlantServer(ap.parse_args(["plant", str(path), "--id", "3", "--no-signing"]))
    try:
        assert plant.link.local_addr == ("127.0.0.1", base + 1 + 3)
        assert plant.link.remote_addr == ("127.0.0.1", base)   # the router
        assert plant.clock == "realtime" and plant.hold_steps == 30   # 60 ms at 500 Hz
    finally:
        plant.link.close()
    ctrl = ControllerNode(ap.parse_args(["controller", str(path), "--id", "3", "--no-signing"]))
    try:
        assert ctrl.link.local_addr == ("127.0.0.1", base + 1 + 13 + 3)
        assert ctrl.link.remote_addr == ("127.0.0.1", base + 1 + 3)  # its plant
        assert ctrl.router == ("127.0.0.1", base)
    finally:
        ctrl.link.close()
    # the command line wins
    plant = PlantServer(ap.parse_args(["plant", str(path), "--id", "3", "--no-signing",
                                       "--port", "0", "--clock", "lockstep",
                                       "--router", f"127.0.0.1:{base + 40}"]))
    try:
        assert plant.link.local_addr[1] != base + 1 + 3
        assert plant.link.remote_addr == ("127.0.0.1", base + 40)
        assert plant.clock == "lockstep"
    finally:
        plant.link.close()


def test_without_a_net_section_a_plant_serves_its_first_peer_on_any_port(tmp_path):
    from cosim.net.plant_proc import PlantServer

    path = tmp_path / "paper.toml"
    path.write_text(TEXT)
    plant = PlantServer(_run_parser().parse_args(["plant", str(path), "--id", "0",
                                                  "--no-signing"]))
    try:
        assert plant.link.remote_addr is None and plant.clock == "lockstep"
        assert plant.hold_steps == 50
    finally:
        plant.link.close()


def test_a_host_that_is_not_this_machine_is_refused_before_anything_starts(tmp_path):
    base = free_base_port(13)
    # 192.0.2.0/24 is TEST-NET-1 (RFC 5737): never an address of this machine
    path = _scenario_file(tmp_path, f'base_port = {base}\ncontroller_hosts = "192.0.2.7"')
    sc = load_scenario(path)
    with pytest.raises(ScenarioError, match=r"controller0: host 192\.0\.2\.7 is not an address "
                                            r"of this machine.*--external"):
        execute(sc, RunOptions(out_dir=tmp_path / "udp", duration_s=0.1, transport="udp",
                               record=False, report=False))
    assert processes_mentioning(f"127.0.0.1:{base}") == []


DURATION_S = 0.2


def test_lockstep_udp_run_with_ports_from_the_scenario(tmp_path):
    base = free_base_port(13)
    path = _scenario_file(tmp_path, f'host = "127.0.0.1"\nbase_port = {base}\n'
                                    'plant_hosts = "127.0.0.1"\ncontroller_hosts = '
                                    + repr(["127.0.0.1"] * 13).replace("'", '"'))
    sc = load_scenario(path)
    ref, code_ref = execute(sc, RunOptions(out_dir=tmp_path / "inproc", duration_s=DURATION_S,
                                           record=False, report=False))
    udp, code_udp = execute(sc, RunOptions(out_dir=tmp_path / "udp", duration_s=DURATION_S,
                                           transport="udp", record=False, report=False))
    assert code_ref == code_udp == 0
    net = udp["counters"]["net"]
    assert net["ports"]["router"] == base and net["ports"]["plants"] == base + 1
    assert net["ports"]["controller_hosts"] == ["127.0.0.1"] * 13
    assert set(net["exit_codes"].values()) == {0} and net["controllers_lost"] == []
    assert np.array_equal(udp["final"]["positions_m"], ref["final"]["positions_m"])
    assert udp["outcome"] == ref["outcome"]
    assert processes_mentioning(f"127.0.0.1:{base}") == []


def test_one_default_per_setting_for_cosim_run_cosim_plant_and_the_schema():
    """[net] defaults live in NetOptions: a plant started by hand (``cosim plant``) falls
    back after as long as one started by ``cosim run``, and the scenario schema's [net]
    defaults are NetOptions'."""
    from cosim.net.options import SCENARIO_KEYS, net_default
    from cosim.config.scenario import SCHEMA

    ap = _run_parser()
    plant = ap.parse_args(["plant", "x.toml", "--id", "0"])
    ctrl = ap.parse_args(["controller", "x.toml", "--id", "0"])
    assert plant.fallback_ms == NetOptions().plant_fallback_ms == net_default("plant_fallback_ms")
    assert plant.resend_ms == ctrl.resend_ms == NetOptions().resend_ms
    for key in SCENARIO_KEYS:
        assert SCHEMA["net"][key].default == net_default(key), key


@pytest.mark.parametrize("value", [-5.0, 0.0, float("nan"), float("inf")])
def test_a_bad_udp_time_on_the_command_line_is_refused_before_anything_is_created(tmp_path,
                                                                                  value):
    """``--hold-ms -5`` was accepted on the command line (and refused in ``[net]``)."""
    out = tmp_path / "run"
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    with pytest.raises(ScenarioError, match=r"--hold-ms / \[net\]\.hold_ms must be a finite"):
        execute(sc, RunOptions(out_dir=out, duration_s=0.1, transport="udp",
                               net={"hold_ms": value}))
    assert not out.exists()


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_cosim_plant_with_an_id_outside_the_swarm_is_bad_input_exit_2(kind):
    """Exit 2 of the exit-code table (cosim.cli.common; their exit 0, stopped by SIGTERM, is
    every UDP run's ``exit_codes``, tests/test_net_lockstep.py)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "cosim", kind,
                        str(SCENARIOS / "paper_13uav.toml"), "--id", "13"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [f"cosim {kind} 13: --id 13: the scenario has UAVs "
                                             "0..12"]

"""``cosim plant``, ``cosim controller`` and the UDP options of ``cosim run``.

``add_parsers(sub)`` is called by :mod:`cosim.cli` (SUBCOMMAND_MODULES). It
adds the two subcommands, and the options of ``--transport udp`` to the
existing ``run`` parser (dest ``net_*``; ``cosim.cli`` passes them on to
:class:`cosim.run.RunOptions` ``.net``).
"""
from __future__ import annotations

import os
import sys
from typing import NoReturn

from controllers.registry import law_names

from cosim.cli.common import add_renamed
from cosim.net.host import id_list, int_list
from cosim.net.options import CLOCK_NAMES, PACE_NAMES, net_default
from cosim.plants.registry import plant_names
from cosim.config.schema import RegistryNames

__all__ = ["add_parsers"]


def _add_run_options(run) -> None:
    g = run.add_argument_group("--transport udp (cosim.net); --telemetry-out for every transport")
    g.add_argument("--clock", dest="net_clock", choices=CLOCK_NAMES,
                   help="udp: lockstep (deterministic) or realtime (wall clock); default: "
                        f"[net].clock, else {net_default('clock')}")
    g.add_argument("--base-port", dest="net_base_port", type=int, metavar="PORT",
                   help="udp: router port; plant i on PORT+1+i, controller i on PORT+1+N+i "
                        f"(default: [net].base_port, else {net_default('base_port')})")
    g.add_argument("--host", dest="net_host", metavar="ADDR",
                   help="udp: the router's address, and every process's unless given below "
                        f"(default: [net].host, else {net_default('host')})")
    g.add_argument("--plant-hosts", dest="net_plant_hosts", metavar="H[,H...]",
                   help="udp: where plant i binds and is reached: one host or N, comma-"
                        "separated (default: [net].plant_hosts, else --host)")
    g.add_argument("--controller-hosts", dest="net_controller_hosts", metavar="H[,H...]",
                   help="udp: likewise for controller i (default: [net].controller_hosts, "
                        "else --host)")
    g.add_argument("--key-file", dest="net_key_file", metavar="FILE",
                   help="udp: the swarm secret (64 hex digits; each UAV's key is derived from "
                        "it), or a directory of uav<i>.key; default $COSIM_MAVLINK_KEY, "
                        "else a fresh secret for this run")
    g.add_argument("--no-signing", dest="net_signing", action="store_false", default=None,
                   help="udp: sign nothing and check nothing (trusted set-ups only)")
    g.add_argument("--telemetry-out", dest="net_telemetry_out", metavar="HOST:PORT",
                   help="any transport: send the swarm here as N MAVLink systems (system id = "
                        "UAV + 1: GLOBAL_POSITION_INT from [initial].origin_*, HOME_POSITION, "
                        "VFR_HUD, ...), for QGroundControl, MAVProxy or any MAVLink viewer "
                        "(cosim.net.viewer)")
    g.add_argument("--telemetry-pace", dest="net_telemetry_pace", choices=PACE_NAMES,
                   help="--telemetry-out: realtime (default: no faster than the simulated "
                        "time) or off (as fast as the run goes)")
    g.add_argument("--external", dest="net_external", metavar="NAMES",
                   help="udp: do not start these (e.g. controller3,plant5): print their command "
                        "lines and wait for them (a controller board, another machine)")
    g.add_argument("--kill", dest="net_kill", metavar="NAME@S[,...]",
                   help="udp: fault injection: SIGKILL these processes when the run reaches "
                        "S simulated seconds (e.g. controller3@2.0): the same fault at the same "
                        "step on any machine")
    g.add_argument("--hang-s", dest="net_hang_s", type=float, metavar="S",
                   help="udp lockstep: a live process silent this long is reported hung and "
                        "treated as lost (an exited one, or one whose socket is gone, is "
                        f"lost at once; default {net_default('hang_s'):g})")
    g.add_argument("--uavs-per-process", dest="net_uavs_per_process", type=int, metavar="K",
                   help="udp: one process hosts K UAVs' plants, another their "
                        "controllers, each UAV with its own port, key and messages (default: "
                        f"[net].uavs_per_process, else {net_default('uavs_per_process')})")
    g.add_argument("--hold-ms", dest="net_hold_ms", type=float, metavar="MS",
                   help="udp realtime: hold a late set-point at most MS, then fall back "
                        f"(default: [net].hold_ms, else {net_default('hold_ms'):g})")


def _add_uav_args(p) -> None:
    """The options a plant and a controller process share."""
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--id", type=id_list, required=True, metavar="I[,J...]",
                   help="UAV index (0-based); several: one process hosts them all, and "
                        "--port, --key-file, --summary-json (and --plant-addr) then take one value "
                        "per UAV, comma-separated (cosim.net.host)")
    p.add_argument("--seed", type=int, help="seed of the initial state (default: scenario's)")
    p.add_argument("--bind", metavar="ADDR", help="address to listen on (default: the "
                                                  "scenario's [net], else 127.0.0.1)")
    add_renamed(p, "--host", "--bind", "bind")
    p.add_argument("--key-file", help="this UAV's signing key file (default: $COSIM_MAVLINK_KEY)")
    p.add_argument("--no-signing", action="store_true", help="sign nothing, check nothing")
    p.add_argument("--summary-json", metavar="FILE",
                   help="write this process's JSON report (its counters) to FILE on exit")
    add_renamed(p, "--report", "--summary-json", "summary_json")
    p.add_argument("--allow-assumption-violations", action="store_true")
    p.add_argument("--impair", metavar="KEY=V[,...]",
                   help="impair what this process sends (the run's whole [net.impair] as "
                        "cosim run --impair writes it; default: the scenario's [net.impair])")


def _add_plant(sub) -> None:
    p = sub.add_parser("plant", help="one UAV's plant as a MAVLink 2 UDP server",
                       description="Serve one UAV's plant over MAVLink 2 / UDP "
                                   "(see cosim.net.plant_proc).")
    _add_uav_args(p)
    p.add_argument("--plant", choices=RegistryNames(plant_names),
                   help="plant fidelity (default: the scenario's [sim].plant)")
    p.add_argument("--port", type=int_list, help="UDP port to serve on (0: any free; default: "
                                            "B+1+I from the scenario's [net], else 0)")
    p.add_argument("--router", metavar="HOST:PORT",
                   help="where states go (default: the scenario's [net] router, else the "
                        "first authenticated peer)")
    p.add_argument("--output", choices=("cosim", "common", "both"), default="cosim",
                   help="state messages: COSIM_STATE, LOCAL_POSITION_NED+ATTITUDE, or both")
    p.add_argument("--clock", choices=CLOCK_NAMES,
                   help=f"default: the scenario's [net].clock, else {net_default('clock')}")
    p.add_argument("--resend-ms", type=float, default=net_default("resend_ms"),
                   help="lockstep: re-send the state after this long without a set-point "
                        "(default: %(default)g)")
    p.add_argument("--fallback-ms", type=float, default=net_default("plant_fallback_ms"),
                   help="lockstep: fall back after this long without a set-point once "
                        "started (default: %(default)g; cosim run gives its plants twice "
                        "its hang limit: there the router's clock decides)")
    p.add_argument("--hold-ms", type=float,
                   help="realtime: hold a late set-point at most this long, then fall back "
                        f"(default: [net].hold_ms, else {net_default('hold_ms'):g})")
    p.add_argument("--print-port", action="store_true",
                   help="print 'PORT <n>' on stdout once bound (for --port 0)")


def _add_controller(sub) -> None:
    p = sub.add_parser("controller", help="one UAV's flocking controller over MAVLink 2 / UDP",
                       description="One UAV's flocking controller (see cosim.net.controller_proc).")
    _add_uav_args(p)
    p.add_argument("--controller", choices=RegistryNames(law_names),
                   help="control laws (default: the scenario's [sim].controller)")
    p.add_argument("--port", type=int_list, help="UDP port (0: any free; default: B+1+N+I from "
                                            "the scenario's [net], else 0)")
    p.add_argument("--plant-addr", metavar="HOST:PORT",
                   help="this UAV's plant (default: from the scenario's [net], else "
                        "127.0.0.1:14601+I)")
    p.add_argument("--router", metavar="HOST:PORT",
                   help="the router that relays the swarm's states (default: from the "
                        "scenario's [net], else 127.0.0.1:14600)")
    p.add_argument("--resend-ms", type=float, default=net_default("resend_ms"),
                   help="re-send the last set-point after this long without a new batch "
                        "(default: %(default)g)")
    p.add_argument("--no-router-copy", action="store_true",
                   help="lockstep: send the set-point to the plant only (the plant hands it "
                        "to the router with its next state; cosim run gives this)")


def _exit_process(code: int) -> NoReturn:
    """End a plant or controller process at once, skipping the interpreter's teardown.

    The node has already written its report and closed its link and models
    (:func:`cosim.net.common.run_node`); what is left is the interpreter's
    clean-up of its modules, ~0.15 s per process, ~0.45 s once numba's
    compiled code is loaded. With 2N processes stopping together on 2 cores
    that alone outlasted the orchestrator's 5 s grace period, which then
    killed them (exit -9, measured).
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _cmd_plant(args) -> NoReturn:
    from cosim.net.host import run_plants

    _exit_process(run_plants(args))


def _cmd_controller(args) -> NoReturn:
    from cosim.net.host import run_controllers

    _exit_process(run_controllers(args))


def add_parsers(sub) -> dict:
    run = sub.choices.get("run")
    if run is not None:
        _add_run_options(run)
    _add_plant(sub)
    _add_controller(sub)
    return {"plant": _cmd_plant, "controller": _cmd_controller}

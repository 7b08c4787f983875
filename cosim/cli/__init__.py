"""The ``cosim`` command line.

``cosim run SCENARIO [--plant P] [--controller C] [--duration S] [--seed N] [--out DIR]
[--set section.key=VALUE ...] [--overwrite]`` runs a scenario headless and writes
summary.json, telemetry.parquet and swarm.parquet into DIR; ``cosim rerun DIR [--out
DIR2]`` runs it again from DIR/summary.json alone (cosim.run.rerun). Exit codes: 0 a run
that ended (whatever its outcome), 1 a run that failed while running (the data is
kept), 2 a bad scenario, option or output directory (one line naming the key,
nothing created), 130 a run stopped by Ctrl-C (SIGINT) or SIGTERM (the data is kept).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from controllers.registry import law_names

from cosim.cli.common import (EXIT_BAD_INPUT, EXIT_CODES, EXIT_FAILED, EXIT_INTERRUPTED,
                              add_verbosity, configure_logging, verbosity_level)
from cosim.errors import RunAborted, ScenarioError, SimulationError, interruption
from cosim.plants.registry import plant_names
from cosim.config.schema import RegistryNames
from cosim.run.transports import transport_names

__all__ = ["main"]


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="run a scenario headless",
                       description="Run a scenario headless and write its outputs.")
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper_13uav.toml")
    p.add_argument("--plant", choices=RegistryNames(plant_names),
                   help="plant fidelity (default: the scenario's [sim].plant)")
    p.add_argument("--controller", choices=RegistryNames(law_names),
                   help="control laws (default: the scenario's [sim].controller)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the initial speeds/headings")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output directory (default runs/<scenario>-<controller>-<plant>-seed<N>)")
    p.add_argument("--transport", choices=RegistryNames(transport_names), default="inproc",
                   help="inproc: in this process; udp: a plant and a controller process per "
                        "UAV over MAVLink 2 (options below, cosim.net)")
    p.add_argument("--allow-assumption-violations", action="store_true",
                   help="run an initial state that violates Assumptions 2-4 (for studies)")
    p.add_argument("--no-record", action="store_true",
                   help="do not write DIR/recording.rrd (the rerun recording)")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the PNG figures (cosim report) into DIR")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="change one scenario key for this run, VALUE in TOML syntax (e.g. "
                        "malicious.k_r=100, flight.wind_ne_mps=[3,-2]); repeatable; "
                        "validated like the file; recorded in summary.json")
    p.add_argument("--delay-steps", metavar="D",
                   help="apply each set-point D control periods after the state it was "
                        "computed from (0..1000; in process only; the same as --set "
                        "sim.delay_steps=D; zero acceleration over the first D periods)")
    p.add_argument("--setpoint-loss", metavar="P",
                   help="lose each UAV's set-point of a control period with probability P "
                        "(0 <= P < 1; in process only; the same as --set sim.setpoint_loss=P; "
                        "seeded by the run's seed; the last one held for [sim].setpoint_hold_ms, "
                        "then zero acceleration; cosim.loop.loss)")
    p.add_argument("--impair", metavar="KEY=V[,...]",
                   help="udp: impair every link, seeded by the run's seed, e.g. loss=0.2,"
                        "dup=0.05,reorder=0.1,delay_ms=20,jitter_ms=5,corrupt=0.01 (keys of "
                        "[net.impair], replacing the scenario's one by one; CLASS.KEY=V for "
                        "one link class: states, setpoints, relay; the same as --set "
                        "net.impair={...}; cosim.net.impair)")
    p.add_argument("--overwrite", action="store_true",
                   help="use DIR even if it holds another run (its outputs are removed); "
                        "without it only a finished run of the same command is replaced")
    p.add_argument("--flush-s", type=float, default=None, metavar="S",
                   help="write the samples to DIR's journal at least every S seconds of wall "
                        "time (default 5; 0: every sample), so a killed run keeps them "
                        "(cosim recover DIR)")
    p.add_argument("--live", nargs="?", const="spawn", metavar="spawn|web|ADDRESS",
                   help="stream the recording to a rerun viewer as the run goes: spawn (the "
                        "default) the native viewer, serve the web viewer (web), or a running "
                        "viewer's address rerun+http://HOST:PORT/proxy (cosim.output.live)")
    p.add_argument("--live-bind", metavar="ADDR",
                   help="--live web: the address to serve on (default 127.0.0.1)")
    p.add_argument("--live-port", type=int, metavar="PORT",
                   help="--live web: the page's port (default 9090)")
    p.add_argument("--live-data-port", type=int, metavar="PORT",
                   help="--live web/spawn: the viewer's gRPC port (default 9876)")
    p.epilog = ("Ctrl-C or SIGTERM: the run stops at its next control sample; telemetry and "
                "summary.json (outcome 'interrupted', the current verdict in "
                "'outcome_estimate') are written, the recording and figures skipped; exit "
                "130 for both signals. A signal while the recording or figures are written "
                "abandons them and exits at once (130).")


def _containment_lines(s: dict) -> list[str]:
    """One line per malicious agent (its cage's containment error and Layer 2)."""
    f = s["final"]
    per = f.get("per_malicious") or []
    if len(per) <= 1:
        return [f"  containment error    {f['containment_error_m']:.4g} m   (Layer 2 to UAV "
                f"{s['malicious'][0]} vs {s['layer2']})"]
    return [f"  containment error    {g['containment_error_m']:.4g} m   (Layer 2 to UAV "
            f"{g['id']} vs {g['layer2']}{', escaped' if g['escaped'] else ''})" for g in per]


def _detection_lines(s: dict) -> list[str]:
    """One line per flag of a detecting law (``--controller paper-detect``): when, the
    latency against the true onset, and the Layer 2 built or why none was."""
    det = s.get("detect")
    if det is None:
        return []
    events = s.get("detections") or []
    if not events:
        return ["  detections           none"]
    out = []
    for e in events:
        what = (f"latency {e['latency_s']:.2f} s" if e.get("latency_s") is not None
                else "false positive")
        built = (f"Layer 2 {e['layer2']}" if e.get("layer2") is not None
                 else "refused: " + "; ".join(e.get("refused") or []))
        out.append(f"  detected             UAV {e['agent']} at {e['t_s']:.2f} s ({what}), "
                   f"{built}")
    return out


def _print_summary(s: dict, out: Path) -> None:
    f = s["final"]
    outcome = s["outcome"]
    if s.get("outcome_estimate"):
        outcome += f" (at the stop: {s['outcome_estimate']})"
    lines = [
        f"{s['scenario']}: {s['controller']} controller, {s['plant']} plant, seed {s['seed']}",
        f"  outcome              {outcome}",
        *_containment_lines(s),
        f"  velocity spread      {f['velocity_spread_mps']:.4g} m/s",
        f"  min separation       {s['min_separation_m']:.3f} m at t = "
        f"{s['min_separation_t_s']:.2f} s",
        f"  edges lost           {s['edges_lost']} of {s['edges_initial']}",
    ]
    lines += _detection_lines(s)
    if s["estimate"]["k_hat"] is not None:
        kh = ", ".join(f"{x:.4g}" for x in s["estimate"]["k_hat"])
        kt = ", ".join(f"{x:.4g}" for x in s["estimate"]["k_true"])
        lines.append(f"  k_hat                ({kh})  true ({kt})")
        ly = s["lyapunov"]
        if ly["H0"] is not None and ly["H_final"] is not None:
            lines.append(f"  H                    {ly['H0']:.6g} -> {ly['H_final']:.6g} "
                         f"(max rise {ly['max_increase']:.3g})")
    lines.append(f"  {s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s "
                 f"({(s['real_time_factor'] or 0.0):.2f}x real time)")
    lines.append(f"  outputs in {out}/")
    print("\n".join(lines))


def _scenario_of(args):
    from cosim.config.scenario import apply_overrides, load_scenario

    sc = load_scenario(args.scenario)
    overrides = list(args.overrides)
    if getattr(args, "delay_steps", None) is not None:   # checked by the schema, like --set
        overrides.append(f"sim.delay_steps={args.delay_steps}")
    if getattr(args, "setpoint_loss", None) is not None:
        overrides.append(f"sim.setpoint_loss={args.setpoint_loss}")
    sc = apply_overrides(sc, overrides) if overrides else sc
    if getattr(args, "impair", None) is not None:
        sc = _with_impair(sc, args.impair)
    return sc


def _with_impair(sc, spec: str):
    """``--impair SPEC``: the scenario's ``[net.impair]`` with SPEC's keys replacing its own,
    as the override ``net.impair={...}`` (checked first, errors starting ``--impair: ``)."""
    from cosim.net.impair import merge_impair, parse_impair_spec
    from cosim.config.scenario import apply_overrides, check_impair_table

    merged = merge_impair((sc.raw.get("net") or {}).get("impair"), parse_impair_spec(spec))
    check_impair_table("--impair: ", merged)
    return apply_overrides(sc, {"net.impair": merged})


def _add_rerun(sub) -> None:
    p = sub.add_parser("rerun", help="run a run again from its summary.json alone",
                       description="Run the run of DIR again from DIR/summary.json alone: "
                                   "its scenario_text (the scenario as it ran, overrides "
                                   "applied) with the options it recorded (plant, controller, "
                                   "seed, duration, overrides). The scenario file is not "
                                   "read; in process the telemetry is the same to the bit.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory (cosim run --out)")
    p.add_argument("--out", type=Path, metavar="DIR2",
                   help="output directory (default DIR-rerun, next to DIR)")
    p.add_argument("--no-record", action="store_true",
                   help="do not write DIR2/recording.rrd (the rerun recording)")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the PNG figures (cosim report) into DIR2")
    p.add_argument("--overwrite", action="store_true",
                   help="use DIR2 even if it holds another run (its outputs are removed)")


def _cmd_rerun(args) -> int:
    from cosim.run.rerun import rerun_plan

    sc, opts = rerun_plan(args.run_dir, args.out)
    opts.overwrite = args.overwrite
    return _execute_and_print(sc, opts, args)


def _cmd_run(args) -> int:
    from cosim.output.live import parse_live
    from cosim.run import RunOptions, default_out_dir

    sc = _scenario_of(args)
    opts = RunOptions(plant=args.plant, controller=args.controller, duration_s=args.duration,
                      seed=args.seed, out_dir=args.out, transport=args.transport,
                      allow_violations=args.allow_assumption_violations,
                      net={k[4:]: v for k, v in vars(args).items()
                           if k.startswith("net_") and v is not None},
                      overwrite=args.overwrite)
    if args.flush_s is not None:
        if not args.flush_s >= 0:
            raise ScenarioError(f"--flush-s {args.flush_s:g}: must be >= 0")
        opts.flush_s = args.flush_s
    opts.live = parse_live(args.live, args.live_bind, args.live_port, args.live_data_port)
    opts.out_dir = Path(opts.out_dir or default_out_dir(sc, opts))
    return _execute_and_print(sc, opts, args)


def _execute_and_print(sc, opts, args) -> int:
    """Run ``sc`` with ``opts`` (out_dir set) and the common flags of ``args`` (record,
    report, quiet); print the summary; the exit code."""
    from cosim.output.progress import make_progress
    from cosim.run import execute

    out = opts.out_dir
    opts.record = not args.no_record
    opts.report = not args.no_report
    duration = sc.scenario.duration_s if opts.duration_s is None else opts.duration_s
    opts.progress = make_progress(duration, sc.name, sc.outcome, quiet=args.quiet,
                                  stream=sys.stderr)
    try:   # signals: cosim.run.execute handles them (the loop stops at its next sample)
        summary, code = execute(sc, opts)
    finally:
        if opts.progress is not None:
            opts.progress.close()
    if not args.quiet:
        _print_summary(summary, out)
    if code:
        why = summary["error"] or (f"{summary.get('interrupted_by') or 'a signal'} after the "
                                   "run ended: the recording and figures were skipped")
        print(f"cosim: run failed: {why}", file=sys.stderr)
    return code


# Further subcommands live in their own modules, each with
# ``add_parsers(sub) -> {name: handler}``; list them here.
SUBCOMMAND_MODULES: tuple[str, ...] = ("cosim.cli.net", "cosim.cli.report", "cosim.cli.sweep",
                                        "cosim.cli.generate", "cosim.cli.keys",
                                        "cosim.cli.recover")


class _Version(argparse.Action):
    """``cosim --version``: ``cosim 0.1.0`` (plus ``, commit <hash>[, modified]`` when run
    from a git checkout); git is asked only when the option is given."""

    def __call__(self, parser, namespace, values, option_string=None):
        from cosim.output.provenance import cosim_version, git_state

        commit, dirty = git_state()
        extra = "" if commit is None else f" (commit {commit[:12]}{', modified' if dirty else ''})"
        print(f"cosim {cosim_version()}{extra}")
        parser.exit()


#: commands that handle SIGTERM themselves as their normal stop (cosim.net.common.run_node)
OWN_SIGTERM = ("plant", "controller")


def _parser() -> tuple[argparse.ArgumentParser, dict]:
    """The ``cosim`` parser (every command with ``-v``/``-q``) and {command: handler}."""
    import importlib

    parser = argparse.ArgumentParser(
        prog="cosim", description="Flocking against a malicious agent: co-simulation.",
        epilog="Exit codes (every command): " + "; ".join(
            f"{code} {what.split(':')[0]}" for code, what in EXIT_CODES.items()))
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="print the version of cosim (and the checkout's commit) and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_rerun(sub)
    handlers = {"run": _cmd_run, "rerun": _cmd_rerun}
    for name in SUBCOMMAND_MODULES:
        handlers.update(importlib.import_module(name).add_parsers(sub))
    for p in sub.choices.values():
        add_verbosity(p)
    return parser, handlers


def _sigterm(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv=None) -> int:
    """``cosim``: parse ``argv``, set up logging, run the command; its exit code
    (:data:`cosim.cli.common.EXIT_CODES`)."""
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    # a process started in the background inherits SIGINT ignored: Ctrl-C must still work
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread (main() called from a worker)
        pass
    parser, handlers = _parser()
    args = parser.parse_args(argv)
    configure_logging(verbosity_level(args))
    old_term = None
    if args.command not in OWN_SIGTERM:   # SIGTERM ends a command as Ctrl-C does: 130
        try:
            old_term = signal.signal(signal.SIGTERM, _sigterm)
        except ValueError:
            pass
    try:
        return handlers[args.command](args)
    except (ScenarioError, SimulationError) as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunAborted as exc:
        print(f"cosim: {exc}: the recording and figures were abandoned; summary.json and the "
              "telemetry are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (KeyboardInterrupt, SystemError) as exc:
        if interruption(exc) is None:   # a SystemError that no signal made
            raise
        print("cosim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of stdout went away (`cosim run ... | head`): what the run wrote is
        # kept; no traceback, and none from the flush at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())

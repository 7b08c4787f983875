"""``cosim recover DIR``: the outputs of a run that ended without writing them (killed),
from its journal (cosim.run.recover)."""
from __future__ import annotations

from pathlib import Path

__all__ = ["add_parsers", "cmd_recover"]


def add_parsers(sub) -> dict:
    p = sub.add_parser("recover", help="the outputs of a killed run, from its journal",
                       description="Turn the journal a killed run left in DIR (run.partial.json "
                                   "and the *.partial.arrows streams) into telemetry.parquet, "
                                   "swarm.parquet and summary.json (outcome 'killed', up to "
                                   "the last sample the run flushed). Then cosim report, "
                                   "record and replay read DIR like any run.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="the run directory of a killed run")
    return {"recover": cmd_recover}


def cmd_recover(args) -> int:
    from cosim.run.recover import recover

    s = recover(args.run_dir)   # ScenarioError: one line, exit 2 (cosim.cli.main)
    if not args.quiet:
        print(f"{args.run_dir}: recovered up to t = {s['sim_time_s']:.3f} s: outcome killed "
              f"(at that sample: {s['outcome_estimate']})")
    return 0

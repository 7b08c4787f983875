"""``cosim sweep STUDY.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--resume]``.

Runs a study (:mod:`cosim.study`) on Dask and writes ``results.parquet``,
``study.md``, ``study.png``, ``progress.json`` and one directory per run
(``runs/<run_id>/``) into DIR (default ``runs/sweep-<study name>``).

Exit codes: 0 every run reached an outcome or was refused at load (the condition in its
row); 1 some runs failed or lost their
worker (recorded in results.parquet); 2 bad input (the study file, a bad
override, an unreachable --scheduler): one line naming the key, nothing
started; 130 interrupted (Ctrl-C or SIGTERM): the finished runs are kept.

Also runnable as ``python -m cosim.cli.sweep STUDY.toml ...``.
"""
from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from pathlib import Path

from cosim.cli.common import add_verbosity, configure_logging, verbosity_level
from cosim.errors import ScenarioError

__all__ = ["add_parser", "add_parsers", "main"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep`` to ``subparsers``; its handler is :func:`main`."""
    p = subparsers.add_parser(
        "sweep", help="run a study: a sweep or Monte Carlo of a scenario on Dask",
        description="Run every run of a study file on a Dask cluster (local by default) "
                    "and write results.parquet, study.md and study.png.")
    _arguments(p)
    add_verbosity(p)
    p.set_defaults(handler=main)
    return p


def add_parsers(sub) -> dict:
    """The ``cosim.cli`` subcommand-module hook: ``{"sweep": main}``."""
    add_parser(sub)
    return {"sweep": main}


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", help="study TOML file, e.g. studies/smoke.toml")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output directory (default runs/sweep-<study name>)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit to an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--resume", action="store_true",
                   help="skip the runs whose summary in DIR is already complete")


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def main(args) -> int:
    """Run ``cosim sweep`` with parsed ``args``; returns the exit code."""
    from cosim.study import load_study
    from cosim.study.engine import run_study

    os.environ.setdefault("JSBSIM_DEBUG", "0")
    try:
        if args.workers is not None and args.workers < 1:
            raise ScenarioError(f"--workers: must be >= 1, got {args.workers}")
        if args.workers is not None and args.scheduler:
            raise ScenarioError("--workers: not with --scheduler (the cluster has its own)")
        study = load_study(args.study)
        out = args.out or Path("runs") / f"sweep-{study.name}"
        command = "cosim sweep " + " ".join(shlex.quote(a) for a in _argv(args))
        old = signal.signal(signal.SIGTERM, _sigterm)
        try:
            result = run_study(study, out, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, quiet=args.quiet, command=command,
                               study_text=Path(args.study).read_text())
        finally:
            signal.signal(signal.SIGTERM, old)
    except ScenarioError as exc:
        print(f"cosim sweep: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        rows = result.rows
        ok = sum(r.get("status") == "ok" for r in rows)
        refused = sum(r.get("status") == "refused" for r in rows)
        state = "interrupted" if result.interrupted else "finished"
        print(f"{study.name}: {state}, {len(rows)} of {len(study.tasks)} runs "
              f"({ok} with an outcome, {refused} refused at load, "
              f"{len(rows) - ok - refused} failed); outputs in {out}/")
        md = Path(out) / "study.md"
        if md.is_file():
            print(md.read_text().rstrip())
    return result.code


def _argv(args) -> list[str]:
    out = [str(args.study)]
    for flag, value in (("--out", args.out), ("--workers", args.workers),
                        ("--scheduler", args.scheduler)):
        if value is not None:
            out += [flag, str(value)]
    if args.resume:
        out.append("--resume")
    return out


def _standalone(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="cosim sweep", description=__doc__.split("\n")[0])
    _arguments(parser)
    add_verbosity(parser)
    args = parser.parse_args(argv)
    configure_logging(verbosity_level(args))
    return main(args)


if __name__ == "__main__":
    sys.exit(_standalone())

"""``cosim report DIR [--compare DIR2]`` and ``cosim replay DIR``.

``report`` writes the PNG figures of a finished run into DIR (cosim.report);
with ``--compare DIR2`` also one page comparing DIR with DIR2 (e.g. the paper
controller and the conventional baseline). ``replay`` opens DIR/recording.rrd
in the rerun viewer.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = ["add_parsers", "cmd_report", "cmd_replay", "find_viewer"]

INSTALL_HINT = ("the rerun viewer is not installed: pip install rerun-sdk==0.41.* (it ships "
                "the `rerun` viewer), or see https://rerun.io/docs/getting-started/installing-viewer")


def add_parsers(sub) -> dict:
    p = sub.add_parser("report", help="write the figures (Figs. 4-6) of a finished run",
                       description="Write PNG figures of a finished run into its directory.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory (cosim run --out)")
    p.add_argument("--compare", type=Path, metavar="DIR2",
                   help="a second run (e.g. the conventional baseline): also write "
                        "DIR/comparison_<DIR2 name>.png")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p = sub.add_parser("replay", help="open a run's recording.rrd in the rerun viewer",
                       description="Open DIR/recording.rrd in the rerun viewer.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory with recording.rrd")
    return {"report": cmd_report, "replay": cmd_replay}


def cmd_report(args) -> int:
    """Both runs are checked before anything is written; each run's figures are written
    all or none (cosim.report.write_report)."""
    from .report import NotARunDir, check_run, write_comparison, write_report

    try:
        check_run(args.run_dir)
        if args.compare is not None:
            check_run(args.compare)
        paths = write_report(args.run_dir)
        if args.compare is not None:
            write_report(args.compare)
            paths.append(write_comparison(args.run_dir, args.compare))
    except NotARunDir as exc:
        print(f"cosim report: {exc}", file=sys.stderr)
        return 2
    except (ValueError, OverflowError, RuntimeError) as exc:  # a figure that cannot be drawn
        print(f"cosim report: figures not written: {type(exc).__name__}: "
              f"{str(exc).splitlines()[0] if str(exc) else ''}", file=sys.stderr)
        return 1
    if not args.quiet:
        for p in paths:
            print(p)
    return 0


def find_viewer() -> str | None:
    """Path of the ``rerun`` executable: next to this Python first, then on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    return shutil.which("rerun")


def cmd_replay(args) -> int:
    rrd = Path(args.run_dir) / "recording.rrd"
    if not rrd.is_file():
        why = ("not a directory" if not Path(args.run_dir).is_dir() else
               "no recording.rrd (was it run with --no-record?)")
        print(f"cosim replay: {args.run_dir}: {why}", file=sys.stderr)
        return 2
    viewer = find_viewer()
    if viewer is None:
        print(f"cosim replay: {INSTALL_HINT}", file=sys.stderr)
        return 3
    try:
        code = subprocess.call([viewer, str(rrd)])
    except OSError as exc:
        print(f"cosim replay: could not start {viewer}: {exc}; {INSTALL_HINT}", file=sys.stderr)
        return 3
    if code and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                          or os.environ.get("WAYLAND_DISPLAY")):
        print(f"cosim replay: no display here (DISPLAY is not set); copy {rrd} to a machine "
              f"with one, or serve it to a browser: {viewer} --web-viewer {rrd}", file=sys.stderr)
    return code

"""``cosim report DIR [--compare DIR2]``, ``cosim replay DIR`` and ``cosim record DIR``.

``record`` writes DIR/recording.rrd from the run's files (cosim.output.recording).
``report`` writes the PNG figures of a finished run into DIR (cosim.output.report);
with ``--compare DIR2`` also one page comparing DIR with DIR2 (e.g. the paper
controller and the conventional baseline). ``replay`` opens DIR/recording.rrd
in the rerun viewer.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from cosim.cli.common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_MISSING, EXIT_OK
from cosim.output.live import find_viewer, web_url

__all__ = ["add_parsers", "cmd_record", "cmd_report", "cmd_replay", "find_viewer", "web_url"]

INSTALL_HINT = ("the rerun viewer is not installed: pip install rerun-sdk==0.41.* (it ships "
                "the `rerun` viewer), or see https://rerun.io/docs/getting-started/installing-viewer")


def add_parsers(sub) -> dict:
    p = sub.add_parser("report", help="write the figures (Figs. 4-6) of a finished run",
                       description="Write PNG figures of a finished run into its directory.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory (cosim run --out)")
    p.add_argument("--compare", type=Path, metavar="DIR2",
                   help="a second run (e.g. the conventional baseline): also write "
                        "DIR/comparison_<DIR2 name>.png")
    p = sub.add_parser("replay", help="open a run's recording.rrd in the rerun viewer",
                       description="Open DIR/recording.rrd in the rerun viewer; with --web, "
                                   "serve rerun's web viewer with it to a browser (a host "
                                   "without a display) until Ctrl-C.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory with recording.rrd")
    p.add_argument("--web", action="store_true",
                   help="serve the web viewer over HTTP, print its URL; Ctrl-C stops it")
    p.add_argument("--port", type=int, default=9090,
                   help="--web: HTTP port of the web viewer page (default 9090)")
    p.add_argument("--data-port", type=int, default=9876,
                   help="--web: port the page reads the recording from (default 9876)")
    p.add_argument("--bind", default="0.0.0.0",
                   help="--web: address to listen on (default all interfaces; 127.0.0.1 keeps "
                        "it to this machine, e.g. behind an ssh tunnel)")
    p = sub.add_parser("record", help="write a run's recording.rrd from its files",
                       description="Write DIR/recording.rrd from DIR's summary.json and "
                                   "Parquet files (a --no-record or interrupted run, or one "
                                   "whose recording was lost): the recording the run itself "
                                   "writes. An existing recording.rrd is replaced.")
    p.add_argument("run_dir", type=Path, metavar="DIR", help="a run directory (cosim run --out)")
    return {"report": cmd_report, "replay": cmd_replay, "record": cmd_record}


def cmd_record(args) -> int:
    """``cosim record DIR``: exit 2 (one line) for a directory that is not a run's."""
    from cosim.output.recording import record_run_dir
    from cosim.output.rundir import NotARunDir

    try:
        path = record_run_dir(args.run_dir)
    except NotARunDir as exc:
        print(f"cosim record: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"cosim record: the rerun SDK is not installed ({exc}): pip install "
              "rerun-sdk==0.41.*", file=sys.stderr)
        return EXIT_MISSING
    if not args.quiet:
        print(path)
    return 0


def cmd_report(args) -> int:
    """Both runs are checked before anything is written; each run's figures are written
    all or none (cosim.output.report.write_report)."""
    from cosim.output.report import NotARunDir, check_run, write_comparison, write_report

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


def cmd_replay(args) -> int:
    rrd = Path(args.run_dir) / "recording.rrd"
    if not rrd.is_file():
        why = ("not a directory" if not Path(args.run_dir).is_dir() else
               f"no recording.rrd (was it run with --no-record, or interrupted? `cosim "
               f"record {args.run_dir}` writes it from the run's files)")
        print(f"cosim replay: {args.run_dir}: {why}", file=sys.stderr)
        return 2
    if getattr(args, "web", False):
        for key in ("port", "data_port"):
            if not 1 <= getattr(args, key) <= 65535:
                print(f"cosim replay: --{key.replace('_', '-')}: {getattr(args, key)} is not a "
                      "port (1-65535)", file=sys.stderr)
                return 2
    viewer = find_viewer()
    if viewer is None:
        print(f"cosim replay: {INSTALL_HINT}", file=sys.stderr)
        return EXIT_MISSING
    if getattr(args, "web", False):
        return _serve_web(viewer, rrd, args)
    try:
        code = subprocess.call([viewer, str(rrd)])
    except OSError as exc:
        print(f"cosim replay: could not start {viewer}: {exc}; {INSTALL_HINT}", file=sys.stderr)
        return EXIT_MISSING
    if code and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                          or os.environ.get("WAYLAND_DISPLAY")):
        print(f"cosim replay: the viewer exited with code {code}: no display here (DISPLAY "
              f"is not set); serve it to a browser instead: cosim replay {args.run_dir} --web",
              file=sys.stderr)
    elif code:
        print(f"cosim replay: the viewer exited with code {code}", file=sys.stderr)
    return EXIT_FAILED if code else EXIT_OK


class _Stop(Exception):
    """SIGTERM while serving (handled like Ctrl-C)."""


def _serve_web(viewer: str, rrd: Path, args) -> int:
    """``rerun --serve-web`` on the recording until it exits, Ctrl-C or SIGTERM.

    The viewer runs in its own session (a terminal's Ctrl-C reaches this process
    only), and is stopped here: SIGINT, then SIGTERM, then SIGKILL, each given a
    few seconds. Exit 130 after Ctrl-C or SIGTERM, 1 if the viewer failed, else 0.
    """
    import signal
    import socket

    argv = [viewer, "--serve-web", "--bind", args.bind, "--web-viewer-port", str(args.port),
            "--port", str(args.data_port), str(rrd)]
    local = args.bind in ("127.0.0.1", "localhost", "::1")
    host = "127.0.0.1" if local else socket.gethostname()
    try:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        print(f"cosim replay: could not start {viewer}: {exc}; {INSTALL_HINT}", file=sys.stderr)
        return EXIT_MISSING
    url = web_url(host, args.port, args.data_port)
    print(f"cosim replay: serving {rrd} in rerun's web viewer at\n  {url}\n  (ports "
          f"{args.port} and {args.data_port} on {args.bind}; Ctrl-C stops it)", flush=True)

    def on_term(signum, frame):
        raise _Stop

    old_int, old_term = signal.getsignal(signal.SIGINT), signal.signal(signal.SIGTERM, on_term)
    try:
        code = proc.wait()
    except (KeyboardInterrupt, _Stop):
        code = EXIT_INTERRUPTED
        for sig in (signal.SIGINT, signal.SIGTERM):       # a second signal: still stop cleanly
            signal.signal(sig, signal.SIG_IGN)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            try:
                proc.send_signal(sig)
                proc.wait(timeout=5)
                break
            except subprocess.TimeoutExpired:
                continue
        print("cosim replay: stopped", file=sys.stderr)
        return code
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    if code:
        print(f"cosim replay: the web viewer exited with code {code} (is port {args.port} or "
              f"{args.data_port} in use? try --port/--data-port)", file=sys.stderr)
    return EXIT_FAILED if code else EXIT_OK

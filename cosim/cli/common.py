"""What every ``cosim`` command shares: ``-v``/``-q``, logging, exit codes, renamed options.

* :func:`add_verbosity` gives a command ``-v/--verbose`` and ``-q/--quiet``;
  :func:`configure_logging` (called once per command by :func:`cosim.cli.main`) sets the
  ``cosim`` and ``controllers`` loggers from them. Library modules log with
  ``logging.getLogger(__name__)`` and never print diagnostics; their messages carry their
  own prefix (``cosim: ...``, ``cosim plant 3: ...``), so the default format is the
  message alone, on stderr.

  ======== ========= =====================================================================
  option   level     what is shown on stderr
  ======== ========= =====================================================================
  ``-q``   WARNING   warnings and errors only; no progress, no summary
  (none)   INFO      the notes a command makes as it goes, progress on a terminal
  ``-v``   DEBUG     also the debug messages, each with its level and logger
  ======== ========= =====================================================================

* :data:`EXIT_CODES` is the one exit-code table (README, "Exit codes"), and
  :data:`COMMAND_EXIT_CODES` the codes each command can end with; ``tests/test_cli.py``
  runs every command into each of its codes.
* :func:`add_renamed` keeps an option's old name working for one release, with a one-line
  warning on stderr.
"""
from __future__ import annotations

import argparse
import logging
import sys

__all__ = ["COMMAND_EXIT_CODES", "EXIT_BAD_INPUT", "EXIT_CODES", "EXIT_FAILED",
           "EXIT_INTERRUPTED", "EXIT_MISSING", "EXIT_OK", "add_renamed", "add_verbosity",
           "configure_logging", "verbosity_level"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_MISSING = 3
EXIT_INTERRUPTED = 130   # 128 + SIGINT, for SIGTERM too (cosim.errors.EXIT_INTERRUPTED)

#: code -> what it means, for every command
EXIT_CODES = {
    EXIT_OK: "done: a run that ended (whatever its outcome), a sweep whose every run has a "
             "row, a file written, a check that holds",
    EXIT_FAILED: "failed while working: one line on stderr, what it had is written",
    EXIT_BAD_INPUT: "bad input: one line on stderr naming it, nothing created",
    EXIT_MISSING: "a program it needs is not installed (the rerun viewer or SDK)",
    EXIT_INTERRUPTED: "interrupted by Ctrl-C (SIGINT) or SIGTERM: what finished is kept",
}

#: command -> the codes it can end with (a plant or controller process is stopped by
#: SIGTERM or SIGHUP from its orchestrator: that is its normal end, exit 0)
COMMAND_EXIT_CODES = {
    "run": (0, 1, 2, 130), "rerun": (0, 1, 2, 130), "report": (0, 1, 2, 130),
    "record": (0, 2, 3, 130), "replay": (0, 1, 2, 3, 130), "recover": (0, 2, 130),
    "sweep": (0, 1, 2, 130), "generate": (0, 2, 130), "keys": (0, 1, 2, 130),
    "plant": (0, 2), "controller": (0, 2),
}

_HANDLER_NAME = "cosim-cli"


class _Stderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record is emitted."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):   # StreamHandler.__init__ sets it; sys.stderr is looked up
        pass


def add_verbosity(p: argparse.ArgumentParser) -> None:
    """``-v/--verbose`` and ``-q/--quiet`` on command parser ``p`` (unless it has them)."""
    if any("--quiet" in a.option_strings for a in p._actions):
        return
    g = p.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", action="count", default=0,
                   help="also print debug messages (logging level DEBUG)")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but warnings and errors (no progress, no summary)")


def verbosity_level(args) -> int:
    """The logging level of ``args``' ``-v``/``-q`` (INFO without either)."""
    if getattr(args, "quiet", False):
        return logging.WARNING
    return logging.DEBUG if getattr(args, "verbose", 0) else logging.INFO


def configure_logging(level: int = logging.INFO) -> None:
    """The one logging set-up of the command line: the ``cosim`` and ``controllers``
    loggers at ``level`` on stderr (replacing an earlier set-up of this function)."""
    fmt = ("%(levelname)s %(name)s: %(message)s" if level <= logging.DEBUG
           else "%(message)s")
    for name in ("cosim", "controllers"):
        logger = logging.getLogger(name)
        for h in [h for h in logger.handlers if h.get_name() == _HANDLER_NAME]:
            logger.removeHandler(h)
        h = _Stderr()
        h.set_name(_HANDLER_NAME)
        h.setFormatter(logging.Formatter(fmt))
        logger.addHandler(h)
        logger.setLevel(level)
        logger.propagate = False


class _Renamed(argparse.Action):
    """An option's old name: stores into the new one's dest, warns once on stderr."""

    def __init__(self, option_strings, dest, new: str = "", **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.new} (the "
              "old name goes in the next release)", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_renamed(p, old: str, new: str, dest: str, **kw) -> None:
    """Accept ``old`` as a deprecated spelling of option ``new`` (dest ``dest``)."""
    p.add_argument(old, dest=dest, action=_Renamed, new=new, default=argparse.SUPPRESS,
                   help=argparse.SUPPRESS, **kw)

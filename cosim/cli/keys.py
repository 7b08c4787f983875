"""``cosim keys [--write FILE | --check FILE]``: the reference of every scenario key."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.cli.common import add_renamed

__all__ = ["add_parsers"]


def _cmd_keys(args: argparse.Namespace) -> int:
    from cosim.config.reference import reference_text

    text = reference_text()
    if args.check is not None:
        try:
            have = args.check.read_text()
        except OSError as exc:
            print(f"cosim: cannot read {args.check}: {exc.strerror}", file=sys.stderr)
            return 2
        if have != text:
            print(f"cosim: {args.check} is stale: run `cosim keys --write {args.check}`",
                  file=sys.stderr)
            return 1
        return 0
    if args.out is not None:
        args.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def add_parsers(sub) -> dict:
    p = sub.add_parser("keys", help="the reference of every scenario key (docs/scenario.md)",
                       description="Print the reference of every scenario key, written "
                                   "from the schema (docs/scenario.md).")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", dest="out", type=Path, metavar="FILE", help="write it to FILE")
    add_renamed(p, "--out", "--write", "out", type=Path)
    g.add_argument("--check", type=Path, metavar="FILE",
                   help="exit 1 when FILE is not what the schema gives")
    return {"keys": _cmd_keys}

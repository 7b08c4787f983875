"""``cosim generate --n N ... --write FILE.toml``: a generated scenario (cosim.config.generate).

Nothing is written unless the scenario passes its checks; a bad argument is one line on
stderr and exit 2.
"""
from __future__ import annotations

import logging
import os
import shlex
import sys
import tempfile
from pathlib import Path

from cosim.cli.common import add_renamed
from cosim.errors import ScenarioError
from cosim.config.generate import DEFAULT_BASE, LAYOUTS, MAVLINK_MAX_N, default_command, generate

__all__ = ["add_parsers", "cmd_generate"]

log = logging.getLogger(__name__)


def add_parsers(sub) -> dict:
    p = sub.add_parser(
        "generate", help="write a scenario of N UAVs that satisfies Assumptions 2-4",
        description="Write a scenario of N UAVs (UAV 0 malicious, its Layer 2 around it, "
                    "Layer 3 outside its sensing disc) with the gains of a base scenario.")
    p.add_argument("--n", type=int, required=True, metavar="N", help="number of UAVs")
    p.add_argument("--dim", type=int, default=2,
                   help="2 or 3 (3: Layer 2 on a regular octahedron, or a tetrahedron for "
                        "N < 8; lattice or random layouts; an ideal-plant base)")
    p.add_argument("--malicious", type=int, default=1, metavar="K",
                   help="number of malicious agents (default 1; K > 1: 2-D, lattice or "
                        "random, UAVs 0..K-1, each with its own Layer 2 of 4)")
    p.add_argument("--layout", choices=LAYOUTS, default="lattice",
                   help="Layer-3 placement (default lattice)")
    p.add_argument("--seed", type=int, default=1,
                   help="seeds the random layout and the initial speeds/headings (default 1)")
    p.add_argument("--from", dest="base", default=DEFAULT_BASE, metavar="SCENARIO",
                   help=f"base scenario whose gains and settings are copied (default "
                        f"{DEFAULT_BASE}, in the current directory or else in the "
                        "repository the package runs from)")
    p.add_argument("--spacing", type=float, metavar="M",
                   help="Layer-3 spacing, m (default 2/3 of the sensing radius)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="[scenario].duration_s (default: the base's)")
    p.add_argument("--layer2", type=int, metavar="S", dest="n_layer2",
                   help="Layer-2 size: 3-8 in 2-D (a regular S-gon), 4-8 in 3-D (4: a "
                        "tetrahedron, 6: an octahedron, else a balanced set on the sphere); "
                        "default 4 in 2-D, 6 in 3-D (4 for N < 8)")
    p.add_argument("--perturb", type=float, default=0.0, metavar="F",
                   help="irregular cage: each Layer-2 UAV moved by F x its distance to the "
                        "malicious agent in a random direction ([initial].layer2_perturb, "
                        "seeded by the run's seed; 0 <= F < 1)")
    p.add_argument("--rotate", action="store_true",
                   help="turn Layer 2 about the malicious agent at random "
                        "([initial].layer2_rotate, seeded by the run's seed)")
    p.add_argument("--write", dest="out", type=Path, metavar="FILE.toml",
                   help="the scenario file to write (required)")
    add_renamed(p, "--out", "--write", "out", type=Path)
    return {"generate": cmd_generate}


def _check_out(out: Path) -> None:
    parent = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise ScenarioError(f"--write {out}: is a directory")
    if not parent.is_dir():
        why = f"{parent} is not a directory" if parent.exists() else \
            f"directory {parent} does not exist"
        raise ScenarioError(f"--write {out}: {why}")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ScenarioError(f"--write {out}: not writable")


def _write(out: Path, text: str) -> None:
    """Write ``text`` to ``out`` through a temporary file in the same directory."""
    parent = out.parent if str(out.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=parent)
    except OSError as exc:
        raise ScenarioError(f"--write {out}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, out)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise ScenarioError(f"--write {out}: cannot write: {exc.strerror}") from None


def cmd_generate(args, argv: list[str] | None = None) -> int:
    """Handler of ``cosim generate``; raises ScenarioError (the CLI prints it, exit 2)."""
    if args.out is None:
        raise ScenarioError("--write FILE.toml: the scenario file to write is required")
    _check_out(args.out)
    if args.base == DEFAULT_BASE and not Path(args.base).is_file():
        # outside the repository: the default base is the repository's own (editable install)
        from cosim.flight.params import REPO_ROOT

        if (REPO_ROOT / DEFAULT_BASE).is_file():
            args.base = str(REPO_ROOT / DEFAULT_BASE)
    if not Path(args.base).is_file():
        raise ScenarioError(f"--from {args.base}: no such file")
    words = sys.argv[1:] if argv is None else argv
    if words and words[0] == "generate":
        command = "cosim " + shlex.join(words)
    else:
        command = default_command(args.n, args.dim, args.malicious, args.layout, args.seed,
                                  args.base, args.spacing, args.duration, args.out,
                                  args.n_layer2, args.perturb, args.rotate)
    text = generate(args.n, args.dim, args.malicious, args.layout, args.seed, args.base,
                    spacing_m=args.spacing, duration_s=args.duration, name=args.out.stem,
                    command=command, n_layer2=args.n_layer2, perturb=args.perturb,
                    rotate=args.rotate)
    _write(args.out, text)
    if args.n > MAVLINK_MAX_N:
        log.warning(f"cosim generate: note: {args.n} UAVs run in process only; --transport "
                    f"udp needs N <= {MAVLINK_MAX_N} (MAVLink system ids)")
    return 0

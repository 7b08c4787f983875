"""Where a run came from: the versions of cosim and of what it runs on, and the commit.

:func:`provenance` is what summary.json records as ``cosim_version``, ``git_commit``,
``git_dirty`` and ``versions``. The commit is the one of the checkout cosim is imported
from (the directory holding ``cosim/`` and ``pyproject.toml`` is the top of a git work
tree); an installed cosim (a wheel in site-packages) has none, and neither has a
checkout when git is not installed. ``git_dirty`` says whether tracked files differ
from that commit, or files that git does not track are in the code's directories
(:data:`CODE`; others, such as run directories and scratch files, are not counted).
"""
from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["DISTRIBUTION", "checkout_state", "cosim_version", "git_state", "provenance",
           "versions"]

#: the name cosim is installed under (pyproject.toml [project].name)
DISTRIBUTION = "flocking-cosim"

#: the packages whose versions a run records (distribution names; None: not installed)
RECORDED = {"numpy": "numpy", "jsbsim": "jsbsim", "pymavlink": "pymavlink",
            "rerun": "rerun-sdk"}

#: the checkout's directories whose untracked files make it dirty
CODE = ("cosim", "controllers")


def cosim_version() -> str:
    """The installed package's version ("unknown" when cosim runs uninstalled)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def versions() -> dict[str, str | None]:
    """Python's version and those of :data:`RECORDED` (None for one not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name, dist in RECORDED.items():
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout cosim is imported from; (None, None) for none.

    Asked once per process: the code a process runs is the code it imported.
    """
    return checkout_state(Path(__file__).resolve().parents[2])


def checkout_state(root: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of ``root`` if it holds pyproject.toml and is the top of a git
    work tree, else (None, None)."""
    root = Path(root).resolve()
    if not (root / "pyproject.toml").is_file():
        return None, None
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:
        return None, None
    commit = _git(root, "rev-parse", "HEAD")
    if commit is None:
        return None, None
    tracked = _git(root, "status", "--porcelain", "--untracked-files=no")
    new_code = _git(root, "status", "--porcelain", "--", *CODE)
    if tracked is None or new_code is None:
        return commit, None
    return commit, bool(tracked or new_code)


def provenance() -> dict:
    """The summary's ``cosim_version``, ``git_commit``, ``git_dirty`` and ``versions``."""
    commit, dirty = git_state()
    return {"cosim_version": cosim_version(), "git_commit": commit, "git_dirty": dirty,
            "versions": versions()}

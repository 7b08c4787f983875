"""A sweep's progress: ``DIR/progress.json`` always, a one-line bar on a terminal.

``progress.json`` (rewritten atomically after every finished run):
``{"total", "done", "failed", "skipped", "remaining", "elapsed_s", "eta_s",
"state"}`` with ``state`` one of "running", "finished", "interrupted".
``done`` counts every finished run (``failed`` included); ``skipped`` the
runs ``--resume`` found finished. The ETA is the remaining runs times the mean
wall time per finished run so far.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

__all__ = ["SweepProgress"]


class SweepProgress:
    """Counts finished runs; writes progress.json; draws a bar when ``stream`` is a tty."""

    def __init__(self, out_dir: Path, total: int, skipped: int = 0, stream=None,
                 quiet: bool = False, label: str = ""):
        self.path = Path(out_dir) / "progress.json"
        self.total, self.skipped = total, skipped
        self.done = self.failed = 0
        self.label = label
        self.t0 = time.perf_counter()
        stream = stream if stream is not None else sys.stderr
        try:
            tty = stream.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.stream = stream if tty and not quiet else None
        self._width = 0
        self.write("running")

    def eta_s(self) -> float | None:
        if not self.done:
            return None
        remaining = self.total - self.skipped - self.done
        return (time.perf_counter() - self.t0) / self.done * remaining

    def add(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        self.write("running")
        self.draw()

    def state(self, state: str) -> dict:
        eta = self.eta_s()
        return {"total": self.total, "done": self.done, "failed": self.failed,
                "skipped": self.skipped, "remaining": self.total - self.skipped - self.done,
                "elapsed_s": round(time.perf_counter() - self.t0, 3),
                "eta_s": None if eta is None else round(eta, 1), "state": state}

    def write(self, state: str) -> None:
        tmp = self.path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.state(state)) + "\n")
        os.replace(tmp, self.path)

    def draw(self) -> None:
        if self.stream is None:
            return
        s = self.state("running")
        n = 20
        frac = (s["done"] + s["skipped"]) / s["total"] if s["total"] else 1.0
        filled = round(frac * n)
        bar = "#" * filled + "." * (n - filled)
        eta = "?" if s["eta_s"] is None else f"{s['eta_s']:.0f} s"
        text = (f"{self.label} [{bar}] {s['done'] + s['skipped']}/{s['total']} runs  "
                f"failed {s['failed']}  ETA {eta}")
        cols = shutil.get_terminal_size((100, 24)).columns
        text = text[: max(20, cols - 1)]
        self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
        self.stream.flush()
        self._width = len(text)

    def close(self, state: str) -> None:
        self.write(state)
        if self.stream is not None and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()

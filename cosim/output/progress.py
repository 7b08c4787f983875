"""A one-line progress bar for long runs, on a terminal only.

``make_progress(...)`` returns a callable for ``RunOptions.progress`` (the run
loop calls it at every telemetry sample with ``(t_s, wall_s, swarm_metrics)``),
or None when stderr (where every command's progress goes) is not a terminal or ``quiet``
is set. The bar appears
once a run has taken ``SHOW_AFTER_S`` of wall time (short runs stay silent),
redraws at most every ``REDRAW_S``, and shows the simulated time, the
real-time factor, the time left and the current outcome estimate (what the
outcome would be if the run ended now, from the swarm metrics). ``close()``
erases it so the summary prints on a clean line.
"""
from __future__ import annotations

import shutil
import sys

__all__ = ["ProgressBar", "make_progress", "estimate_outcome"]

SHOW_AFTER_S = 2.0
REDRAW_S = 0.2


def estimate_outcome(swarm: dict, thresholds: dict) -> str:
    """The outcome if the run ended at this sample (a cheap version of cosim.measure.metrics)."""
    def get(key, default=float("nan")):
        v = swarm.get(key, default)
        return default if v is None else float(v)

    spread, cont = get("velocity_spread_mps"), get("containment_error_m")
    if not spread == spread or spread > thresholds.get("divergence_speed_mps", float("inf")):
        return "diverging"
    if get("min_separation_m", float("inf")) < thresholds.get("collision_distance_m", 0.0):
        return "collision"
    if get("malicious_n_neighbours", 1) == 0:
        return "escaped"
    if cont < thresholds.get("containment_tol_m", 0.1) and \
            spread < thresholds.get("velocity_spread_tol_mps", 0.05):
        return "contained"
    return f"converging (cage {cont:.2g} m, spread {spread:.2g} m/s)"


class ProgressBar:
    """Callable progress(t_s, wall_s, swarm) drawing one line on ``stream``."""

    def __init__(self, duration_s: float, label: str = "", thresholds: dict | None = None,
                 stream=None, show_after_s: float = SHOW_AFTER_S):
        self.duration_s = float(duration_s)
        self.label = label
        self.thresholds = thresholds or {}
        self.stream = stream if stream is not None else sys.stderr
        self.show_after_s = show_after_s
        self._last_draw = -1e9
        self._drawn = False
        self._width = 0

    def __call__(self, t_s: float, wall_s: float, swarm: dict) -> None:
        if wall_s < self.show_after_s:
            return
        done = t_s >= self.duration_s - 1e-9
        if not done and wall_s - self._last_draw < REDRAW_S:
            return
        self._last_draw = wall_s
        self._draw(self.line(t_s, wall_s, swarm))

    def line(self, t_s: float, wall_s: float, swarm: dict) -> str:
        frac = min(1.0, t_s / self.duration_s) if self.duration_s > 0 else 1.0
        cols = shutil.get_terminal_size((100, 24)).columns
        rtf = t_s / wall_s if wall_s > 0 else float("inf")
        left = (self.duration_s - t_s) / rtf if rtf > 0 else float("inf")
        n = 20
        bar = "#" * int(round(frac * n)) + "." * (n - int(round(frac * n)))
        text = (f"{self.label} [{bar}] {t_s:6.1f}/{self.duration_s:g} s  {rtf:5.2f}x real time  "
                f"{left:4.0f} s left  now: {estimate_outcome(swarm, self.thresholds)}")
        return text[: max(20, cols - 1)]

    def _draw(self, text: str) -> None:
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)
        self._drawn = True

    def close(self) -> None:
        """Erase the bar (if it was drawn)."""
        if self._drawn:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._drawn = False


def make_progress(duration_s: float, label: str = "", thresholds: dict | None = None,
                  quiet: bool = False, stream=None) -> ProgressBar | None:
    """A ProgressBar when ``stream`` (default stderr) is a terminal and not quiet, else None."""
    stream = stream if stream is not None else sys.stderr
    if quiet:
        return None
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    return ProgressBar(duration_s, label, thresholds, stream) if tty else None

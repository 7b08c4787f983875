"""Loading numba's compiled code before a clock starts.

The compiled kernels (the laws' pair sums, :mod:`controllers._jit`; the FBL inverse, the JSBSim
plant's read-out and point-mass state, the run loop's per-sample checks) are
compiled on first use and cached on disk. In a fresh process loading them
costs ~0.9 s of CPU; on a cold cache (a fresh install, an edited kernel)
compiling them takes a few seconds. :func:`warm_up` pays that before a run's
clock starts, so that the run's real-time factor measures the run: the
in-process run calls it before the run loop, each UDP child while it gets
ready, and the UDP orchestrator before it starts the children (which then
load the code it compiled instead of 2N of them compiling it at once).

The same holds for Python's own bytecode. A Python started with
``PYTHONDONTWRITEBYTECODE=1`` (set by some CI and container images) reads
``__pycache__/*.pyc`` but never writes it, so each of a UDP run's 2N children
compiled the project's source again: ~0.9 s of CPU per process, most of it the
1.8 MB MAVLink dialect (:mod:`cosim.transport.dialect`), ~25 s per 13-UAV run
on 2 cores. :func:`compile_bytecode` writes it once before a fan-out (the UDP
orchestrator, a sweep), in the ``__pycache__`` directories where numba's cache
already lives; it does nothing where the files are current or the tree is
read-only.
"""
from __future__ import annotations

import compileall
import copy
from pathlib import Path

import numpy as np

__all__ = ["compile_bytecode", "warm_up"]


def warm_up(ctrl=None, init=None, dt_s: float = 0.02, rows=None, *, aircraft: bool = False,
            run_loop: bool = False) -> None:
    """Load (or compile) the kernels a process is about to use.

    Parameters
    ----------
    ctrl, init : a :class:`controllers.swarm.SwarmController` and the initial
        state it was built from; a copy of ``ctrl`` takes one step there
        (rows ``rows``), which loads every kernel of its law. The original is
        not touched.
    aircraft : load the aircraft plants' kernels (FBL, point-mass state).
    run_loop : load the run loop's per-sample checks.
    """
    if ctrl is not None:
        copy.deepcopy(ctrl).step(init.pos_m, init.vel_mps, dt_s, want_H=True, rows=rows)
    if aircraft:
        from cosim.plants.flight import warm_up as aircraft_warm_up

        aircraft_warm_up()
    if run_loop:
        from cosim.measure.metrics import sample_checks

        z = np.zeros((2, 2))
        e = np.zeros((2, 2), dtype=bool)
        sample_checks(z, e, e, e.copy(), 0, np.ones(2, dtype=bool), z, z)
        from cosim.loop.runloop import sample_numbers

        sample_numbers(z, z, z, 0, np.array([1], dtype=np.intp), np.ones(1))


#: the project's packages whose bytecode :func:`compile_bytecode` writes
_PACKAGES = ("cosim", "controllers")


def compile_bytecode() -> bool:
    """Write the bytecode of the project's packages where it is missing or stale.

    Returns whether every module has current bytecode afterwards (False, and nothing
    raised, where a directory is not writable: the processes then compile on import,
    as they would without this call).
    """
    root = Path(__file__).resolve().parents[2]
    ok = True
    for name in _PACKAGES:
        try:
            ok &= bool(compileall.compile_dir(root / name, quiet=2, workers=1))
        except OSError:
            ok = False
    return ok

"""The two error kinds of the project (set-up versus run time).

:class:`ScenarioError` is defined beside the registries (:mod:`controllers.table`), which
raise it too, so that a bad name and a bad key are one kind of error.
"""

import signal

from controllers.table import ScenarioError

__all__ = ["EXIT_INTERRUPTED", "RunAborted", "ScenarioError", "SimulationError",
           "interruption"]

#: exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT, for both signals)
EXIT_INTERRUPTED = 130


class SimulationError(RuntimeError):
    """A run that failed while running (numerical blow-up, a lost process)."""


class RunAborted(BaseException):
    """A signal while a run's recording or figures were written: they are abandoned.

    A BaseException, so that no ``except Exception`` on the way keeps going.
    """

    def __init__(self, signum: int):
        super().__init__(f"{signal.Signals(signum).name} received")
        self.signum = signum


def interruption(exc: BaseException) -> BaseException | None:
    """The KeyboardInterrupt or SystemExit that ``exc`` is or stands for, else None.

    A signal handler that raises during a call into compiled code (a numba dispatcher)
    can leave its exception set under a call that then returns a result, and Python
    raises ``SystemError("... returned a result with an exception set")`` from it
    instead: seen in a controller process stopped by SIGTERM in the middle of a step
    (``CPUDispatcher(<function pair_geometry>) returned a result with an exception
    set``). Such a SystemError is the interruption it wraps (its ``__cause__``).
    """
    for _ in range(8):   # a chain of such wrappings, not a cycle
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            return exc
        if not isinstance(exc, SystemError) or exc.__cause__ is None:
            return None
        exc = exc.__cause__
    return None

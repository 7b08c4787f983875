"""The two error kinds of the project (set-up versus run time)."""

import signal

__all__ = ["EXIT_INTERRUPTED", "RunAborted", "ScenarioError", "SimulationError"]

#: exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT, for both signals)
EXIT_INTERRUPTED = 130


class ScenarioError(ValueError):
    """A scenario or command line that cannot be run as given.

    The message names the offending key (or assumption and agents) and says
    what to change.
    """


class SimulationError(RuntimeError):
    """A run that failed while running (numerical blow-up, a lost process)."""


class RunAborted(BaseException):
    """A signal while a run's recording or figures were written: they are abandoned.

    A BaseException, so that no ``except Exception`` on the way keeps going.
    """

    def __init__(self, signum: int):
        super().__init__(f"{signal.Signals(signum).name} received")
        self.signum = signum

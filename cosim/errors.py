"""The two error kinds of the project (set-up versus run time)."""

__all__ = ["ScenarioError", "SimulationError"]


class ScenarioError(ValueError):
    """A scenario or command line that cannot be run as given.

    The message names the offending key (or assumption and agents) and says
    what to change.
    """


class SimulationError(RuntimeError):
    """A run that failed while running (numerical blow-up, a lost process)."""

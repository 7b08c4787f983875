"""Aircraft models and the flight computer's feedback-linearisation layer.

- :mod:`cosim.flight.params`: :class:`AircraftParams`, loaded from a strict TOML file.
- :mod:`cosim.flight.pointmass`: the point-mass model of [Me99] (Menon, Sweriduk,
  Sridhar, JGCD 1999), vectorised over N aircraft, with an RK4 step.
- :mod:`cosim.flight.fbl`: desired ENU accelerations to bank, lift and thrust, with
  honest saturation and per-aircraft saturation counters.
"""
from cosim.flight.fbl import (SATURATION_KINDS, AltitudeHold, FBLResult, FeedbackLinearisation,
                              invert)
from cosim.flight.params import G_MPS2, AircraftParams, load_params

__all__ = ["G_MPS2", "AircraftParams", "load_params", "SATURATION_KINDS", "AltitudeHold",
           "FBLResult", "FeedbackLinearisation", "invert"]

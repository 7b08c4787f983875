"""Aircraft models and the flight computer's feedback-linearisation layer.

- :mod:`cosim.flight.params`: :class:`AircraftParams`, loaded from a strict TOML file.
- :mod:`cosim.flight.pointmass`: the point-mass model of [Me99] (Menon, Sweriduk,
  Sridhar, JGCD 1999), vectorised over N aircraft, with an RK4 step.
- :mod:`cosim.flight.fbl`: desired ENU accelerations to bank, lift and thrust, with
  honest saturation and per-aircraft saturation counters.
- :mod:`cosim.flight.frames`: geodetic <-> local ENU, NED <-> ENU and heading conversions.

The JSBSim 6-DOF model (imported on demand, it needs the ``jsbsim`` package):

- :mod:`cosim.flight.jsbsim_props`: JSBSim's property names and units;
- :mod:`cosim.flight.trim`: the straight-and-level trim;
- :mod:`cosim.flight.jsbsim_uav`: one UAV (:class:`JsbsimUav`);
- :mod:`cosim.flight.swarm_io`: batched commands and read-out of N UAVs (:class:`SwarmIO`).
"""
from cosim.flight.fbl import (
    SATURATION_KINDS,
    AltitudeHold,
    FBLResult,
    FeedbackLinearisation,
    invert,
)
from cosim.flight.params import G_MPS2, AircraftParams, load_params

__all__ = ["G_MPS2", "SATURATION_KINDS", "AircraftParams", "AltitudeHold", "FBLResult",
           "FeedbackLinearisation", "invert", "load_params"]

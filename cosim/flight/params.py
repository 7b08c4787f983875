"""Aircraft parameters of the point-mass model, loaded from a strict TOML file.

The file is flat (no tables) and holds exactly the keys of
:class:`AircraftParams`, all in SI units. Loading rejects an unknown key, a
missing key, a value of the wrong type (a string, a boolean, an array...) or a
value out of range, with a :class:`cosim.errors.ScenarioError` (a
``ValueError``) that names the key.

Example (Aerosonde-class values of R. Beard, T. McLain, *Small Unmanned Aircraft:
Theory and Practice*, Princeton University Press 2012, as revised in the book's
supplement for the second edition and its simulation code (mavsim): mass, wing area,
span, C_D0, e, C_L0, C_L_alpha; ``cl_max`` ... ``airspeed_max_mps`` are this
project's choices)::

    mass_kg = 11.0
    wing_area_m2 = 0.55
    span_m = 2.8956
    cd0 = 0.043
    oswald_e = 0.9
    cl0 = 0.23
    cl_alpha_per_rad = 5.61
    cl_max = 1.4
    thrust_max_N = 40.0
    bank_max_rad = 1.0472
    load_factor_max = 2.5
    airspeed_min_mps = 20.0
    airspeed_max_mps = 40.0
    stall_speed_1g_mps = 15.2
    rho_kgpm3 = 1.213
"""
from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ScenarioError

__all__ = ["G_MPS2", "REPO_ROOT", "AircraftParams", "aircraft_root", "load_params"]

#: The repository this package runs from (holds aircraft/ in a checkout).
REPO_ROOT = Path(__file__).resolve().parents[2]

#: Standard gravity, m/s^2 (used by the point-mass model and the FBL layer).
G_MPS2 = 9.80665


@dataclass(frozen=True)
class AircraftParams:
    """Point-mass aircraft parameters (SI units throughout).

    Attributes
    ----------
    mass_kg : aircraft mass m, kg.
    wing_area_m2 : reference wing area S, m^2.
    span_m : wing span b, m.
    cd0 : zero-lift drag coefficient C_D0.
    oswald_e : Oswald efficiency factor e, in (0, 1].
    cl0 : lift coefficient at zero angle of attack C_L0.
    cl_alpha_per_rad : lift-curve slope C_L_alpha, 1/rad.
    cl_max : maximum lift coefficient C_L,max (sets the aerodynamic lift limit).
    thrust_max_N : maximum thrust, N (speed independent in this model).
    bank_max_rad : bank-angle limit |phi| <= bank_max_rad, rad, in (0, pi/2).
    load_factor_max : limit on n = L / (m g), >= 1.
    airspeed_min_mps : minimum airspeed the FBL guard protects, m/s.
    airspeed_max_mps : maximum airspeed of the envelope, m/s.
    stall_speed_1g_mps : 1-g stall speed, m/s (as given by the model's author;
        compare :attr:`stall_speed_1g_polar_mps`).
    rho_kgpm3 : air density, kg/m^3 (constant: no altitude dependence).
    """

    mass_kg: float
    wing_area_m2: float
    span_m: float
    cd0: float
    oswald_e: float
    cl0: float
    cl_alpha_per_rad: float
    cl_max: float
    thrust_max_N: float
    bank_max_rad: float
    load_factor_max: float
    airspeed_min_mps: float
    airspeed_max_mps: float
    stall_speed_1g_mps: float
    rho_kgpm3: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ScenarioError(
                    f"aircraft parameter '{f.name}' must be a number, got {type(v).__name__}"
                )
            if not math.isfinite(v):
                raise ScenarioError(f"aircraft parameter '{f.name}' must be finite, got {v}")
            object.__setattr__(self, f.name, float(v))
        positive = ("mass_kg", "wing_area_m2", "span_m", "cd0", "oswald_e", "cl_alpha_per_rad",
                    "cl_max", "thrust_max_N", "bank_max_rad", "airspeed_min_mps",
                    "stall_speed_1g_mps", "rho_kgpm3")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ScenarioError(f"aircraft parameter '{name}' must be > 0, got "
                                    f"{getattr(self, name)}")
        self._check_ranges()

    def _check_ranges(self) -> None:
        if self.oswald_e > 1.0:
            raise ScenarioError(f"aircraft parameter 'oswald_e' must be <= 1, got {self.oswald_e}")
        if self.bank_max_rad >= math.pi / 2:
            raise ScenarioError("aircraft parameter 'bank_max_rad' must be < pi/2 (no knife-edge "
                                f"or inverted flight), got {self.bank_max_rad}")
        if self.load_factor_max < 1.0:
            raise ScenarioError("aircraft parameter 'load_factor_max' must be >= 1 (level flight "
                                f"needs n = 1), got {self.load_factor_max}")
        if self.cl_max <= self.cl0:
            raise ScenarioError(f"aircraft parameter 'cl_max' ({self.cl_max}) must exceed "
                                f"'cl0' ({self.cl0})")
        if not self.stall_speed_1g_mps < self.airspeed_min_mps < self.airspeed_max_mps:
            raise ScenarioError(
                "aircraft parameter 'airspeed_min_mps' must lie between 'stall_speed_1g_mps' and "
                f"'airspeed_max_mps': got {self.stall_speed_1g_mps} < {self.airspeed_min_mps} < "
                f"{self.airspeed_max_mps} violated")

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<mapping>") -> AircraftParams:
        """Build from a flat mapping with exactly the dataclass keys.

        Raises
        ------
        cosim.errors.ScenarioError
            On an unknown, missing or wrongly typed key (the message names it and
            ``source``).
        """
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ScenarioError(f"{source}: unknown key '{unknown[0]}' (allowed keys: "
                                f"{', '.join(names)})")
        missing = [n for n in names if n not in data]
        if missing:
            raise ScenarioError(f"{source}: missing key '{missing[0]}'")
        for n in names:
            v = data[n]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ScenarioError(f"{source}: key '{n}' must be a number (SI), got "
                                    f"{type(v).__name__} {v!r}")
        try:
            return cls(**{n: data[n] for n in names})
        except ScenarioError as exc:
            raise ScenarioError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> AircraftParams:
        """Load ``path`` (flat TOML, keys as in the class docstring)."""
        path = Path(path)
        try:
            with path.open("rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
        except OSError as exc:
            raise ScenarioError(f"{path}: cannot read aircraft parameters: {exc}") from None
        return cls.from_mapping(data, source=str(path))

    # ------------------------------------------------------------------ derived
    @property
    def aspect_ratio(self) -> float:
        r"""Aspect ratio :math:`AR = b^2 / S`."""
        return self.span_m ** 2 / self.wing_area_m2

    @property
    def induced_drag_factor(self) -> float:
        r"""Induced-drag factor :math:`k = 1 / (\pi e AR)`.

        The polar is :math:`C_D = C_{D0} + k C_L^2`.
        """
        return 1.0 / (math.pi * self.oswald_e * self.aspect_ratio)

    @property
    def weight_N(self) -> float:
        """Weight m g, N."""
        return self.mass_kg * G_MPS2

    @property
    def stall_speed_1g_polar_mps(self) -> float:
        r"""1-g stall speed implied by the polar, :math:`\sqrt{2 m g / (\rho S C_{L,max})}`, m/s."""
        return math.sqrt(2.0 * self.weight_N / (self.rho_kgpm3 * self.wing_area_m2 * self.cl_max))

    def dynamic_pressure_Pa(self, airspeed_mps: np.ndarray | float) -> np.ndarray:
        r"""Dynamic pressure :math:`q = \tfrac12 \rho V^2`, Pa, same shape as ``airspeed_mps``."""
        v = np.asarray(airspeed_mps, dtype=float)
        return 0.5 * self.rho_kgpm3 * v * v

    def lift_coefficient(self, airspeed_mps, lift_N) -> np.ndarray:
        r"""Lift coefficient :math:`C_L = L / (q S)` (broadcast over the inputs)."""
        return np.asarray(lift_N, dtype=float) / (self.dynamic_pressure_Pa(airspeed_mps)
                                                  * self.wing_area_m2)

    def drag_N(self, airspeed_mps, lift_N) -> np.ndarray:
        r"""Drag from the parabolic polar, N.

        .. math::

            D = \tfrac12 \rho V^2 S \left(C_{D0} + k C_L^2\right), \qquad
            C_L = \frac{L}{\tfrac12 \rho V^2 S}

        Parameters
        ----------
        airspeed_mps : (N,) or scalar, airspeed V > 0, m/s.
        lift_N : (N,) or scalar, lift L, N.
        """
        qs = self.dynamic_pressure_Pa(airspeed_mps) * self.wing_area_m2
        cl = np.asarray(lift_N, dtype=float) / qs
        return qs * (self.cd0 + self.induced_drag_factor * cl * cl)

    def lift_max_N(self, airspeed_mps) -> np.ndarray:
        r"""Largest lift allowed at airspeed V, N.

        .. math:: L_{max}(V) = \min\left(n_{max}\, m g,\; C_{L,max}\, \tfrac12 \rho V^2 S\right)
        """
        aero = self.cl_max * self.dynamic_pressure_Pa(airspeed_mps) * self.wing_area_m2
        return np.minimum(self.load_factor_max * self.weight_N, aero)

    def alpha_rad(self, airspeed_mps, lift_N) -> np.ndarray:
        r"""Angle of attack for a lift, rad (linear lift curve).

        .. math:: \alpha = (C_L - C_{L0}) / C_{L\alpha}
        """
        return (self.lift_coefficient(airspeed_mps, lift_N) - self.cl0) / self.cl_alpha_per_rad


def load_params(path: str | Path) -> AircraftParams:
    """Load aircraft parameters from a TOML file (see :meth:`AircraftParams.from_toml`)."""
    return AircraftParams.from_toml(path)


def aircraft_root() -> Path:
    """The JSBSim root holding ``aircraft/``: ``$COSIM_AIRCRAFT_ROOT`` if set, else the
    repository this package runs from (an editable install, as in README), else the
    current directory (a checkout next to a non-editable install).

    Raises FileNotFoundError naming the places looked at when none holds ``aircraft/``.
    """
    env = os.environ.get("COSIM_AIRCRAFT_ROOT")
    tried = [Path(env)] if env else [REPO_ROOT, Path.cwd()]
    for root in tried:
        if (root / "aircraft").is_dir():
            return root
    raise FileNotFoundError(
        "no aircraft/ directory in " + " or ".join(str(r) for r in tried)
        + ": install the project editable (pip install -e .) or set COSIM_AIRCRAFT_ROOT "
          "to the directory that holds aircraft/")

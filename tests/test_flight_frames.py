"""The flight models' frame conversions (cosim.flight.frames) and the JSBSim modules' seams.

The flat-earth plane is checked against the exact WGS84 geodetic -> ECEF -> local ENU
rotation (an independent formula), the NED/ENU swap and the heading convention
against their definitions, and the JSBSim UAV's read-outs against JSBSim's own
properties in a known flight (north-east climb).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.flight.frames import (
    WGS84_A_M,
    WGS84_E2,
    LocalTangentPlane,
    chi_from_psi,
    ned_to_enu,
    wrap_pi,
)


def ecef_m(lat_rad: float, lon_rad: float, h_m: float) -> np.ndarray:
    """WGS84 geodetic to Earth-centred, Earth-fixed coordinates (exact)."""
    r_n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat_rad) ** 2)
    return np.array([(r_n + h_m) * math.cos(lat_rad) * math.cos(lon_rad),
                     (r_n + h_m) * math.cos(lat_rad) * math.sin(lon_rad),
                     (r_n * (1.0 - WGS84_E2) + h_m) * math.sin(lat_rad)])


def enu_exact_m(plane: LocalTangentPlane, lat_rad, lon_rad, h_m) -> np.ndarray:
    """ENU of a geodetic point in the tangent frame at the plane's origin (exact rotation)."""
    la, lo = plane.lat0_rad, plane.lon0_rad
    d = ecef_m(lat_rad, lon_rad, h_m) - ecef_m(la, lo, 0.0)
    rot = np.array([[-math.sin(lo), math.cos(lo), 0.0],
                    [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
                    [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)]])
    return rot @ d


@pytest.mark.parametrize("ref", [(45.5, 0.0), (0.0, 179.9), (-33.9, 18.4), (70.0, -150.0)])
def test_plane_is_the_tangent_frame_to_first_order(ref):
    """Near the origin the plane's (x, y) are the exact ENU coordinates up to the second-
    order terms of the Earth's curvature, (1 + |tan lat0|) d^2 / R at a distance d (the
    meridians converge): 13 mm at 200 m and 45.5 deg; a radius wrong by 1e-4 would
    be 20 mm off."""
    plane = LocalTangentPlane.at(*ref)
    for d_m in (1.0, 200.0):
        tol_m = (1.0 + abs(math.tan(plane.lat0_rad))) * d_m**2 / 6.3e6
        for dx, dy in ((d_m, 0.0), (0.0, d_m), (-0.6 * d_m, 0.8 * d_m)):
            lat, lon = plane.geodetic_from_enu(dx, dy)
            exact = enu_exact_m(plane, lat, lon, 0.0)
            assert plane.enu_from_geodetic(lat, lon, 0.0)[:2] == pytest.approx(
                [dx, dy], abs=1e-8)            # the inverse (to the rounding of lon, 3 nm)
            assert exact[:2] == pytest.approx([dx, dy], abs=tol_m), (d_m, dx, dy)


def test_plane_wraps_the_longitude_across_the_antimeridian():
    plane = LocalTangentPlane.at(0.0, 179.9999)
    lat, lon = plane.geodetic_from_enu(50.0, 0.0)
    assert lon > math.pi                         # past 180 deg east ...
    lon_wrapped = lon - 2.0 * math.pi            # ... as JSBSim reports it (west)
    assert plane.enu_from_geodetic(lat, lon_wrapped, 0.0)[0] == pytest.approx(50.0, abs=1e-6)


def test_ned_enu_swap_and_heading_convention():
    assert ned_to_enu(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(*ned_to_enu(1.5, -2.5, 0.25)) == (1.5, -2.5, 0.25)  # an involution
    # true heading (from north, clockwise) -> ENU course (from east, counter-clockwise)
    for psi_deg, chi_deg in ((0, 90), (90, 0), (180, -90), (270, -180), (45, 45), (-30, 120)):
        assert math.degrees(chi_from_psi(math.radians(psi_deg))) == pytest.approx(chi_deg)
    psi = np.linspace(-7.0, 7.0, 57)
    chi = chi_from_psi(psi)
    assert np.all((chi >= -math.pi) & (chi < math.pi))
    assert np.allclose(np.cos(chi), np.sin(psi)) and np.allclose(np.sin(chi), np.cos(psi))
    assert [chi_from_psi(float(p)) for p in psi] == chi.tolist()  # float and array alike
    assert wrap_pi(math.pi) == -math.pi and wrap_pi(-math.pi) == -math.pi


# ------------------------------------------------------------- the JSBSim modules
def test_old_import_paths_name_the_new_modules_objects():
    """What was imported from cosim.flight.jsbsim_uav still is, and is the one object."""
    pytest.importorskip("jsbsim")
    from cosim.flight import jsbsim_props, jsbsim_uav, params, swarm_io, trim

    assert jsbsim_uav.PROP is jsbsim_props.PROP
    assert jsbsim_uav.REPO_ROOT is params.REPO_ROOT
    assert jsbsim_uav.SwarmIO is swarm_io.SwarmIO
    assert jsbsim_uav.SwarmMotion is swarm_io.SwarmMotion
    assert jsbsim_uav.SwarmAttitude is swarm_io.SwarmAttitude
    assert jsbsim_uav.TrimResult is trim.TrimResult
    assert set(jsbsim_uav.__all__) >= {"JsbsimUav", "UavState", "SwarmMotion", "SwarmAttitude",
                                       "SwarmIO", "TrimResult", "PROP", "REPO_ROOT"}
    assert jsbsim_props.G0_MPS2 == params.G_MPS2


def test_jsbsim_read_out_in_a_north_east_climb():
    """Flying north-east and climbing: the ENU velocity, heading, pitch and position
    read-outs agree with JSBSim's own NED properties and with each other, and the one-UAV
    read-out equals the batched one exactly (one conversion)."""
    pytest.importorskip("jsbsim")
    from cosim.flight.jsbsim_props import FT_M, PROP
    from cosim.flight.jsbsim_uav import JsbsimUav

    u = JsbsimUav(rate_hz=100.0, pos_enu_m=(120.0, -80.0, 100.0), speed_mps=30.0,
                  chi_rad=math.pi / 4)
    p0 = u.pos_m
    assert p0 == pytest.approx([120.0, -80.0, 100.0], abs=1e-6)   # the IC, read back
    u.set_command(0.0, 1.15, 40.0)                                 # pull up, full-ish thrust
    vel = [u.vel_mps]
    for _ in range(300):
        u.step(1)
        vel.append(u.vel_mps)
    s = u.state()
    assert s.vel_mps[2] > 1.0 and s.pos_m[2] > 101.0               # climbing: z up
    assert s.pitch_rad > s.alpha_rad > 0.0                         # nose up, theta = gamma + alpha
    fdm = u.fdm
    assert s.vel_mps == pytest.approx([fdm[PROP.V_E] * FT_M, fdm[PROP.V_N] * FT_M,
                                       -fdm[PROP.V_D] * FT_M], rel=1e-12)
    assert s.vel_mps[0] == pytest.approx(s.vel_mps[1], rel=0.02)   # still north-east
    assert s.yaw_rad == pytest.approx(math.atan2(s.vel_mps[1], s.vel_mps[0]), abs=0.02)
    assert s.yaw_rad == pytest.approx(math.pi / 2 - fdm[PROP.PSI], abs=1e-12)
    # the position read-out moved as the velocity read-out says (3 s, ~95 m): the same axes
    vel = np.array(vel)
    flown = 0.5 * (vel[1:] + vel[:-1]).sum(axis=0) * u.dt_s
    assert s.pos_m - p0 == pytest.approx(flown, abs=0.02)
    # one conversion: the properties and the batched read-out are the same numbers
    assert s.pos_m.tolist() == u.pos_m.tolist()
    assert s.vel_mps.tolist() == u.vel_mps.tolist()
    assert s.yaw_rad == u.yaw_rad

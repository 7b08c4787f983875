"""JSBSim's vocabulary: the property names this project reads and writes, and their units.

JSBSim (1.3.x) keeps English units on most properties; the name says which
(``-ft``, ``-fps``, ``-lbs``, ``-slugs_ft3``). Everything past this module is
SI: multiply a JSBSim value by the factor below to get SI (``h_ft * FT_M``),
divide an SI value by it to write JSBSim (``alt_m / FT_M``). The factors are
exact definitions (international foot and pound, standard gravity).

The ``ap/*`` properties are the command interface of the aircraft's own inner
loops (``aircraft/<model>/Systems/autopilot.xml``); the ``fcs/*`` ones are its
flight-control system (actuators, motor lag).
"""
from __future__ import annotations

from cosim.flight.params import G_MPS2

__all__ = ["FT_M", "G0_MPS2", "LBF_N", "PROP", "RESET_WITHOUT_RUN_IC", "SLUGFT3_KGM3",
           "STATE_PROPS", "TURB_MILSPEC_DRYDEN"]

#: Feet to metres (international foot).
FT_M = 0.3048
#: Pounds-force to newtons.
LBF_N = 4.4482216152605
#: Standard gravity, m/s^2 (JSBSim's lbm -> lbf; the one of the point-mass model).
G0_MPS2 = G_MPS2
#: slug/ft^3 to kg/m^3.
SLUGFT3_KGM3 = 14.59390293720636 / FT_M**3

#: ``FGFDMExec::ResetToInitialConditions`` mode flag (FGFDMExec.h): reset every
#: model without running the initial conditions.
RESET_WITHOUT_RUN_IC = 0x2

#: JSBSim ``atmosphere/turb-type``: MIL-F-8785C / MIL-HDBK-1797 Dryden turbulence.
TURB_MILSPEC_DRYDEN = 3


class PROP:
    """Every JSBSim property name used by this package (one place)."""

    # autopilot command interface (aircraft/<model>/Systems/autopilot.xml)
    BANK_CMD = "ap/bank-cmd-rad"
    NZ_CMD = "ap/nz-cmd"
    THRUST_CMD = "ap/thrust-cmd-N"
    ELEV_TRIM = "ap/elevator-trim-rad"
    INT_RESET = "ap/integrator-reset"
    NZ_MEAS = "ap/nz-meas"
    MU = "ap/mu-rad"
    THRUST = "fcs/thrust-N"
    MOTOR_STATE = "fcs/motor-lag/initial-integrator-value"  # sets the lag's state
    ELEV_POS = "fcs/elevator-pos-rad"
    ELEV_CMD = "fcs/elevator-cmd-rad"
    AIL_CMD = "fcs/aileron-cmd-rad"
    RUD_CMD = "fcs/rudder-cmd-rad"
    THRUST_CMD_FCS = "fcs/thrust-cmd-N"  # autopilot output, motor input
    THRUST_CMD_SAT = "fcs/thrust-cmd-sat-N"
    AIL_POS = "fcs/left-aileron-pos-rad"
    RUD_POS = "fcs/rudder-pos-rad"
    # initial conditions
    IC_LAT = "ic/lat-geod-rad"
    IC_LON = "ic/long-gc-rad"
    IC_H = "ic/h-sl-ft"
    IC_TERRAIN = "ic/terrain-elevation-ft"
    IC_PHI = "ic/phi-rad"
    IC_THETA = "ic/theta-rad"
    IC_PSI = "ic/psi-true-rad"
    IC_VN = "ic/vn-fps"
    IC_VE = "ic/ve-fps"
    IC_VD = "ic/vd-fps"
    IC_WIND_MAG = "ic/vw-mag-fps"
    IC_WIND_DIR = "ic/vw-dir-deg"
    # state
    LAT = "position/lat-geod-rad"
    LON = "position/long-gc-rad"
    H = "position/h-sl-ft"
    V_N = "velocities/v-north-fps"
    V_E = "velocities/v-east-fps"
    V_D = "velocities/v-down-fps"
    VT = "velocities/vt-fps"
    P = "velocities/p-rad_sec"
    Q = "velocities/q-rad_sec"
    R = "velocities/r-rad_sec"
    PHI = "attitude/phi-rad"
    THETA = "attitude/theta-rad"
    PSI = "attitude/psi-rad"
    ALPHA = "aero/alpha-rad"
    BETA = "aero/beta-rad"
    FWX = "forces/fwx-aero-lbs"
    FWZ = "forces/fwz-aero-lbs"
    UDOT = "accelerations/udot-ft_sec2"
    VDOT = "accelerations/vdot-ft_sec2"
    WDOT = "accelerations/wdot-ft_sec2"
    PDOT = "accelerations/pdot-rad_sec2"
    QDOT = "accelerations/qdot-rad_sec2"
    RDOT = "accelerations/rdot-rad_sec2"
    RHO = "atmosphere/rho-slugs_ft3"
    MASS_W = "inertia/weight-lbs"
    SIM_TIME = "simulation/sim-time-sec"
    # wind and turbulence
    WIND_N = "atmosphere/wind-north-fps"
    WIND_E = "atmosphere/wind-east-fps"
    WIND_D = "atmosphere/wind-down-fps"
    TURB_TYPE = "atmosphere/turb-type"
    TURB_W20 = "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"
    TURB_SEV = "atmosphere/turbulence/milspec/severity"
    SEED_ATM = "atmosphere/randomseed"
    SEED_SIM = "simulation/randomseed"


#: The state properties a :class:`cosim.flight.jsbsim_uav.JsbsimUav` keeps a node of
#: (read per call without a name lookup).
STATE_PROPS = (
    PROP.SIM_TIME, PROP.LAT, PROP.LON, PROP.H, PROP.V_N, PROP.V_E, PROP.V_D, PROP.VT,
    PROP.PHI, PROP.THETA, PROP.PSI, PROP.ALPHA, PROP.BETA, PROP.FWX, PROP.FWZ,
    PROP.NZ_MEAS, PROP.MU, PROP.THRUST, PROP.RHO,
)

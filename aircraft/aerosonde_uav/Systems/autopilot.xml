<?xml version="1.0"?>
<!--
  Inner loops of the Aerosonde-class UAV (aircraft/aerosonde_uav), executed by
  JSBSim inside every physics step (before the actuator/motor channels of
  aerosonde_uav.xml).

  COMMAND INTERFACE (written by the outer layer, e.g. cosim/flight/jsbsim_uav.py)
    ap/bank-cmd-rad      commanded bank angle phi, rad (+ = right wing down);
                         limited to +-1.0472 rad (60 deg) here
    ap/nz-cmd            commanded load factor n = L / W (dimensionless), where
                         L is the non-gravitational force normal to the air
                         velocity in the plane of symmetry (aero lift plus
                         thrust sin(alpha)): the point-mass model's lift
    ap/thrust-cmd-N      commanded thrust, N (the motor model of the aircraft
                         file saturates it to 0..50 N and lags it, tau 0.25 s)
    ap/elevator-trim-rad elevator bias, rad, set by the trim (0 by default)
    ap/integrator-reset  1: integrators held at zero (used while trimming /
                         initialising), 0: normal operation

  OUTPUTS (read by the aircraft file)
    fcs/elevator-cmd-rad, fcs/aileron-cmd-rad, fcs/rudder-cmd-rad (rad),
    fcs/thrust-cmd-N (N)

  MONITORING
    ap/nz-meas (measured load factor), ap/nz-err, ap/bank-err-rad,
    ap/elevator-ff-rad, ap/cl-req

  Loops (gains tuned on the Beard & McLain Aerosonde model at 20-40 m/s):
    pitch: elevator = feed-forward(CL required for nz-cmd at the current qbar)
                      + trim bias + integral of (nz-meas - nz-cmd) (gain
                      scheduled ~1/qbar) + kq q  (pitch-rate damping)
    roll:  aileron  = PI(bank-cmd - phi) - kp p     (roll-rate damping)
    yaw:   rudder   = -PI(beta) + kr washout(r)     (coordination, yaw damper)
    thrust: passthrough of ap/thrust-cmd-N.
  Integrators are frozen while their surface is saturated in the direction of
  the error (anti-windup).

  Elevator feed-forward: from the steady linear moment and lift equations
      Cm0 + Cma a + Cmde de = 0,   CL = CL0 + CLa a + CLde de
  de = (Cma (CL - CL0) + Cm0 CLa) / (Cma CLde - Cmde CLa)
     = 0.135810 - 0.527164 CL   (Cm0 0.0135, Cma -2.74, Cmde -0.99,
                                 CL0 0.23, CLa 5.61, CLde 0.13)
-->
<system name="aerosonde_uav autopilot">

  <!-- Declared without a value attribute on purpose: JSBSim resets
       properties declared with value="..." to that value in every
       reset_to_initial_conditions(), which would wipe the commands. -->
  <property> ap/bank-cmd-rad </property>
  <property> ap/nz-cmd </property>
  <property> ap/thrust-cmd-N </property>
  <property> ap/elevator-trim-rad </property>
  <property> ap/integrator-reset </property>
  <!-- outputs, declared here because the anti-windup switches read them
       (previous-frame values) before the summers write them -->
  <property> fcs/elevator-cmd-rad </property>
  <property> fcs/aileron-cmd-rad </property>
  <property> fcs/rudder-cmd-rad </property>
  <property> fcs/thrust-cmd-N </property>

  <channel name="Pitch: load factor">

    <!-- n = (lift + T sin(alpha)) / W; forces/fwz-aero-lbs is the aero
         lift in lbf, reported positive (as forces/fwx-aero-lbs is the drag). -->
    <fcs_function name="ap/nz-meas">
      <function>
        <quotient>
          <sum>
            <property> forces/fwz-aero-lbs </property>
            <product>
              <property> fcs/thrust-N </property>
              <value> 0.224808943 </value>
              <sin> <property> aero/alpha-rad </property> </sin>
            </product>
          </sum>
          <property> inertia/weight-lbs </property>
        </quotient>
      </function>
    </fcs_function>

    <summer name="ap/nz-err">
      <input> ap/nz-meas </input>
      <input> -ap/nz-cmd </input>
    </summer>

    <!-- lift coefficient needed for nz-cmd at the current dynamic pressure -->
    <fcs_function name="ap/cl-req">
      <function>
        <quotient>
          <product>
            <property> ap/nz-cmd </property>
            <property> inertia/weight-lbs </property>
          </product>
          <product>
            <max> <property> aero/qbar-psf </property> <value> 1.0 </value> </max>
            <property> metrics/Sw-sqft </property>
          </product>
        </quotient>
      </function>
      <clipto> <min> -0.5 </min> <max> 1.5 </max> </clipto>
    </fcs_function>

    <fcs_function name="ap/elevator-ff-rad">
      <function>
        <difference>
          <value> 0.135810 </value>
          <product> <value> 0.527164 </value> <property> ap/cl-req </property> </product>
        </difference>
      </function>
    </fcs_function>

    <!-- integral gain (rad of elevator per g s), scheduled with 1/qbar:
         0.6 at qbar = 11.40 psf (30 m/s at 100 m) -->
    <fcs_function name="ap/nz-ki">
      <function>
        <quotient>
          <value> 6.84 </value>
          <max> <property> aero/qbar-psf </property> <value> 3.0 </value> </max>
        </quotient>
      </function>
      <clipto> <min> 0.0 </min> <max> 2.0 </max> </clipto>
    </fcs_function>

    <switch name="ap/nz-int-trigger">
      <default value="0"/>
      <test value="-1"> ap/integrator-reset gt 0.5 </test>
      <test logic="OR" value="1">
        <test logic="AND">
          fcs/elevator-cmd-rad le -0.5236
          ap/nz-err lt 0.0
        </test>
        <test logic="AND">
          fcs/elevator-cmd-rad ge 0.5236
          ap/nz-err gt 0.0
        </test>
      </test>
    </switch>

    <pid name="ap/nz-integral">
      <input> ap/nz-err </input>
      <kp> 0.0 </kp>
      <ki> ap/nz-ki </ki>
      <kd> 0.0 </kd>
      <trigger> ap/nz-int-trigger </trigger>
    </pid>

    <pure_gain name="ap/pitch-rate-damp">
      <input> velocities/q-rad_sec </input>
      <gain> 0.05 </gain>
    </pure_gain>

    <summer name="ap/elevator-sum">
      <input> ap/elevator-ff-rad </input>
      <input> ap/elevator-trim-rad </input>
      <input> ap/nz-integral </input>
      <input> ap/pitch-rate-damp </input>
      <output> fcs/elevator-cmd-rad </output>
    </summer>
  </channel>

  <channel name="Roll: bank angle">
    <pure_gain name="ap/bank-cmd-lim-rad">
      <input> ap/bank-cmd-rad </input>
      <gain> 1.0 </gain>
      <clipto> <min> -1.0472 </min> <max> 1.0472 </max> </clipto>
    </pure_gain>

    <summer name="ap/bank-err-rad">
      <input> ap/bank-cmd-lim-rad </input>
      <input> -attitude/phi-rad </input>
    </summer>

    <switch name="ap/roll-int-trigger">
      <default value="0"/>
      <test value="-1"> ap/integrator-reset gt 0.5 </test>
      <test logic="OR" value="1">
        <test logic="AND">
          fcs/aileron-cmd-rad le -0.5236
          ap/bank-err-rad lt 0.0
        </test>
        <test logic="AND">
          fcs/aileron-cmd-rad ge 0.5236
          ap/bank-err-rad gt 0.0
        </test>
      </test>
    </switch>

    <pid name="ap/roll-pi">
      <input> ap/bank-err-rad </input>
      <kp> 1.0 </kp>
      <ki> 0.5 </ki>
      <kd> 0.0 </kd>
      <trigger> ap/roll-int-trigger </trigger>
    </pid>

    <pure_gain name="ap/roll-rate-damp">
      <input> velocities/p-rad_sec </input>
      <gain> -0.03 </gain>
    </pure_gain>

    <summer name="ap/aileron-sum">
      <input> ap/roll-pi </input>
      <input> ap/roll-rate-damp </input>
      <output> fcs/aileron-cmd-rad </output>
    </summer>
  </channel>

  <channel name="Yaw: coordination">
    <switch name="ap/yaw-int-trigger">
      <default value="0"/>
      <test value="-1"> ap/integrator-reset gt 0.5 </test>
      <test logic="OR" value="1">
        <test logic="AND">
          fcs/rudder-cmd-rad le -0.5236
          aero/beta-rad gt 0.0
        </test>
        <test logic="AND">
          fcs/rudder-cmd-rad ge 0.5236
          aero/beta-rad lt 0.0
        </test>
      </test>
    </switch>

    <!-- rudder = -(kp beta + ki int beta): positive beta needs nose-right
         yaw, i.e. negative rudder (Cn_dr < 0) -->
    <pid name="ap/beta-pi">
      <input> -aero/beta-rad </input>
      <kp> 0.5 </kp>
      <ki> 0.3 </ki>
      <kd> 0.0 </kd>
      <trigger> ap/yaw-int-trigger </trigger>
    </pid>

    <washout_filter name="ap/yaw-rate-washout">
      <input> velocities/r-aero-rad_sec </input>
      <c1> 1.0 </c1>
    </washout_filter>

    <pure_gain name="ap/yaw-damp">
      <input> ap/yaw-rate-washout </input>
      <gain> 0.15 </gain>
    </pure_gain>

    <summer name="ap/rudder-sum">
      <input> ap/beta-pi </input>
      <input> ap/yaw-damp </input>
      <output> fcs/rudder-cmd-rad </output>
    </summer>
  </channel>

  <channel name="Thrust">
    <pure_gain name="ap/thrust-pass-N">
      <input> ap/thrust-cmd-N </input>
      <gain> 1.0 </gain>
      <output> fcs/thrust-cmd-N </output>
    </pure_gain>
  </channel>

</system>

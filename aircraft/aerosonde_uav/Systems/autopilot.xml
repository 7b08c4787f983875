<?xml version="1.0"?>
<!--
  Inner loops of the Aerosonde-class UAV (aircraft/aerosonde_uav), executed by
  JSBSim inside every physics step (before the actuator/motor channels of
  aerosonde_uav.xml).

  COMMAND INTERFACE (written by the outer layer, e.g. cosim/flight/jsbsim_uav.py)
    ap/bank-cmd-rad      commanded bank angle, rad (+ = right wing down): the
                         wind-axis bank mu of the lift vector about the air
                         velocity (ap/mu-rad), i.e. the point-mass model's
                         phi; limited to +-1.0472 rad (60 deg) here
    ap/nz-cmd            commanded load factor n = L / W (dimensionless), where
                         L is the non-gravitational force normal to the air
                         velocity in the plane of symmetry (aero lift plus
                         thrust sin(alpha)): the point-mass model's lift, and
                         W = m g0 (inertia/weight-lbs, g0 = 9.80665 m/s^2)
    ap/thrust-cmd-N      commanded thrust, N (the motor model of the aircraft
                         file saturates it to 0..50 N and lags it, tau 0.25 s)
    ap/elevator-trim-rad elevator bias, rad, set by the trim (0 by default)
    ap/integrator-reset  1: integrators held at zero (used while trimming /
                         initialising), 0: normal operation
    ap/bank-comp-disable 0 (default): the load-factor command is applied as
                         n_cmd cos(bank_cmd)/cos(mu) while the bank converges
                         (vertical lift held); 1: n_cmd as given

  OUTPUTS (read by the aircraft file)
    fcs/elevator-cmd-rad, fcs/aileron-cmd-rad, fcs/rudder-cmd-rad (rad),
    fcs/thrust-cmd-N (N)

  MONITORING
    ap/nz-meas (measured load factor), ap/nz-err, ap/mu-rad (bank), ap/bank-err-rad,
    ap/beta-eq-rad (side force expressed as a sideslip),
    ap/elevator-ff-rad, ap/cl-req

  Loops (gains tuned on the Beard & McLain Aerosonde model at 20-40 m/s,
  checked at physics rates 50-120 Hz by tests/test_aircraft_envelope.py):
    pitch: elevator = feed-forward(CL required for nz-cmd-eff at the current qbar)
                      + trim bias + integral of (nz-meas - nz-cmd) (gain
                      scheduled ~1/qbar) + kq (q - q_ref)  (pitch-rate
                      damping about the steady-manoeuvre pitch rate)
    roll:  aileron  = PI(bank-cmd - mu) - kp p      (roll-rate damping)
    yaw:   rudder   = -PI(beta_eq) + kr (r - r_turn) (coordination: zero side
                      force, see the yaw channel; turn-compensated yaw damper)
    thrust: passthrough of ap/thrust-cmd-N.
  Gains: nz integral 0.6 rad/(g s) at qbar 11.40 psf (30 m/s), scaled 1/qbar;
  kq 0.2 s; bank kp 1.0, ki 2.0 1/s, roll-rate -0.03 s; beta_eq kp 0.5,
  ki 1.0 1/s; yaw damper 0.5 s (rad of surface per rad, rad/s).
  Integrators are frozen while their surface is saturated in the direction of
  the error (anti-windup); the bank integrator also outside |error| < 0.1 rad.

  Elevator feed-forward: from the steady linear moment and lift equations
      Cm0 + Cma a + Cmde de = 0,   CL = CL0 + CLa a + CLde de
  de = (Cma (CL - CL0) + Cm0 CLa) / (Cma CLde - Cmde CLa)
     = 0.135817 - 0.527156 CL   (Cm0 0.0135, Cma -2.74, Cmde -0.99,
                                 CL0 0.23, CLa 5.61, CLde 0.13)
-->
<system name="aerosonde_uav autopilot">

  <!-- JSBSim resets every property declared here to its value attribute
       (0 without one) in reset_to_initial_conditions(): whoever resets the
       model writes the commands again afterwards (jsbsim_uav.py does). -->
  <property> ap/bank-cmd-rad </property>
  <property> ap/nz-cmd </property>
  <property> ap/thrust-cmd-N </property>
  <property> ap/elevator-trim-rad </property>
  <property> ap/integrator-reset </property>
  <property> ap/bank-comp-disable </property>
  <!-- outputs, declared here because the anti-windup switches read them
       (previous-frame values) before the summers write them -->
  <property> fcs/elevator-cmd-rad </property>
  <property> fcs/aileron-cmd-rad </property>
  <property> fcs/rudder-cmd-rad </property>
  <property> fcs/thrust-cmd-N </property>

  <channel name="Roll: bank angle">
    <pure_gain name="ap/bank-cmd-lim-rad">
      <input> ap/bank-cmd-rad </input>
      <gain> 1.0 </gain>
      <clipto> <min> -1.0472 </min> <max> 1.0472 </max> </clipto>
    </pure_gain>

    <!-- The bank angle of the point-mass model is the wind-axis bank mu
         (rotation of the lift vector about the air velocity), not the Euler
         roll phi: with alpha = 0.055 rad at 45 deg they differ by ~0.1 deg,
         enough to put 0.2 % of the weight into a vertical imbalance. With
         the body-to-NED direction cosines (third row -sin th,
         sin ph cos th, cos ph cos th) and the wind axes in body axes
         z_w = (-sin a, 0, cos a), y_w = (-cos a sin b, cos b, -sin a sin b):
           cos mu cos gamma = sin a sin th + cos a cos ph cos th
           sin mu cos gamma = cos a sin b sin th + cos b sin ph cos th
                              - sin a sin b cos ph cos th                -->
    <fcs_function name="ap/mu-rad">
      <function>
        <atan2>
          <sum>
            <product>
              <cos> <property> aero/alpha-rad </property> </cos>
              <sin> <property> aero/beta-rad </property> </sin>
              <sin> <property> attitude/theta-rad </property> </sin>
            </product>
            <product>
              <cos> <property> aero/beta-rad </property> </cos>
              <sin> <property> attitude/phi-rad </property> </sin>
              <cos> <property> attitude/theta-rad </property> </cos>
            </product>
            <product>
              <value> -1.0 </value>
              <sin> <property> aero/alpha-rad </property> </sin>
              <sin> <property> aero/beta-rad </property> </sin>
              <cos> <property> attitude/phi-rad </property> </cos>
              <cos> <property> attitude/theta-rad </property> </cos>
            </product>
          </sum>
          <sum>
            <product>
              <sin> <property> aero/alpha-rad </property> </sin>
              <sin> <property> attitude/theta-rad </property> </sin>
            </product>
            <product>
              <cos> <property> aero/alpha-rad </property> </cos>
              <cos> <property> attitude/phi-rad </property> </cos>
              <cos> <property> attitude/theta-rad </property> </cos>
            </product>
          </sum>
        </atan2>
      </function>
    </fcs_function>

    <fcs_function name="ap/bank-comp-raw">
      <function>
        <quotient>
          <cos> <property> ap/bank-cmd-lim-rad </property> </cos>
          <max> <cos> <property> ap/mu-rad </property> </cos> <value> 0.5 </value> </max>
        </quotient>
      </function>
    </fcs_function>

    <summer name="ap/bank-err-rad">
      <input> ap/bank-cmd-lim-rad </input>
      <input> -ap/mu-rad </input>
    </summer>

    <switch name="ap/roll-int-trigger">
      <default value="0"/>
      <test value="-1"> ap/integrator-reset gt 0.5 </test>
      <!-- integrate only near the set-point (|error| < 0.1 rad), so that a
           large bank step does not wind the integrator up -->
      <test logic="OR" value="1">
        ap/bank-err-rad gt 0.1
        ap/bank-err-rad lt -0.1
      </test>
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
      <ki> 2.0 </ki>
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

    <!-- Vertical-lift hold during bank transients: the command is applied
         as n_eff = n_cmd cos(mu_cmd) / cos(mu), so that the vertical
         component of the lift, n_cmd cos(mu_cmd) W (the point-mass model's
         m B), is produced at once while the bank converges; in steady state
         (mu = mu_cmd) n_eff = n_cmd. Disabled by ap/bank-comp-disable = 1.
         cos(mu) is floored at 0.5 (60 deg), n_eff clipped to -1..3. -->
    <switch name="ap/bank-comp-cos-ratio">
      <default value="ap/bank-comp-raw"/>
      <test value="1.0"> ap/bank-comp-disable gt 0.5 </test>
    </switch>

    <fcs_function name="ap/nz-cmd-eff">
      <function>
        <product>
          <property> ap/nz-cmd </property>
          <property> ap/bank-comp-cos-ratio </property>
        </product>
      </function>
      <clipto> <min> -1.0 </min> <max> 3.0 </max> </clipto>
    </fcs_function>

    <summer name="ap/nz-err">
      <input> ap/nz-meas </input>
      <input> -ap/nz-cmd-eff </input>
    </summer>

    <!-- lift coefficient needed for nz-cmd at the current dynamic pressure -->
    <fcs_function name="ap/cl-req">
      <function>
        <quotient>
          <product>
            <property> ap/nz-cmd-eff </property>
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
          <value> 0.135817 </value>
          <product> <value> 0.527156 </value> <property> ap/cl-req </property> </product>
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

    <!-- Pitch-rate damping about the steady-manoeuvre pitch rate
         q_ref = g0 (n_cmd_eff - cos(theta) cos(phi)) / V (the rate at which
         the flight path turns in the plane of symmetry; 0 in level flight,
         (g/V) sin(mu) tan(mu) in a level turn), so that the damper does not
         oppose a steady turn or pull-up. -->
    <fcs_function name="ap/pitch-rate-ref-rad_sec">
      <function>
        <quotient>
          <product>
            <value> 32.174 </value>
            <difference>
              <property> ap/nz-cmd-eff </property>
              <product>
                <cos> <property> attitude/theta-rad </property> </cos>
                <cos> <property> attitude/phi-rad </property> </cos>
              </product>
            </difference>
          </product>
          <max> <property> velocities/vt-fps </property> <value> 10.0 </value> </max>
        </quotient>
      </function>
    </fcs_function>

    <summer name="ap/pitch-rate-err-rad_sec">
      <input> velocities/q-rad_sec </input>
      <input> -ap/pitch-rate-ref-rad_sec </input>
    </summer>

    <pure_gain name="ap/pitch-rate-damp">
      <input> ap/pitch-rate-err-rad_sec </input>
      <gain> 0.2 </gain>
    </pure_gain>

    <summer name="ap/elevator-sum">
      <input> ap/elevator-ff-rad </input>
      <input> ap/elevator-trim-rad </input>
      <input> ap/nz-integral </input>
      <input> ap/pitch-rate-damp </input>
      <output> fcs/elevator-cmd-rad </output>
    </summer>
  </channel>

  <channel name="Yaw: coordination">
    <!-- Coordination = zero aerodynamic side force (ball centred), which is
         what the point-mass model assumes; with CY_da, CY_dr != 0 that is not
         the same as beta = 0. beta-eq is the sideslip that would produce the
         present side force through CY_beta alone:
         beta_eq = -Y / (0.98 qbar S) = beta - (0.075 da + 0.19 dr) / 0.98 -->
    <fcs_function name="ap/beta-eq-rad">
      <function>
        <quotient>
          <property> forces/fwy-aero-lbs </property>
          <product>
            <value> -0.98 </value>
            <max> <property> aero/qbar-psf </property> <value> 1.0 </value> </max>
            <property> metrics/Sw-sqft </property>
          </product>
        </quotient>
      </function>
    </fcs_function>

    <switch name="ap/yaw-int-trigger">
      <default value="0"/>
      <test value="-1"> ap/integrator-reset gt 0.5 </test>
      <test logic="OR" value="1">
        <test logic="AND">
          fcs/rudder-cmd-rad le -0.5236
          ap/beta-eq-rad gt 0.0
        </test>
        <test logic="AND">
          fcs/rudder-cmd-rad ge 0.5236
          ap/beta-eq-rad lt 0.0
        </test>
      </test>
    </switch>

    <!-- rudder = -(kp beta_eq + ki int beta_eq): positive sideslip needs
         nose-right yaw, i.e. negative rudder (Cn_dr < 0) -->
    <pid name="ap/beta-pi">
      <input> -ap/beta-eq-rad </input>
      <kp> 0.5 </kp>
      <ki> 1.0 </ki>
      <kd> 0.0 </kd>
      <trigger> ap/yaw-int-trigger </trigger>
    </pid>

    <!-- Turn-compensated yaw damper: damps r - r_turn, where
         r_turn = g0 sin(phi) cos(theta) / V is the body yaw rate of a
         coordinated level turn at the present bank (g0 = 32.174 ft/s^2), so
         that the damper does not oppose the turn entry. -->
    <fcs_function name="ap/yaw-rate-turn-rad_sec">
      <function>
        <quotient>
          <product>
            <value> 32.174 </value>
            <sin> <property> attitude/phi-rad </property> </sin>
            <cos> <property> attitude/theta-rad </property> </cos>
          </product>
          <max> <property> velocities/vt-fps </property> <value> 10.0 </value> </max>
        </quotient>
      </function>
    </fcs_function>

    <summer name="ap/yaw-rate-err-rad_sec">
      <input> velocities/r-aero-rad_sec </input>
      <input> -ap/yaw-rate-turn-rad_sec </input>
    </summer>

    <pure_gain name="ap/yaw-damp">
      <input> ap/yaw-rate-err-rad_sec </input>
      <gain> 0.5 </gain>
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

<?xml version="1.0"?>
<?xml-stylesheet type="text/xsl" href="http://jsbsim.sourceforge.net/JSBSim.xsl"?>
<fdm_config name="aerosonde_uav" version="2.0" release="ALPHA"
    xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> flocking-cosim project </author>
    <filecreationdate> 2025-01-01 </filecreationdate>
    <version> 0.1 </version>
    <description> Aerosonde-class small fixed-wing UAV (11 kg, 2.9 m span) </description>
    <reference refID="BeardMcLain"
               author="R. Beard, T. McLain"
               title="Small Unmanned Aircraft: Theory and Practice (Princeton University Press, 2012), 2nd-ed. supplement / mavsim parameters"/>
    <note>
      Source of every airframe number: R. Beard, T. McLain, "Small Unmanned
      Aircraft", 2nd-ed. supplement / mavsim parameters (Aerosonde):
        mass 11 kg; Jx 0.8244, Jy 1.135, Jz 1.759, Jxz 0.1204 kg m^2;
        S 0.55 m^2; b 2.8956 m; c 0.18994 m; e 0.9;
        CL0 0.23, CL_alpha 5.61, CL_q 7.95, CL_de 0.13; CD0 0.043;
        Cm0 0.0135, Cm_alpha -2.74, Cm_q -38.21, Cm_de -0.99;
        CY_beta -0.98, CY_da 0.075, CY_dr 0.19;
        Cl_beta -0.13, Cl_p -0.51, Cl_r 0.25, Cl_da 0.17, Cl_dr 0.0024;
        Cn_beta 0.073, Cn_p 0.069, Cn_r -0.095, Cn_da -0.011, Cn_dr -0.069;
        stall blending M 50, alpha0 0.47 rad.
      Unit conversions to JSBSim units (exact factors: 1 ft = 0.3048 m,
      1 lb = 0.45359237 kg, 1 slug ft^2 = 1.35581795 kg m^2):
        11 kg = 24.2508 lbs; 0.55 m^2 = 5.92015 ft^2; 2.8956 m = 9.5 ft;
        0.18994 m = 0.623163 ft; Jx 0.608046, Jy 0.837133, Jz 1.297372,
        Jxz 0.088802 slug ft^2.

      Deliberate departures from mavsim (project choices, not Beard's):
      * Drag is exactly the parabolic polar CD = CD0 + k CL^2 with
        k = 1/(pi e AR), AR = b^2/S = 15.2445, k = 0.0232003, and CL the
        total lift coefficient (incl. CL_q and CL_de terms). This is the
        polar assumed by the feedback-linearisation layer (params.toml).
        mavsim's CD_alpha, CD_q, CD_de terms are therefore not used, and
        there is no extra post-stall drag.
      * Thrust: no propeller model. A body-x external force (at the CG,
        no moment) equal to fcs/thrust-N, the output of a first-order lag
        (tau = 0.25 s, small electric motor) of the command, saturated to
        0..50 N. The command is ap/thrust-cmd-N (see Systems/autopilot.xml).
      * Control-surface limits +-30 deg (elevator, aileron, rudder), no
        servo dynamics. With Cm_alpha = -2.74 the elevator limit, not the
        aerodynamic stall (alpha ~ 0.45 rad), bounds the trimmable CL
        (about 1.25); params.toml cl_max is that measured value.
      Sign conventions are Beard's: positive elevator = trailing edge down
      (nose down), positive aileron = right-wing-down roll moment, positive
      rudder = nose-left yaw moment.
    </note>
  </fileheader>

  <metrics>
    <wingarea unit="FT2"> 5.92015 </wingarea>
    <wingspan unit="FT"> 9.5 </wingspan>
    <chord unit="FT"> 0.623163 </chord>
    <htailarea unit="FT2"> 0.0 </htailarea>
    <htailarm unit="FT"> 0.0 </htailarm>
    <vtailarea unit="FT2"> 0.0 </vtailarea>
    <vtailarm unit="FT"> 0.0 </vtailarm>
    <!-- Beard's coefficients are about the CG: aero reference point = CG. -->
    <location name="AERORP" unit="IN">
      <x> 0 </x> <y> 0 </y> <z> 0 </z>
    </location>
    <location name="EYEPOINT" unit="IN">
      <x> 0 </x> <y> 0 </y> <z> 0 </z>
    </location>
    <location name="VRP" unit="IN">
      <x> 0 </x> <y> 0 </y> <z> 0 </z>
    </location>
  </metrics>

  <!-- negated_crossproduct_inertia="true" (the default): ixz is the
       integral of x z dm, entered with the sign Beard uses (Jxz = +0.1204). -->
  <mass_balance negated_crossproduct_inertia="true">
    <ixx unit="SLUG*FT2"> 0.608046 </ixx>
    <iyy unit="SLUG*FT2"> 0.837133 </iyy>
    <izz unit="SLUG*FT2"> 1.297372 </izz>
    <ixy unit="SLUG*FT2"> 0.0 </ixy>
    <ixz unit="SLUG*FT2"> 0.088802 </ixz>
    <iyz unit="SLUG*FT2"> 0.0 </iyz>
    <emptywt unit="LBS"> 24.2508 </emptywt>
    <location name="CG" unit="IN">
      <x> 0 </x> <y> 0 </y> <z> 0 </z>
    </location>
  </mass_balance>

  <!-- Skid contacts only so that a run that reaches the ground does not fall
       through it; the model is meant to fly, not to take off or land. -->
  <ground_reactions>
    <contact type="BOGEY" name="NOSE">
      <location unit="IN"> <x> -12 </x> <y> 0 </y> <z> -8 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.05 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 300 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="IN"> <x> 4 </x> <y> -10 </y> <z> -8 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.05 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 300 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="IN"> <x> 4 </x> <y> 10 </y> <z> -8 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.05 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 300 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 30 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <!-- Thrust: body-axis force at the CG, magnitude fcs/thrust-N (newtons,
       computed in the flight_control section below) converted to lbf. -->
  <external_reactions>
    <property> fcs/thrust-N </property>
    <force name="thrust" frame="BODY">
      <function>
        <product>
          <property> fcs/thrust-N </property>
          <value> 0.224808943 </value> <!-- N -> lbf -->
        </product>
      </function>
      <location unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <propulsion/>

  <!-- Inner loops (bank, load factor, sideslip, thrust command). Systems are
       executed before the flight_control section below. -->
  <system file="autopilot"/>

  <!-- Actuators and motor: the physical part of the control chain. Inputs
       fcs/{elevator,aileron,rudder}-cmd-rad (rad, Beard's signs) and
       fcs/thrust-cmd-N (N) are written by Systems/autopilot.xml. -->
  <flight_control name="aerosonde_uav actuators">

    <channel name="Surfaces">
      <pure_gain name="Elevator actuator">
        <input> fcs/elevator-cmd-rad </input>
        <gain> 1.0 </gain>
        <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
        <output> fcs/elevator-pos-rad </output>
      </pure_gain>
      <pure_gain name="Aileron actuator">
        <input> fcs/aileron-cmd-rad </input>
        <gain> 1.0 </gain>
        <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
        <output> fcs/left-aileron-pos-rad </output>
      </pure_gain>
      <pure_gain name="Rudder actuator">
        <input> fcs/rudder-cmd-rad </input>
        <gain> 1.0 </gain>
        <clipto> <min> -0.5236 </min> <max> 0.5236 </max> </clipto>
        <output> fcs/rudder-pos-rad </output>
      </pure_gain>
    </channel>

    <channel name="Motor">
      <!-- saturation 0..thrust_max_N (50 N), then a first-order lag
           T' = (T_cmd - T) / tau, tau = 0.25 s, written as an integrator
           (pid, ki = 1/tau) so that its state can be set directly through
           fcs/motor-lag/initial-integrator-value (a lag_filter always
           restarts from 0 after a reset, which would spoil a trim). -->
      <pure_gain name="fcs/thrust-cmd-sat-N">
        <input> fcs/thrust-cmd-N </input>
        <gain> 1.0 </gain>
        <clipto> <min> 0.0 </min> <max> 50.0 </max> </clipto>
      </pure_gain>
      <summer name="fcs/thrust-lag-err-N">
        <input> fcs/thrust-cmd-sat-N </input>
        <input> -fcs/thrust-N </input>
      </summer>
      <pid name="Motor lag">
        <input> fcs/thrust-lag-err-N </input>
        <kp> 0.0 </kp>
        <ki> 4.0 </ki>
        <kd> 0.0 </kd>
        <output> fcs/thrust-N </output>
      </pid>
    </channel>
  </flight_control>

  <aerodynamics>

    <!-- Beard & McLain stall blending: sigma(alpha) in [0, 1], ~0 in the
         linear range, 1 beyond |alpha| = alpha0 = 0.47 rad, M = 50. -->
    <function name="aero/function/sigma-stall">
      <description> stall blending function sigma(alpha) </description>
      <quotient>
        <sum>
          <value> 1.0 </value>
          <exp> <product> <value> -50.0 </value>
            <difference> <property> aero/alpha-rad </property> <value> 0.47 </value> </difference>
          </product> </exp>
          <exp> <product> <value> 50.0 </value>
            <sum> <property> aero/alpha-rad </property> <value> 0.47 </value> </sum>
          </product> </exp>
        </sum>
        <product>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> -50.0 </value>
              <difference> <property> aero/alpha-rad </property> <value> 0.47 </value> </difference>
            </product> </exp>
          </sum>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> 50.0 </value>
              <sum> <property> aero/alpha-rad </property> <value> 0.47 </value> </sum>
            </product> </exp>
          </sum>
        </product>
      </quotient>
    </function>

    <!-- Total lift coefficient:
         CL = (1-sigma)(CL0 + CLa alpha) + sigma 2 sign(alpha) sin^2(alpha) cos(alpha)
              + CLq c/(2V) q + CLde de                                         -->
    <function name="aero/function/CL">
      <description> total lift coefficient </description>
      <sum>
        <product>
          <difference> <value> 1.0 </value> <property> aero/function/sigma-stall </property> </difference>
          <sum> <value> 0.23 </value>
            <product> <value> 5.61 </value> <property> aero/alpha-rad </property> </product>
          </sum>
        </product>
        <product>
          <value> 2.0 </value>
          <property> aero/function/sigma-stall </property>
          <sin> <property> aero/alpha-rad </property> </sin>
          <abs> <sin> <property> aero/alpha-rad </property> </sin> </abs>
          <cos> <property> aero/alpha-rad </property> </cos>
        </product>
        <product>
          <value> 7.95 </value>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
        </product>
        <product>
          <value> 0.13 </value>
          <property> fcs/elevator-pos-rad </property>
        </product>
      </sum>
    </function>

    <axis name="LIFT">
      <function name="aero/coefficient/CL">
        <description> lift = qbar S CL </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/function/CL </property>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/coefficient/CD">
        <description> drag = qbar S (CD0 + k CL^2), CD0 0.043, k = 1/(pi 0.9 AR) = 0.0232003 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <value> 0.043 </value>
            <product>
              <value> 0.0232003 </value>
              <property> aero/function/CL </property>
              <property> aero/function/CL </property>
            </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/coefficient/CY">
        <description> side force: CYb beta + CYda da + CYdr dr </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <product> <value> -0.98 </value> <property> aero/beta-rad </property> </product>
            <product> <value> 0.075 </value> <property> fcs/left-aileron-pos-rad </property> </product>
            <product> <value> 0.19 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/coefficient/Cl">
        <description> rolling moment </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <value> -0.13 </value> <property> aero/beta-rad </property> </product>
            <product> <value> -0.51 </value> <property> aero/bi2vel </property>
              <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> 0.25 </value> <property> aero/bi2vel </property>
              <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> 0.17 </value> <property> fcs/left-aileron-pos-rad </property> </product>
            <product> <value> 0.0024 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/coefficient/Cm">
        <description> pitching moment </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <sum>
            <value> 0.0135 </value>
            <product> <value> -2.74 </value> <property> aero/alpha-rad </property> </product>
            <product> <value> -38.21 </value> <property> aero/ci2vel </property>
              <property> velocities/q-aero-rad_sec </property> </product>
            <product> <value> -0.99 </value> <property> fcs/elevator-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/coefficient/Cn">
        <description> yawing moment </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <value> 0.073 </value> <property> aero/beta-rad </property> </product>
            <product> <value> 0.069 </value> <property> aero/bi2vel </property>
              <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> -0.095 </value> <property> aero/bi2vel </property>
              <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> -0.011 </value> <property> fcs/left-aileron-pos-rad </property> </product>
            <product> <value> -0.069 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>

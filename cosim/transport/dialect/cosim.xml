<?xml version="1.0"?>
<!--
  The co-simulation's MAVLink 2 dialect: common.xml plus one project message.

  Message id 61500 is not used by any dialect in pymavlink 2.4.50's all.xml
  (whose highest ids are storm32's 60000-60049); it is the project's own
  choice, not an allocation by the MAVLink project. Keep project ids in
  61500-61599.

  The Python module cosim.py next to this file is generated from it by
  generate.py (python -m cosim.transport.dialect.generate); do not edit the
  module by hand.
-->
<mavlink>
  <include>common.xml</include>
  <messages>
    <message id="61500" name="COSIM_STATE">
      <description>State of one simulated aircraft at one simulation step, lossless (float64) so that a lock-stepped co-simulation over UDP reproduces an in-process run bit for bit. Sent by the plant (component MAV_COMP_ID_AUTOPILOT1) of system uav_id + 1, or relayed unchanged. Position and velocity are in the local NED frame (x north, y east, z down) like LOCAL_POSITION_NED; attitude is the Z-Y-X Euler angles of the FRD body frame relative to NED, like ATTITUDE. LOCAL_POSITION_NED and ATTITUDE (float32) may be sent alongside for third-party viewers.</description>
      <field type="uint64_t" name="step">Simulation step index: integer count of control periods since the start of the run. Monotonic per uav_id; receivers drop stale (lower) and duplicate (equal) steps.</field>
      <field type="uint64_t" name="time_usec" units="us">Simulation time of this state since the start of the run (step times the control period); not wall-clock time.</field>
      <field type="uint8_t" name="uav_id">Project UAV index (0-based) this state belongs to; equals the sender's system id minus 1 when sent by the plant itself.</field>
      <field type="double" name="x" units="m">X position (north), local NED.</field>
      <field type="double" name="y" units="m">Y position (east), local NED.</field>
      <field type="double" name="z" units="m">Z position (down), local NED.</field>
      <field type="double" name="vx" units="m/s">X velocity (north), local NED.</field>
      <field type="double" name="vy" units="m/s">Y velocity (east), local NED.</field>
      <field type="double" name="vz" units="m/s">Z velocity (down), local NED.</field>
      <field type="double" name="roll" units="rad">Roll angle, FRD body relative to NED (positive right wing down).</field>
      <field type="double" name="pitch" units="rad">Pitch angle, FRD body relative to NED (positive nose up).</field>
      <field type="double" name="yaw" units="rad">Yaw angle, FRD body relative to NED (0 north, positive towards east); not wrapped.</field>
    </message>
  </messages>
</mavlink>

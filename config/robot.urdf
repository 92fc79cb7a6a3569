<?xml version="1.0"?>
<!--
  Vitreo's remote-centre-of-motion eye-surgery robot.

  The base frame is the RCM frame: origin at the scleral entry point, +z along the nominal
  insertion direction (docs/architecture.md, "Frames and units"). The chain psi -> phi -> roll
  -> insertion turns the instrument about the origin so that, with all origins at zero, its axis is
    d = (sin phi, sin psi cos phi, cos psi cos phi).
  Units are URDF's: metres, radians, seconds. For this robot the joint `effort` limit is its
  acceleration limit (rad/s^2 or m/s^2), which Vitreo reads as such.
-->
<robot name="vitreo_rcm">
  <link name="rcm_base"/>
  <link name="psi_link"/>
  <link name="phi_link"/>
  <link name="roll_link"/>
  <link name="instrument"/>
  <link name="tool_tip"/>
  <link name="oct_sensor"/>

  <joint name="psi" type="revolute">
    <parent link="rcm_base"/>
    <child link="psi_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.35" upper="1.35" velocity="1.5" effort="6.0"/>
  </joint>

  <joint name="phi" type="revolute">
    <parent link="psi_link"/>
    <child link="phi_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.35" upper="1.35" velocity="1.5" effort="6.0"/>
  </joint>

  <joint name="roll" type="revolute">
    <parent link="phi_link"/>
    <child link="roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" velocity="3.0" effort="20.0"/>
  </joint>

  <!-- Insertion depth from the entry point: 0 (tip at the RCM) to 24 mm. -->
  <joint name="insertion" type="prismatic">
    <parent link="roll_link"/>
    <child link="instrument"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.024" velocity="0.010" effort="0.050"/>
  </joint>

  <joint name="tool_tip_mount" type="fixed">
    <parent link="instrument"/>
    <child link="tool_tip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- The OCT fibre looks forward along the instrument axis from the tip. -->
  <joint name="oct_mount" type="fixed">
    <parent link="tool_tip"/>
    <child link="oct_sensor"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>

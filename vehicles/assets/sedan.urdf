<?xml version="1.0"?>
<!--
  ocirl mid-size sedan (the default vehicle): 4.7 m x 1.8 m, 1500 kg, front-wheel drive.
  REP 103 axes: x forward, y left, z up. The chassis link's origin is the centre of its
  collision box. Wheel joint origins are the wheel centres with the suspension at its
  rest length (unloaded); the car settles a few centimetres lower under gravity.
  Physics values URDF has no place for are in the sibling sedan.toml (see vehicles/README.md).
-->
<robot name="sedan">
  <link name="chassis">
    <inertial>
      <!-- centre of mass 0.15 m ahead of the box centre (front engine), 0.15 m below it -->
      <origin xyz="0.15 0 -0.15" rpy="0 0 0"/>
      <mass value="1500"/>
      <inertia ixx="560" ixy="0" ixz="0" iyy="2400" iyz="0" izz="2600"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="4.7 1.8 1.1"/></geometry>
    </collision>
  </link>

  <!-- Front wheels: chassis -(revolute z, steering)-> knuckle -(continuous y, drive)-> wheel -->
  <link name="knuckle_fl"/>
  <link name="knuckle_fr"/>
  <link name="wheel_fl">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.33" length="0.225"/></geometry></collision>
  </link>
  <link name="wheel_fr">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.33" length="0.225"/></geometry></collision>
  </link>
  <link name="wheel_rl">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.33" length="0.225"/></geometry></collision>
  </link>
  <link name="wheel_rr">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.33" length="0.225"/></geometry></collision>
  </link>

  <!-- Steering: +/-0.61 rad (35 deg) at the wheels, 1.2 rad/s steering rate. -->
  <joint name="steer_fl" type="revolute">
    <parent link="chassis"/><child link="knuckle_fl"/>
    <origin xyz="1.45 0.78 -0.42" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.61" upper="0.61" effort="1000" velocity="1.2"/>
  </joint>
  <joint name="steer_fr" type="revolute">
    <parent link="chassis"/><child link="knuckle_fr"/>
    <origin xyz="1.45 -0.78 -0.42" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.61" upper="0.61" effort="1000" velocity="1.2"/>
  </joint>
  <!-- Driven front wheels: effort = peak drive torque at each wheel, N m. -->
  <joint name="spin_fl" type="continuous">
    <parent link="knuckle_fl"/><child link="wheel_fl"/>
    <axis xyz="0 1 0"/>
    <limit effort="800" velocity="200"/>
  </joint>
  <joint name="spin_fr" type="continuous">
    <parent link="knuckle_fr"/><child link="wheel_fr"/>
    <axis xyz="0 1 0"/>
    <limit effort="800" velocity="200"/>
  </joint>
  <!-- Undriven rear wheels: effort 0. -->
  <joint name="spin_rl" type="continuous">
    <parent link="chassis"/><child link="wheel_rl"/>
    <origin xyz="-1.35 0.78 -0.42" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="200"/>
  </joint>
  <joint name="spin_rr" type="continuous">
    <parent link="chassis"/><child link="wheel_rr"/>
    <origin xyz="-1.35 -0.78 -0.42" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="200"/>
  </joint>
</robot>

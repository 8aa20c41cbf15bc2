<?xml version="1.0"?>
<!--
  ocirl large van: 6.0 m x 2.1 m, 3500 kg, rear-wheel drive, long wheelbase and a smaller
  steering limit (a wider turning circle), slower acceleration and longer braking than the sedan.
  REP 103 axes: x forward, y left, z up. The chassis link's origin is the centre of its
  collision box. Wheel joint origins are the wheel centres with the suspension at its
  rest length (unloaded). Physics values URDF has no place for are in the sibling van.toml.
-->
<robot name="van">
  <link name="chassis">
    <inertial>
      <origin xyz="-0.1 0 -0.25" rpy="0 0 0"/>
      <mass value="3500"/>
      <inertia ixx="2400" ixy="0" ixz="0" iyy="11500" iyz="0" izz="11800"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="6.0 2.1 2.2"/></geometry>
    </collision>
  </link>

  <link name="knuckle_fl"/>
  <link name="knuckle_fr"/>
  <link name="wheel_fl">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.36" length="0.235"/></geometry></collision>
  </link>
  <link name="wheel_fr">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.36" length="0.235"/></geometry></collision>
  </link>
  <link name="wheel_rl">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.36" length="0.235"/></geometry></collision>
  </link>
  <link name="wheel_rr">
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.36" length="0.235"/></geometry></collision>
  </link>

  <!-- Steering: +/-0.52 rad (30 deg), 0.9 rad/s. -->
  <joint name="steer_fl" type="revolute">
    <parent link="chassis"/><child link="knuckle_fl"/>
    <origin xyz="1.93 0.86 -0.95" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.52" upper="0.52" effort="2000" velocity="0.9"/>
  </joint>
  <joint name="steer_fr" type="revolute">
    <parent link="chassis"/><child link="knuckle_fr"/>
    <origin xyz="1.93 -0.86 -0.95" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.52" upper="0.52" effort="2000" velocity="0.9"/>
  </joint>
  <joint name="spin_fl" type="continuous">
    <parent link="knuckle_fl"/><child link="wheel_fl"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="150"/>
  </joint>
  <joint name="spin_fr" type="continuous">
    <parent link="knuckle_fr"/><child link="wheel_fr"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="150"/>
  </joint>
  <!-- Driven rear wheels: effort = peak drive torque at each wheel, N m. -->
  <joint name="spin_rl" type="continuous">
    <parent link="chassis"/><child link="wheel_rl"/>
    <origin xyz="-1.73 0.86 -0.95" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="1300" velocity="150"/>
  </joint>
  <joint name="spin_rr" type="continuous">
    <parent link="chassis"/><child link="wheel_rr"/>
    <origin xyz="-1.73 -0.86 -0.95" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="1300" velocity="150"/>
  </joint>
</robot>

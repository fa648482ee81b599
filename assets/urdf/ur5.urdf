<?xml version="1.0"?>
<!--
  UR5 (classic) for qpcastle: the one source of the robot's kinematics.

  Joint origins are the UR5's published kinematics (DH: d1 = 0.089159, a2 = -0.425,
  a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m), written in the ur_description
  convention, so that q = 0 is the DH zero configuration.  The DH base frame is `base`
  (base_link turned by pi about z); the DH flange frame is `tool0`.

  `tcp` is the tool centre point of qpcastle's parallel two-finger gripper: 0.150 m along the
  tool0 z axis (the approach axis), between the finger pads.  Its x axis is the closing
  direction of the fingers.

  Geometry is primitive (cylinders and boxes) and matters only for collision checks; the
  inertias are the UR5's published link masses with simple cylinder inertias.
  The <mujoco> block tells MuJoCo's URDF importer to keep the fixed frames as bodies.
-->
<robot name="ur5">
  <mujoco>
    <compiler angle="radian" fusestatic="false" discardvisual="true" balanceinertia="true"/>
  </mujoco>

  <link name="base_link">
    <inertial><origin xyz="0 0 0.025"/><mass value="4.0"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/></inertial>
    <collision><origin xyz="0 0 0.03"/><geometry><cylinder radius="0.075" length="0.06"/></geometry></collision>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.7"/>
      <inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.0102675" iyz="0" izz="0.00666"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><cylinder radius="0.06" length="0.15"/></geometry></collision>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.28"/><mass value="8.393"/>
      <inertia ixx="0.2269" ixy="0" ixz="0" iyy="0.2269" iyz="0" izz="0.0151"/></inertial>
    <collision><origin xyz="0 0 0.2125"/><geometry><cylinder radius="0.054" length="0.425"/></geometry></collision>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
  </joint>
  <link name="forearm_link">
    <inertial><origin xyz="0 0 0.196125"/><mass value="2.275"/>
      <inertia ixx="0.0312" ixy="0" ixz="0" iyy="0.0312" iyz="0" izz="0.0041"/></inertial>
    <collision><origin xyz="0 0 0.196125"/><geometry><cylinder radius="0.04" length="0.39225"/></geometry></collision>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0.093 0"/><mass value="1.219"/>
      <inertia ixx="0.00256" ixy="0" ixz="0" iyy="0.00256" iyz="0" izz="0.00219"/></inertial>
    <collision><origin xyz="0 0.093 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.045" length="0.11"/></geometry></collision>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0.09465"/><mass value="1.219"/>
      <inertia ixx="0.00256" ixy="0" ixz="0" iyy="0.00256" iyz="0" izz="0.00219"/></inertial>
    <collision><origin xyz="0 0 0.09465"/><geometry><cylinder radius="0.045" length="0.11"/></geometry></collision>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0.065 0"/><mass value="0.1879"/>
      <inertia ixx="0.000132" ixy="0" ixz="0" iyy="0.000132" iyz="0" izz="0.000192"/></inertial>
    <collision><origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.045"/></geometry></collision>
  </link>

  <joint name="tool0_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <!-- The flange.  Below it, the gripper's envelope (housing and open fingers) for collision checks. -->
  <link name="tool0">
    <inertial><origin xyz="0 0 0.06"/><mass value="0.6"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0008"/></inertial>
    <collision><origin xyz="0 0 0.045"/><geometry><box size="0.13 0.06 0.09"/></geometry></collision>
  </link>

  <joint name="tcp_joint" type="fixed">
    <parent link="tool0"/><child link="tcp"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
  <link name="tcp"/>

  <!-- DH base frame, for the closed-form kinematics: base_link turned by pi about z. -->
  <joint name="base_joint" type="fixed">
    <parent link="base_link"/><child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base"/>
</robot>

<?xml version="1.0"?>
<!--
  A 6-joint arm for coop_dynamics' spatial URDF example (config/urdf_two_arms.yaml):
  shoulder pan (yaw), shoulder lift and elbow (pitch), wrist roll, wrist pitch, flange roll.
  At zero angles the upper arm and forearm point along the base's +x, horizontal.

  Kinematics in URDF's convention: child frame = parent frame * <origin> * Rot(<axis>, q).
  The arm segments are modelled as solid aluminium-like cylinders and boxes; their inertias
  are given about the centre of mass in the <inertial> frame (rotated by its rpy where the
  cylinder's own axis is not the link's z). <limit effort velocity> are the motors' stall
  torque (N m) and no-load speed (rad/s) for the torque-speed envelope.
  The flange plate and tool0 hang from the last link by fixed joints (folded into it).
-->
<robot name="coop_arm6">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0375" ixy="0" ixz="0" iyy="0.0375" iyz="0" izz="0.015"/>
    </inertial>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="150" velocity="2.5"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0061" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.0072"/>
    </inertial>
  </link>

  <!-- Rx(+90 deg): the joint's z (its axis) is the shoulder's -y: a pitch axis -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.06" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="150" velocity="2.5"/>
  </joint>
  <link name="upper_arm_link">
    <!-- a 0.4 m cylinder of radius 0.04 along the link's x: the inertial frame's z turned onto x -->
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0549333333" ixy="0" ixz="0" iyy="0.0549333333" iyz="0" izz="0.0032"/>
    </inertial>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="3.0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.0262864583" ixy="0" ixz="0" iyy="0.0262864583" iyz="0" izz="0.00153125"/>
    </inertial>
  </link>

  <!-- Ry(+90 deg): the joint's z is the forearm's x: a roll axis along the forearm -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.35 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="28" velocity="3.5"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0006"/>
    </inertial>
  </link>

  <!-- Rx(-90 deg): the joint's z is wrist 1's y: a pitch axis across the roll axis -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.08" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.2" upper="2.2" effort="28" velocity="3.5"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.000333333" ixy="0" ixz="0" iyy="0.000333333" iyz="0" izz="0.000333333"/>
    </inertial>
  </link>

  <!-- Rx(+90 deg) after a 6 cm offset along -y: the flange rolls about the offset direction -->
  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 -0.06 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" velocity="4.0"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00013" ixy="0" ixz="0" iyy="0.00013" iyz="0" izz="0.00024"/>
    </inertial>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
  </joint>
  <link name="flange">
    <!-- a tool plate, slightly tilted in its mount -->
    <inertial>
      <origin xyz="0 0.004 0.005" rpy="0.3 0.2 0.1"/>
      <mass value="0.2"/>
      <inertia ixx="0.000108333" ixy="0" ixz="0" iyy="0.000108333" iyz="0" izz="0.000213333"/>
    </inertial>
  </link>

  <joint name="tool0_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>

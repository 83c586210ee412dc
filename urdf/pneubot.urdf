<?xml version="1.0"?>
<!--
  pneubot: a three-joint pneumatic upper-limb therapy robot (after Richardson et al., 2005).
  This file is the one source of link lengths, masses and joint limits: the robot model
  (pneubot_description), the simulator and the controllers all read it.

  Frames (REP 103): base_link x forward, y left, z up.
  joint1: base rotation about z. joint2 (shoulder) and joint3 (elbow) rotate about -y of
  their parent, so a positive angle raises the distal link; both move the end-point in
  the vertical plane through the base x axis (when joint1 = 0).
  Angles: joint2 = 0 puts link2 horizontal and forward; joint3 is the angle of link3
  relative to link2 (elbow-up postures have joint3 < 0).
  `task` is the paper's 2-D frame, fixed to link1 at the joint2 axis: task x = up
  (base z), task y = horizontal reach (base x when joint1 = 0), task z = left.
  Dimensions are chosen in README.md ("The robot model"): the end-point spans a seated
  adult's reach, 0.3 m to 0.7 m from the shoulder.
-->
<robot name="pneubot">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.05"/>
      <mass value="20.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" effort="40.0" velocity="2.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Column from the base rotation to the shoulder; it carries the joint2 cylinder. -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="4.0"/>
      <inertia ixx="0.04" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.02"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.5" upper="1.5" effort="40.0" velocity="3.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Upper arm, 0.40 m: aluminium tube with the elbow cylinder's mount. -->
  <link name="link2">
    <inertial>
      <origin xyz="0.20 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0215" iyz="0" izz="0.0215"/>
    </inertial>
  </link>

  <!-- Counterbalance of joint2, behind the shoulder axis. -->
  <joint name="link2_counterweight_joint" type="fixed">
    <parent link="link2"/>
    <child link="link2_counterweight"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link2_counterweight">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="-0.9" effort="30.0" velocity="4.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Forearm, 0.40 m, to the handle and force sensor. -->
  <link name="link3">
    <inertial>
      <origin xyz="0.20 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0162" iyz="0" izz="0.0162"/>
    </inertial>
  </link>

  <!-- Counterbalance of joint3, behind the elbow axis: it leaves part of the load. -->
  <joint name="link3_counterweight_joint" type="fixed">
    <parent link="link3"/>
    <child link="link3_counterweight"/>
    <origin xyz="-0.12 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link3_counterweight">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>

  <!-- Three-axis force sensor and handle at the end-point. -->
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="link3"/>
    <child link="ft_sensor"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ft_sensor">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
  </link>

  <!-- The paper's task frame: x up, y horizontal reach, origin on the joint2 axis. -->
  <joint name="task_joint" type="fixed">
    <parent link="link1"/>
    <child link="task"/>
    <origin xyz="0 0 0.35" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
  </joint>
  <link name="task"/>
</robot>

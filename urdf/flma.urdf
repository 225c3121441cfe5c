<?xml version="1.0"?>
<!--
  Four-link manipulator arm (FLMA) of "Robust Multi-Performances Control for
  Four-Link Manipulator Arm", Section 2, with the parameters of config/flma.yaml:
  l_i = 1 m, r_i = 0.25 m, m_i = 1 kg, I_i = 1 kg m^2 (isotropic), g = 9.8.
  joint1 turns about the vertical z axis; joint2..joint4 pitch about -y of the
  turned frame, so that a positive angle raises the arm (theta_2 is the
  elevation of link 2 above the horizontal, eq. 26).
  Keep in step with config/flma.yaml: test/test_model.py checks that the two agree.
  The paper sets no torque or position limit. Effort: 50000 N m per joint, above the
  largest torque any of the paper's scenarios asks (Fig. 2, eps = 0.01: 30153 N m in
  continuous time, 5986 N m sampled at 1 kHz; docs/results/results.json), so that it never
  acts in them, and finite, so that a loop gone wrong applies at most that; the plant and
  the controller cap torques at <limit effort> unless effort_limit says otherwise
  (docs/arms.md). Position and velocity: placeholders that URDF requires, wide enough
  never to act (no engine enforces the velocity; MuJoCo the positions with joint_limits).
-->
<robot name="flma">
  <material name="aluminium"><color rgba="0.75 0.77 0.80 1.0"/></material>
  <material name="joint_grey"><color rgba="0.25 0.25 0.28 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.025"/>
      <geometry><cylinder radius="0.2" length="0.05"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="50000" velocity="100"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.25"/>
      <mass value="1.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.5"/>
      <geometry><cylinder radius="0.04" length="1.0"/></geometry>
      <material name="aluminium"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 1.0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1000" upper="1000" effort="50000" velocity="100"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="1.0"/></geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1000" upper="1000" effort="50000" velocity="100"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.09"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1000" upper="1000" effort="50000" velocity="100"/>
  </joint>

  <link name="link4">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="1.0"/></geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
      <material name="joint_grey"/>
    </visual>
  </link>

  <link name="tool0"/>
  <joint name="tool0_joint" type="fixed">
    <parent link="link4"/>
    <child link="tool0"/>
    <origin xyz="1.0 0 0"/>
  </joint>
</robot>

<?xml version="1.0"?>
<!--
  arm7: a 7-joint arm with a two-finger gripper, the package's second arm (not the
  paper's FLMA), for tests and reports on an arm the closed form does not describe.

  joint1       continuous  turntable yaw about z
  joint2       prismatic   vertical lift along z, 0 .. 0.4 m
  joint3       revolute    shoulder pitch (about -y: a positive angle raises the arm)
  joint4       revolute    elbow pitch (about -y)
  joint5       revolute    wrist roll about the forearm (x)
  joint6       revolute    wrist pitch (about -y)
  joint7       continuous  flange roll about x
  finger_left_joint, finger_right_joint: prismatic fingers opening along +-y of the
  hand, 0 .. 0.04 m. Meant to be locked (not controlled): pass the 7 arm joints as
  joint_names.

  Every link is a solid of uniform density; its inertia about the centre of mass is
  the textbook one: a cylinder of radius r and length L along its axis a has
  I_aa = m r^2 / 2 and I_perp = m (3 r^2 + L^2) / 12; a box of sides a, b, c has
  I_xx = m (b^2 + c^2) / 12 and so on. Masses and lengths are those of a small
  industrial arm (13.6 kg in motion, 1.14 m from the shoulder to tool0).
  <dynamics> gives joint damping [N m s/rad or N s/m] and friction [N m or N]: the MuJoCo
  plant uses them by default; the controller's model has neither.
-->
<robot name="arm7">
  <material name="grey"><color rgba="0.35 0.36 0.40 1.0"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.15 1.0"/></material>
  <material name="silver"><color rgba="0.75 0.77 0.80 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.025"/>
      <geometry><cylinder radius="0.15" length="0.05"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="200" velocity="2.0"/>
    <dynamics damping="0.5" friction="0.3"/>
  </joint>

  <!-- turntable: cylinder r = 0.12, L = 0.1 along z, 4 kg -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.05"/>
      <mass value="4.0"/>
      <inertia ixx="0.017733333333333334" ixy="0" ixz="0" iyy="0.017733333333333334" iyz="0"
               izz="0.0288"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.12" length="0.1"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="joint2" type="prismatic">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.4" effort="400" velocity="0.5"/>
    <dynamics damping="20.0" friction="5.0"/>
  </joint>

  <!-- lift carriage: box 0.14 x 0.14 x 0.3, 3 kg -->
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="3.0"/>
      <inertia ixx="0.0274" ixy="0" ixz="0" iyy="0.0274" iyz="0" izz="0.0098"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15"/>
      <geometry><box size="0.14 0.14 0.3"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="150" velocity="2.0"/>
    <dynamics damping="0.5" friction="0.3"/>
  </joint>

  <!-- upper arm: cylinder r = 0.04, L = 0.45 along x, 2.5 kg -->
  <link name="link3">
    <inertial>
      <origin xyz="0.225 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0431875" iyz="0" izz="0.0431875"/>
    </inertial>
    <visual>
      <origin xyz="0.225 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.45"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.45 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="80" velocity="2.5"/>
    <dynamics damping="0.3" friction="0.2"/>
  </joint>

  <!-- forearm: cylinder r = 0.035, L = 0.4 along x, 1.8 kg -->
  <link name="link4">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.0011025" ixy="0" ixz="0" iyy="0.02455125" iyz="0" izz="0.02455125"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.4"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.9" upper="2.9" effort="30" velocity="3.0"/>
    <dynamics damping="0.05" friction="0.05"/>
  </joint>

  <!-- wrist 1: cylinder r = 0.035, L = 0.08 along x, 0.8 kg -->
  <link name="link5">
    <inertial>
      <origin xyz="0.04 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00049" ixy="0" ixz="0" iyy="0.0006716666666666667" iyz="0"
               izz="0.0006716666666666667"/>
    </inertial>
    <visual>
      <origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0" upper="2.0" effort="20" velocity="3.0"/>
    <dynamics damping="0.05" friction="0.05"/>
  </joint>

  <!-- wrist 2: cylinder r = 0.03, L = 0.08 along x, 0.6 kg -->
  <link name="link6">
    <inertial>
      <origin xyz="0.04 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00027" ixy="0" ixz="0" iyy="0.000455" iyz="0" izz="0.000455"/>
    </inertial>
    <visual>
      <origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.08"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="joint7" type="continuous">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="4.0"/>
    <dynamics damping="0.05" friction="0.05"/>
  </joint>

  <!-- flange: disc r = 0.04, L = 0.02 along x, 0.3 kg -->
  <link name="link7">
    <inertial>
      <origin xyz="0.01 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00024" ixy="0" ixz="0" iyy="0.00013" iyz="0" izz="0.00013"/>
    </inertial>
    <visual>
      <origin xyz="0.01 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="silver"/>
    </visual>
  </link>

  <joint name="hand_joint" type="fixed">
    <parent link="link7"/>
    <child link="hand"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
  </joint>

  <!-- hand: box 0.06 x 0.12 x 0.04, 0.5 kg -->
  <link name="hand">
    <inertial>
      <origin xyz="0.03 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0006666666666666666" ixy="0" ixz="0" iyy="0.00021666666666666666" iyz="0"
               izz="0.00075"/>
    </inertial>
    <visual>
      <origin xyz="0.03 0 0"/>
      <geometry><box size="0.06 0.12 0.04"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="finger_left_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_left"/>
    <origin xyz="0.06 0.005 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.1"/>
    <dynamics damping="1.0" friction="0.5"/>
  </joint>

  <!-- fingers: box 0.05 x 0.01 x 0.02, 0.05 kg each -->
  <link name="finger_left">
    <inertial>
      <origin xyz="0.025 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="2.0833333333333334e-06" ixy="0" ixz="0" iyy="1.2083333333333333e-05" iyz="0"
               izz="1.0833333333333334e-05"/>
    </inertial>
    <visual>
      <origin xyz="0.025 0 0"/>
      <geometry><box size="0.05 0.01 0.02"/></geometry>
      <material name="silver"/>
    </visual>
  </link>

  <joint name="finger_right_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_right"/>
    <origin xyz="0.06 -0.005 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.1"/>
    <dynamics damping="1.0" friction="0.5"/>
  </joint>

  <link name="finger_right">
    <inertial>
      <origin xyz="0.025 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="2.0833333333333334e-06" ixy="0" ixz="0" iyy="1.2083333333333333e-05" iyz="0"
               izz="1.0833333333333334e-05"/>
    </inertial>
    <visual>
      <origin xyz="0.025 0 0"/>
      <geometry><box size="0.05 0.01 0.02"/></geometry>
      <material name="silver"/>
    </visual>
  </link>

  <link name="tool0"/>
  <joint name="tool0_joint" type="fixed">
    <parent link="hand"/>
    <child link="tool0"/>
    <origin xyz="0.11 0 0"/>
  </joint>
</robot>

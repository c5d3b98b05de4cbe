<?xml version="1.0" encoding="utf-8"?>
<!--
  Franka Emika Panda with Franka Hand, written for actfovea-replay.

  Kinematics follow Franka's published modified (Craig) Denavit-Hartenberg table:

      joint   a [m]     d [m]   alpha [rad]
      1       0         0.333    0
      2       0         0       -pi/2
      3       0         0.316    pi/2
      4       0.0825    0        pi/2
      5      -0.0825    0.384   -pi/2
      6       0         0        pi/2
      7       0.088     0        pi/2
      flange  0         0.107    0

  Each row becomes a joint origin xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0)
  with the joint rotating about its own z axis. The hand is rotated -pi/4 about the flange z
  axis (as in franka_description); `tcp` is the pinch centre, 0.1034 m along the hand z axis.
  Joint limits are those of Franka's Panda datasheet. Geometry is primitive only (one visual
  names a mesh that is not shipped, to exercise loaders that must not resolve meshes); masses
  and inertias are rounded from published identification results and are only roughly right.
-->
<robot name="panda">
  <material name="panda_white">
    <color rgba="0.95 0.95 0.95 1"/>
  </material>
  <material name="panda_grey">
    <color rgba="0.25 0.25 0.25 1"/>
  </material>

  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.0256 0 0.0573" rpy="0 0 0"/>
      <mass value="2.92"/>
      <inertia ixx="0.0078" ixy="0" ixz="0" iyy="0.0110" iyz="0" izz="0.0112"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://franka_description/meshes/visual/link0.dae"/>
      </geometry>
    </visual>
    <visual>
      <origin xyz="-0.04 0 0.07" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.09" length="0.14"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="-0.04 0 0.07" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.09" length="0.14"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link1">
    <inertial>
      <origin xyz="0 -0.0325 -0.0676" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.0180" ixy="0" ixz="0" iyy="0.0180" iyz="0" izz="0.0044"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.095" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.19"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.095" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.19"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link2">
    <inertial>
      <origin xyz="0 -0.0686 0.0322" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.0182" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0164"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.16"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.16"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link3">
    <inertial>
      <origin xyz="0.0470 0.0316 -0.0317" rpy="0 0 0"/>
      <mass value="2.38"/>
      <inertia ixx="0.0099" ixy="0" ixz="0" iyy="0.0092" iyz="0" izz="0.0061"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.12"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.12"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.0360 0.0337 0.0316" rpy="0 0 0"/>
      <mass value="2.38"/>
      <inertia ixx="0.0092" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.0099"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.12"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.12"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link5">
    <inertial>
      <origin xyz="0 0.0610 -0.1042" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.0289" ixy="0" ixz="0" iyy="0.0265" iyz="0" izz="0.0044"/>
    </inertial>
    <visual>
      <origin xyz="0 0.04 -0.13" rpy="0 0 0"/>
      <geometry>
        <box size="0.1 0.12 0.26"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 0.04 -0.13" rpy="0 0 0"/>
      <geometry>
        <box size="0.1 0.12 0.26"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link6">
    <inertial>
      <origin xyz="0.0511 0.0091 0.0106" rpy="0 0 0"/>
      <mass value="1.55"/>
      <inertia ixx="0.0020" ixy="0" ixz="0" iyy="0.0042" iyz="0" izz="0.0050"/>
    </inertial>
    <visual>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.055" length="0.1"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.055" length="0.1"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link7">
    <inertial>
      <origin xyz="0.0110 0.0108 0.0650" rpy="0 0 0"/>
      <mass value="0.54"/>
      <inertia ixx="0.0010" ixy="0" ixz="0" iyy="0.0010" iyz="0" izz="0.0008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.05" length="0.1"/>
      </geometry>
      <material name="panda_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.05" length="0.1"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_link8">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>

  <link name="panda_hand">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.73"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0024"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry>
        <box size="0.04 0.2 0.06"/>
      </geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry>
        <box size="0.04 0.2 0.06"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_leftfinger">
    <inertial>
      <origin xyz="0 0.01 0.02" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1.0e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0.01 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.02 0.054"/>
      </geometry>
      <material name="panda_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.01 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.02 0.054"/>
      </geometry>
    </collision>
  </link>

  <link name="panda_rightfinger">
    <inertial>
      <origin xyz="0 -0.01 0.02" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1.0e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.01 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.02 0.054"/>
      </geometry>
      <material name="panda_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.01 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.02 0.054"/>
      </geometry>
    </collision>
  </link>

  <link name="tcp">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/>
    </inertial>
  </link>

  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.1750"/>
  </joint>

  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>

  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.1750"/>
  </joint>

  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>

  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.6100"/>
  </joint>

  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>

  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>

  <joint name="panda_hand_joint" type="fixed">
    <parent link="panda_link8"/>
    <child link="panda_hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
  </joint>

  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="70" velocity="0.05"/>
  </joint>

  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="70" velocity="0.05"/>
    <mimic joint="panda_finger_joint1" multiplier="1" offset="0"/>
  </joint>

  <joint name="panda_tcp_joint" type="fixed">
    <parent link="panda_hand"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
</robot>

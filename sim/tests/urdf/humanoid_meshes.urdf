<?xml version="1.0"?>
<!-- The shipped motion_humanoid with every collision shape turned into a
     mesh that is not available (49 meshes), for motion-sim's loader tests. -->
<robot name="motion_humanoid_meshes">
  <link name="pelvis">
    <inertial><origin xyz="0 0 0"/><mass value="8"/><inertia ixx="0.075" ixy="0" ixz="0" iyy="0.0416667" iyz="0" izz="0.0866667"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><box size="0.2 0.3 0.15"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/pelvis.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/pelvis_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_hip_yaw" type="revolute">
    <parent link="pelvis"/><child link="l_hip_yaw_link"/>
    <origin xyz="0 0.1 -0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" effort="150" velocity="10.0"/>
  </joint>
  <link name="l_hip_yaw_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_hip_yaw_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_hip_yaw_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_hip_roll" type="revolute">
    <parent link="l_hip_yaw_link"/><child link="l_hip_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="0.8" effort="150" velocity="10.0"/>
  </joint>
  <link name="l_hip_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_hip_roll_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_hip_roll_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_hip_pitch" type="revolute">
    <parent link="l_hip_roll_link"/><child link="l_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.5" effort="200" velocity="10.0"/>
  </joint>
  <link name="l_thigh">
    <inertial><origin xyz="0 0 -0.2"/><mass value="6"/><inertia ixx="0.0854" ixy="0" ixz="0" iyy="0.0854" iyz="0" izz="0.0108"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.06" length="0.36"/></geometry></visual>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/l_thigh.stl"/></geometry></collision>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/l_thigh_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_knee" type="revolute">
    <parent link="l_thigh"/><child link="l_shank"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="2.4" effort="200" velocity="10.0"/>
  </joint>
  <link name="l_shank">
    <inertial><origin xyz="0 0 -0.2"/><mass value="3.5"/><inertia ixx="0.0488542" ixy="0" ixz="0" iyy="0.0488542" iyz="0" izz="0.004375"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.05" length="0.36"/></geometry></visual>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/l_shank.stl"/></geometry></collision>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/l_shank_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_ankle_pitch" type="revolute">
    <parent link="l_shank"/><child link="l_ankle_link"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="0.7" effort="100" velocity="10.0"/>
  </joint>
  <link name="l_ankle_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_ankle_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_ankle_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_ankle_roll" type="revolute">
    <parent link="l_ankle_link"/><child link="l_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="60" velocity="10.0"/>
  </joint>
  <link name="l_foot">
    <inertial><origin xyz="0.04 0 -0.05"/><mass value="1"/><inertia ixx="0.00104167" ixy="0" ixz="0" iyy="0.00424167" iyz="0" izz="0.00486667"/></inertial>
    <visual><origin xyz="0.04 0 -0.05"/><geometry><box size="0.22 0.1 0.05"/></geometry></visual>
    <collision><origin xyz="0.04 0 -0.05"/><geometry><mesh filename="package://motion_humanoid/meshes/l_foot.stl"/></geometry></collision>
    <collision><origin xyz="0.04 0 -0.05"/><geometry><mesh filename="package://motion_humanoid/meshes/l_foot_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_hip_yaw" type="revolute">
    <parent link="pelvis"/><child link="r_hip_yaw_link"/>
    <origin xyz="0 -0.1 -0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" effort="150" velocity="10.0"/>
  </joint>
  <link name="r_hip_yaw_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_hip_yaw_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_hip_yaw_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_hip_roll" type="revolute">
    <parent link="r_hip_yaw_link"/><child link="r_hip_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="0.8" effort="150" velocity="10.0"/>
  </joint>
  <link name="r_hip_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_hip_roll_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_hip_roll_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_hip_pitch" type="revolute">
    <parent link="r_hip_roll_link"/><child link="r_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.5" effort="200" velocity="10.0"/>
  </joint>
  <link name="r_thigh">
    <inertial><origin xyz="0 0 -0.2"/><mass value="6"/><inertia ixx="0.0854" ixy="0" ixz="0" iyy="0.0854" iyz="0" izz="0.0108"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.06" length="0.36"/></geometry></visual>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/r_thigh.stl"/></geometry></collision>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/r_thigh_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_knee" type="revolute">
    <parent link="r_thigh"/><child link="r_shank"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="2.4" effort="200" velocity="10.0"/>
  </joint>
  <link name="r_shank">
    <inertial><origin xyz="0 0 -0.2"/><mass value="3.5"/><inertia ixx="0.0488542" ixy="0" ixz="0" iyy="0.0488542" iyz="0" izz="0.004375"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.05" length="0.36"/></geometry></visual>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/r_shank.stl"/></geometry></collision>
    <collision><origin xyz="0 0 -0.2"/><geometry><mesh filename="package://motion_humanoid/meshes/r_shank_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_ankle_pitch" type="revolute">
    <parent link="r_shank"/><child link="r_ankle_link"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="0.7" effort="100" velocity="10.0"/>
  </joint>
  <link name="r_ankle_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_ankle_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_ankle_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="r_ankle_roll" type="revolute">
    <parent link="r_ankle_link"/><child link="r_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="60" velocity="10.0"/>
  </joint>
  <link name="r_foot">
    <inertial><origin xyz="0.04 0 -0.05"/><mass value="1"/><inertia ixx="0.00104167" ixy="0" ixz="0" iyy="0.00424167" iyz="0" izz="0.00486667"/></inertial>
    <visual><origin xyz="0.04 0 -0.05"/><geometry><box size="0.22 0.1 0.05"/></geometry></visual>
    <collision><origin xyz="0.04 0 -0.05"/><geometry><mesh filename="package://motion_humanoid/meshes/r_foot.stl"/></geometry></collision>
    <collision><origin xyz="0.04 0 -0.05"/><geometry><mesh filename="package://motion_humanoid/meshes/r_foot_detail.stl"/></geometry></collision>
  </link>
  <joint name="waist_yaw" type="revolute">
    <parent link="pelvis"/><child link="waist_yaw_link"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="1.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="waist_yaw_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/waist_yaw_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/waist_yaw_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="waist_roll" type="revolute">
    <parent link="waist_yaw_link"/><child link="waist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.0" upper="1.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="waist_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/waist_roll_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/waist_roll_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="waist_pitch" type="revolute">
    <parent link="waist_roll_link"/><child link="torso"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="torso">
    <inertial><origin xyz="0 0 0.22"/><mass value="15"/><inertia ixx="0.3445" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.1945"/></inertial>
    <visual><origin xyz="0 0 0.22"/><geometry><box size="0.2 0.34 0.4"/></geometry></visual>
    <collision><origin xyz="0 0 0.22"/><geometry><mesh filename="package://motion_humanoid/meshes/torso.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0.22"/><geometry><mesh filename="package://motion_humanoid/meshes/torso_detail.stl"/></geometry></collision>
  </link>
  <joint name="neck" type="fixed"><parent link="torso"/><child link="head"/><origin xyz="0 0 0.52" rpy="0 0 0"/></joint>
  <link name="head">
    <inertial><origin xyz="0 0 0"/><mass value="3"/><inertia ixx="0.015" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.015"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.1"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/head.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/head_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_shoulder_pitch" type="revolute">
    <parent link="torso"/><child link="l_shoulder_pitch_link"/>
    <origin xyz="0 0.22 0.38" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="l_shoulder_pitch_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_shoulder_pitch_link.stl"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_shoulder_pitch_link_detail.stl"/></geometry></collision>
  </link>
  <joint name="l_shoulder_roll" type="revolute">
    <parent link="l_shoulder_pitch_link"/><child link="l_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="3.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="l_shoulder_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_shoulder_roll_link.stl"/></geometry></collision>
  </link>
  <joint name="l_shoulder_yaw" type="revolute">
    <parent link="l_shoulder_roll_link"/><child link="l_upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="10.0"/>
  </joint>
  <link name="l_upper_arm">
    <inertial><origin xyz="0 0 -0.14"/><mass value="2"/><inertia ixx="0.0138667" ixy="0" ixz="0" iyy="0.0138667" iyz="0" izz="0.0016"/></inertial>
    <visual><origin xyz="0 0 -0.14"/><geometry><cylinder radius="0.04" length="0.26"/></geometry></visual>
    <collision><origin xyz="0 0 -0.14"/><geometry><mesh filename="package://motion_humanoid/meshes/l_upper_arm.stl"/></geometry></collision>
  </link>
  <joint name="l_elbow" type="revolute">
    <parent link="l_upper_arm"/><child link="l_forearm"/>
    <origin xyz="0 0 -0.28" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="2.6" effort="100" velocity="10.0"/>
  </joint>
  <link name="l_forearm">
    <inertial><origin xyz="0 0 -0.125"/><mass value="1.5"/><inertia ixx="0.00827187" ixy="0" ixz="0" iyy="0.00827187" iyz="0" izz="0.00091875"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><cylinder radius="0.035" length="0.23"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><mesh filename="package://motion_humanoid/meshes/l_forearm.stl"/></geometry></collision>
  </link>
  <joint name="l_wrist_yaw" type="revolute">
    <parent link="l_forearm"/><child link="l_wrist_yaw_link"/>
    <origin xyz="0 0 -0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="10.0"/>
  </joint>
  <link name="l_wrist_yaw_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_wrist_yaw_link.stl"/></geometry></collision>
  </link>
  <joint name="l_wrist_pitch" type="revolute">
    <parent link="l_wrist_yaw_link"/><child link="l_wrist_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="20" velocity="10.0"/>
  </joint>
  <link name="l_wrist_pitch_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/l_wrist_pitch_link.stl"/></geometry></collision>
  </link>
  <joint name="l_wrist_roll" type="revolute">
    <parent link="l_wrist_pitch_link"/><child link="l_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="10.0"/>
  </joint>
  <link name="l_hand">
    <inertial><origin xyz="0 0 -0.07"/><mass value="0.5"/><inertia ixx="0.0006375" ixy="0" ixz="0" iyy="0.000866667" iyz="0" izz="0.000304167"/></inertial>
    <visual><origin xyz="0 0 -0.07"/><geometry><box size="0.08 0.03 0.12"/></geometry></visual>
    <collision><origin xyz="0 0 -0.07"/><geometry><mesh filename="package://motion_humanoid/meshes/l_hand.stl"/></geometry></collision>
  </link>
  <joint name="r_shoulder_pitch" type="revolute">
    <parent link="torso"/><child link="r_shoulder_pitch_link"/>
    <origin xyz="0 -0.22 0.38" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="150" velocity="10.0"/>
  </joint>
  <link name="r_shoulder_pitch_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_shoulder_pitch_link.stl"/></geometry></collision>
  </link>
  <joint name="r_shoulder_roll" type="revolute">
    <parent link="r_shoulder_pitch_link"/><child link="r_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="1.5" effort="150" velocity="10.0"/>
  </joint>
  <link name="r_shoulder_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_shoulder_roll_link.stl"/></geometry></collision>
  </link>
  <joint name="r_shoulder_yaw" type="revolute">
    <parent link="r_shoulder_roll_link"/><child link="r_upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="10.0"/>
  </joint>
  <link name="r_upper_arm">
    <inertial><origin xyz="0 0 -0.14"/><mass value="2"/><inertia ixx="0.0138667" ixy="0" ixz="0" iyy="0.0138667" iyz="0" izz="0.0016"/></inertial>
    <visual><origin xyz="0 0 -0.14"/><geometry><cylinder radius="0.04" length="0.26"/></geometry></visual>
    <collision><origin xyz="0 0 -0.14"/><geometry><mesh filename="package://motion_humanoid/meshes/r_upper_arm.stl"/></geometry></collision>
  </link>
  <joint name="r_elbow" type="revolute">
    <parent link="r_upper_arm"/><child link="r_forearm"/>
    <origin xyz="0 0 -0.28" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="2.6" effort="100" velocity="10.0"/>
  </joint>
  <link name="r_forearm">
    <inertial><origin xyz="0 0 -0.125"/><mass value="1.5"/><inertia ixx="0.00827187" ixy="0" ixz="0" iyy="0.00827187" iyz="0" izz="0.00091875"/></inertial>
    <visual><origin xyz="0 0 -0.125"/><geometry><cylinder radius="0.035" length="0.23"/></geometry></visual>
    <collision><origin xyz="0 0 -0.125"/><geometry><mesh filename="package://motion_humanoid/meshes/r_forearm.stl"/></geometry></collision>
  </link>
  <joint name="r_wrist_yaw" type="revolute">
    <parent link="r_forearm"/><child link="r_wrist_yaw_link"/>
    <origin xyz="0 0 -0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="10.0"/>
  </joint>
  <link name="r_wrist_yaw_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_wrist_yaw_link.stl"/></geometry></collision>
  </link>
  <joint name="r_wrist_pitch" type="revolute">
    <parent link="r_wrist_yaw_link"/><child link="r_wrist_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="20" velocity="10.0"/>
  </joint>
  <link name="r_wrist_pitch_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="package://motion_humanoid/meshes/r_wrist_pitch_link.stl"/></geometry></collision>
  </link>
  <joint name="r_wrist_roll" type="revolute">
    <parent link="r_wrist_pitch_link"/><child link="r_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="10.0"/>
  </joint>
  <link name="r_hand">
    <inertial><origin xyz="0 0 -0.07"/><mass value="0.5"/><inertia ixx="0.0006375" ixy="0" ixz="0" iyy="0.000866667" iyz="0" izz="0.000304167"/></inertial>
    <visual><origin xyz="0 0 -0.07"/><geometry><box size="0.08 0.03 0.12"/></geometry></visual>
    <collision><origin xyz="0 0 -0.07"/><geometry><mesh filename="package://motion_humanoid/meshes/r_hand.stl"/></geometry></collision>
  </link>
</robot>

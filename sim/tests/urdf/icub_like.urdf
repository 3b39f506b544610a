<?xml version="1.0" encoding="utf-8"?>
<!-- Written for motion-sim's loader tests: an iCub-like upper body whose
     materials carry empty <texture /> elements, visuals reference materials
     by name only, and every mesh (package://...) is missing. -->
<robot name="icub_like" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="grey"><color rgba="0.5 0.5 0.5 1.0"/><texture /></material>
  <material name="white"><texture /></material>
  <link name="root_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/root_link.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/root_link_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/root_link.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="torso_1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/torso_1.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/torso_1_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/torso_1.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="torso_2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/torso_2.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/torso_2_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/torso_2.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="chest">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/chest.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/chest_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/chest.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <joint name="torso_pitch" type="revolute">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="root_link"/>
    <child link="torso_1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="1.2" effort="30" velocity="2"/>
  </joint>

  <joint name="torso_roll" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="torso_1"/>
    <child link="torso_2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="30" velocity="2"/>
  </joint>

  <joint name="torso_yaw" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="torso_2"/>
    <child link="chest"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" effort="30" velocity="2"/>
  </joint>

  <link name="l_shoulder_1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_shoulder_1.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_shoulder_1_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/l_shoulder_1.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="l_shoulder_2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_shoulder_2.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_shoulder_2_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/l_shoulder_2.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="l_upper_arm">
    <inertial>
      <origin xyz="0 0 -0.075" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002275" ixy="0" ixz="0" iyy="0.002275" iyz="0" izz="0.0008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_upper_arm.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_upper_arm_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/l_upper_arm.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="l_forearm">
    <inertial>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00122" ixy="0" ixz="0" iyy="0.00122" iyz="0" izz="0.00048"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_forearm.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_forearm_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/l_forearm.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="l_hand">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_hand.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/l_hand_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/l_hand.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <joint name="l_shoulder_pitch" type="revolute">
    <origin xyz="0 0.12 0.2" rpy="0 0 0"/>
    <parent link="chest"/>
    <child link="l_shoulder_1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="0.2" effort="20" velocity="3"/>
  </joint>

  <joint name="l_shoulder_roll" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="l_shoulder_1"/>
    <child link="l_shoulder_2"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="2.8" effort="20" velocity="3"/>
  </joint>

  <joint name="l_shoulder_yaw" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="l_shoulder_2"/>
    <child link="l_upper_arm"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="1.4" effort="20" velocity="3"/>
  </joint>

  <joint name="l_elbow" type="revolute">
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
    <parent link="l_upper_arm"/>
    <child link="l_forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.8" effort="10" velocity="3"/>
  </joint>

  <joint name="l_wrist_prosup" type="revolute">
    <origin xyz="0 0 -0.14" rpy="0 0 0"/>
    <parent link="l_forearm"/>
    <child link="l_hand"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="1.0" effort="2" velocity="3"/>
  </joint>

  <link name="l_hand_dh_frame">
  </link>

  <link name="l_hand_frame">
  </link>

  <joint name="l_hand_dh_frame_fixed_joint" type="fixed">
    <origin xyz="0 0 -0.06" rpy="3.14159 0 0"/>
    <parent link="l_hand"/>
    <child link="l_hand_dh_frame"/>
  </joint>

  <joint name="l_hand_frame_fixed_joint" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0"/>
    <parent link="l_hand_dh_frame"/>
    <child link="l_hand_frame"/>
  </joint>

  <link name="r_shoulder_1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_shoulder_1.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_shoulder_1_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/r_shoulder_1.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="r_shoulder_2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_shoulder_2.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_shoulder_2_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/r_shoulder_2.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="r_upper_arm">
    <inertial>
      <origin xyz="0 0 -0.075" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002275" ixy="0" ixz="0" iyy="0.002275" iyz="0" izz="0.0008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_upper_arm.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_upper_arm_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/r_upper_arm.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="r_forearm">
    <inertial>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00122" ixy="0" ixz="0" iyy="0.00122" iyz="0" izz="0.00048"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_forearm.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_forearm_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/r_forearm.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <link name="r_hand">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_hand.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://icub_like/meshes/dae/r_hand_cover.dae"/></geometry>
      <material name="cover"><color rgba="1 1 1 1"/><texture /></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://icub_like/meshes/stl/r_hand.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>

  <joint name="r_shoulder_pitch" type="revolute">
    <origin xyz="0 -0.12 0.2" rpy="0 0 0"/>
    <parent link="chest"/>
    <child link="r_shoulder_1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="0.2" effort="20" velocity="3"/>
  </joint>

  <joint name="r_shoulder_roll" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="r_shoulder_1"/>
    <child link="r_shoulder_2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="0.0" effort="20" velocity="3"/>
  </joint>

  <joint name="r_shoulder_yaw" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="r_shoulder_2"/>
    <child link="r_upper_arm"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="1.4" effort="20" velocity="3"/>
  </joint>

  <joint name="r_elbow" type="revolute">
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
    <parent link="r_upper_arm"/>
    <child link="r_forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="1.8" effort="10" velocity="3"/>
  </joint>

  <joint name="r_wrist_prosup" type="revolute">
    <origin xyz="0 0 -0.14" rpy="0 0 0"/>
    <parent link="r_forearm"/>
    <child link="r_hand"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="1.0" effort="2" velocity="3"/>
  </joint>

  <link name="r_hand_dh_frame">
  </link>

  <link name="r_hand_frame">
  </link>

  <joint name="r_hand_dh_frame_fixed_joint" type="fixed">
    <origin xyz="0 0 -0.06" rpy="3.14159 0 0"/>
    <parent link="r_hand"/>
    <child link="r_hand_dh_frame"/>
  </joint>

  <joint name="r_hand_frame_fixed_joint" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0"/>
    <parent link="r_hand_dh_frame"/>
    <child link="r_hand_frame"/>
  </joint>

  <gazebo reference="chest"><material>Gazebo/Grey</material><selfCollide>false</selfCollide></gazebo>
  <gazebo><plugin name="controlboard" filename="libgazebo_yarp_controlboard.so"><yarpConfigurationFile>model://icub/conf/gazebo_icub_torso.ini</yarpConfigurationFile></plugin></gazebo>
  <transmission name="l_elbow_tr"><type>transmission_interface/SimpleTransmission</type><joint name="l_elbow"><hardwareInterface>EffortJointInterface</hardwareInterface></joint></transmission>
</robot>

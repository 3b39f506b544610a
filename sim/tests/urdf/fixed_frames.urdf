<?xml version="1.0"?>
<!-- Written for motion-sim's loader tests: a leg on a massless world link,
     fixed through a chain of frames, with camera and IMU frames hanging
     off fixed chains, a floating joint, and an empty-range revolute. -->
<robot name="fixed_frames">
  <link name="world">
  </link>

  <link name="base_footprint">
  </link>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
  </link>

  <joint name="world_joint" type="fixed">
    <origin xyz="0 0 1.0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="base_footprint"/>
  </joint>

  <joint name="footprint_joint" type="fixed">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="base_footprint"/>
    <child link="base_link"/>
  </joint>

  <link name="imu_frame_0">
  </link>

  <joint name="imu_fixed_0" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="base_link"/>
    <child link="imu_frame_0"/>
  </joint>

  <link name="imu_frame_1">
  </link>

  <joint name="imu_fixed_1" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="imu_frame_0"/>
    <child link="imu_frame_1"/>
  </joint>

  <link name="imu_frame_2">
  </link>

  <joint name="imu_fixed_2" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="imu_frame_1"/>
    <child link="imu_frame_2"/>
  </joint>

  <link name="imu_frame_3">
  </link>

  <joint name="imu_fixed_3" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="imu_frame_2"/>
    <child link="imu_frame_3"/>
  </joint>

  <link name="imu_frame_4">
  </link>

  <joint name="imu_fixed_4" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="imu_frame_3"/>
    <child link="imu_frame_4"/>
  </joint>

  <link name="imu_frame_5">
  </link>

  <joint name="imu_fixed_5" type="fixed">
    <origin xyz="0.01 0 0" rpy="0 0 0.1"/>
    <parent link="imu_frame_4"/>
    <child link="imu_frame_5"/>
  </joint>

  <link name="hip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>

  <link name="thigh">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.0824" ixy="0" ixz="0" iyy="0.0824" iyz="0" izz="0.0048"/>
    </inertial>
  </link>

  <link name="shank">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0412" ixy="0" ixz="0" iyy="0.0412" iyz="0" izz="0.0024"/>
    </inertial>
  </link>

  <link name="foot">
    <inertial>
      <origin xyz="0.05 0 -0.03" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/>
    </inertial>
  </link>

  <joint name="hip_yaw" type="revolute">
    <origin xyz="0 0.1 -0.1" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="hip"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="6"/>
  </joint>

  <joint name="hip_pitch" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="hip"/>
    <child link="thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="0.8" effort="150" velocity="6"/>
  </joint>

  <joint name="knee" type="revolute">
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <parent link="thigh"/>
    <child link="shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.3" effort="150" velocity="6"/>
  </joint>

  <joint name="ankle" type="revolute">
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <parent link="shank"/>
    <child link="foot"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7" upper="0.7" effort="80" velocity="6"/>
  </joint>

  <link name="foot_sole_frame">
  </link>

  <link name="foot_toe_frame">
  </link>

  <joint name="sole_fixed" type="fixed">
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
    <parent link="foot"/>
    <child link="foot_sole_frame"/>
  </joint>

  <joint name="toe_fixed" type="fixed">
    <origin xyz="0.12 0 0" rpy="0 0 0"/>
    <parent link="foot_sole_frame"/>
    <child link="foot_toe_frame"/>
  </joint>

  <link name="camera_mount">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <link name="camera_optical_frame">
  </link>

  <joint name="camera_mount_joint" type="fixed">
    <origin xyz="0.1 0 0.3" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="camera_mount"/>
  </joint>

  <joint name="camera_optical_joint" type="fixed">
    <origin xyz="0 0 0" rpy="-1.5708 0 -1.5708"/>
    <parent link="camera_mount"/>
    <child link="camera_optical_frame"/>
  </joint>

  <link name="payload">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>

  <joint name="payload_mount" type="floating">
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="payload"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="locked_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
  </link>

  <joint name="locked_joint" type="revolute">
    <origin xyz="0.05 0 -0.2" rpy="0 0 0"/>
    <parent link="shank"/>
    <child link="locked_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.3" upper="0.3" effort="10" velocity="1"/>
  </joint>

  <sensor name="imu" update_rate="100"><parent link="imu_frame_5"/><origin xyz="0 0 0"/><imu/></sensor>
</robot>

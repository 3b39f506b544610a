<?xml version="1.0"?>
<!-- Written for motion-sim's loader tests: a human body model whose hips,
     shoulders, neck and spine are ball joints built from three revolute
     joints chained through links without <inertial> (as biomechanics models
     export them), 36 driven joints in all. -->
<robot name="human36">
  <link name="pelvis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="11.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.1"/>
    </inertial>
  </link>

  <link name="lumbar_virtual">
  </link>
  <link name="lumbar_virtual2">
  </link>
  <link name="abdomen">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.044867" ixy="0" ixz="0" iyy="0.044867" iyz="0" izz="0.0064"/>
    </inertial>
  </link>
  <joint name="lumbar_rotx" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="pelvis"/>
    <child link="lumbar_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="8"/>
  </joint>
  <joint name="lumbar_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="lumbar_virtual"/>
    <child link="lumbar_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.8" effort="200" velocity="8"/>
  </joint>
  <joint name="lumbar_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="lumbar_virtual2"/>
    <child link="abdomen"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="8"/>
  </joint>

  <link name="thorax_virtual">
  </link>
  <link name="thorax_virtual2">
  </link>
  <link name="chest">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.3" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.2"/>
    </inertial>
  </link>
  <joint name="thorax_rotx" type="revolute">
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <parent link="abdomen"/>
    <child link="thorax_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="0.3" effort="200" velocity="8"/>
  </joint>
  <joint name="thorax_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="thorax_virtual"/>
    <child link="thorax_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="0.3" effort="200" velocity="8"/>
  </joint>
  <joint name="thorax_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="thorax_virtual2"/>
    <child link="chest"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3" upper="0.3" effort="200" velocity="8"/>
  </joint>

  <link name="neck_virtual">
  </link>
  <link name="neck_virtual2">
  </link>
  <link name="head">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="neck_rotx" type="revolute">
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <parent link="chest"/>
    <child link="neck_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.7" upper="0.7" effort="200" velocity="8"/>
  </joint>
  <joint name="neck_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="neck_virtual"/>
    <child link="neck_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7" upper="0.7" effort="200" velocity="8"/>
  </joint>
  <joint name="neck_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="neck_virtual2"/>
    <child link="head"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="200" velocity="8"/>
  </joint>

  <link name="left_upperleg_virtual">
  </link>
  <link name="left_upperleg_virtual2">
  </link>
  <link name="left_thigh">
    <inertial>
      <origin xyz="0 0 -0.21" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.1208" ixy="0" ixz="0" iyy="0.1208" iyz="0" izz="0.0064"/>
    </inertial>
  </link>
  <joint name="left_upperleg_rotx" type="revolute">
    <origin xyz="0 0.09 -0.05" rpy="0 0 0"/>
    <parent link="pelvis"/>
    <child link="left_upperleg_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="200" velocity="8"/>
  </joint>
  <joint name="left_upperleg_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_upperleg_virtual"/>
    <child link="left_upperleg_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="0.6" effort="200" velocity="8"/>
  </joint>
  <joint name="left_upperleg_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_upperleg_virtual2"/>
    <child link="left_thigh"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7" upper="0.7" effort="200" velocity="8"/>
  </joint>

  <link name="left_shank">
    <inertial>
      <origin xyz="0 0 -0.21" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.05285" ixy="0" ixz="0" iyy="0.05285" iyz="0" izz="0.0028"/>
    </inertial>
  </link>

  <joint name="left_knee" type="revolute">
    <origin xyz="0 0 -0.42" rpy="0 0 0"/>
    <parent link="left_thigh"/>
    <child link="left_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.4" effort="200" velocity="8"/>
  </joint>

  <link name="left_foot_virtual">
  </link>

  <link name="left_foot">
    <inertial>
      <origin xyz="0.05 0 -0.03" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/>
    </inertial>
  </link>

  <joint name="left_ankle_pitch" type="revolute">
    <origin xyz="0 0 -0.42" rpy="0 0 0"/>
    <parent link="left_shank"/>
    <child link="left_foot_virtual"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="0.6" effort="100" velocity="8"/>
  </joint>

  <joint name="left_ankle_roll" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_foot_virtual"/>
    <child link="left_foot"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.4" upper="0.4" effort="100" velocity="8"/>
  </joint>

  <link name="right_upperleg_virtual">
  </link>
  <link name="right_upperleg_virtual2">
  </link>
  <link name="right_thigh">
    <inertial>
      <origin xyz="0 0 -0.21" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.1208" ixy="0" ixz="0" iyy="0.1208" iyz="0" izz="0.0064"/>
    </inertial>
  </link>
  <joint name="right_upperleg_rotx" type="revolute">
    <origin xyz="0 -0.09 -0.05" rpy="0 0 0"/>
    <parent link="pelvis"/>
    <child link="right_upperleg_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6" upper="0.6" effort="200" velocity="8"/>
  </joint>
  <joint name="right_upperleg_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_upperleg_virtual"/>
    <child link="right_upperleg_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="0.6" effort="200" velocity="8"/>
  </joint>
  <joint name="right_upperleg_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_upperleg_virtual2"/>
    <child link="right_thigh"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7" upper="0.7" effort="200" velocity="8"/>
  </joint>

  <link name="right_shank">
    <inertial>
      <origin xyz="0 0 -0.21" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.05285" ixy="0" ixz="0" iyy="0.05285" iyz="0" izz="0.0028"/>
    </inertial>
  </link>

  <joint name="right_knee" type="revolute">
    <origin xyz="0 0 -0.42" rpy="0 0 0"/>
    <parent link="right_thigh"/>
    <child link="right_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.4" effort="200" velocity="8"/>
  </joint>

  <link name="right_foot_virtual">
  </link>

  <link name="right_foot">
    <inertial>
      <origin xyz="0.05 0 -0.03" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/>
    </inertial>
  </link>

  <joint name="right_ankle_pitch" type="revolute">
    <origin xyz="0 0 -0.42" rpy="0 0 0"/>
    <parent link="right_shank"/>
    <child link="right_foot_virtual"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="0.6" effort="100" velocity="8"/>
  </joint>

  <joint name="right_ankle_roll" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_foot_virtual"/>
    <child link="right_foot"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.4" upper="0.4" effort="100" velocity="8"/>
  </joint>

  <link name="left_shoulder_virtual">
  </link>
  <link name="left_shoulder_virtual2">
  </link>
  <link name="left_upperarm">
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0158" ixy="0" ixz="0" iyy="0.0158" iyz="0" izz="0.0016"/>
    </inertial>
  </link>
  <joint name="left_shoulder_rotx" type="revolute">
    <origin xyz="0 0.2 0.3" rpy="0 0 0"/>
    <parent link="chest"/>
    <child link="left_shoulder_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="200" velocity="8"/>
  </joint>
  <joint name="left_shoulder_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_shoulder_virtual"/>
    <child link="left_shoulder_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="1.0" effort="200" velocity="8"/>
  </joint>
  <joint name="left_shoulder_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_shoulder_virtual2"/>
    <child link="left_upperarm"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="200" velocity="8"/>
  </joint>

  <link name="left_forearm">
    <inertial>
      <origin xyz="0 0 -0.135" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00777" ixy="0" ixz="0" iyy="0.00777" iyz="0" izz="0.00096"/>
    </inertial>
  </link>

  <joint name="left_elbow" type="revolute">
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <parent link="left_upperarm"/>
    <child link="left_forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="0.0" effort="80" velocity="8"/>
  </joint>

  <link name="left_hand_virtual">
  </link>

  <link name="left_hand_virtual2">
  </link>

  <link name="left_hand">
    <inertial>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0003"/>
    </inertial>
  </link>

  <joint name="left_wrist_prosup" type="revolute">
    <origin xyz="0 0 -0.27" rpy="0 0 0"/>
    <parent link="left_forearm"/>
    <child link="left_hand_virtual"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="8"/>
  </joint>

  <joint name="left_wrist_flex" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_hand_virtual"/>
    <child link="left_hand_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="20" velocity="8"/>
  </joint>

  <joint name="left_wrist_dev" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_hand_virtual2"/>
    <child link="left_hand"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.4" upper="0.6" effort="20" velocity="8"/>
  </joint>

  <link name="right_shoulder_virtual">
  </link>
  <link name="right_shoulder_virtual2">
  </link>
  <link name="right_upperarm">
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0158" ixy="0" ixz="0" iyy="0.0158" iyz="0" izz="0.0016"/>
    </inertial>
  </link>
  <joint name="right_shoulder_rotx" type="revolute">
    <origin xyz="0 -0.2 0.3" rpy="0 0 0"/>
    <parent link="chest"/>
    <child link="right_shoulder_virtual"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="200" velocity="8"/>
  </joint>
  <joint name="right_shoulder_roty" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_shoulder_virtual"/>
    <child link="right_shoulder_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="1.0" effort="200" velocity="8"/>
  </joint>
  <joint name="right_shoulder_rotz" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_shoulder_virtual2"/>
    <child link="right_upperarm"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="200" velocity="8"/>
  </joint>

  <link name="right_forearm">
    <inertial>
      <origin xyz="0 0 -0.135" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00777" ixy="0" ixz="0" iyy="0.00777" iyz="0" izz="0.00096"/>
    </inertial>
  </link>

  <joint name="right_elbow" type="revolute">
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <parent link="right_upperarm"/>
    <child link="right_forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="0.0" effort="80" velocity="8"/>
  </joint>

  <link name="right_hand_virtual">
  </link>

  <link name="right_hand_virtual2">
  </link>

  <link name="right_hand">
    <inertial>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0003"/>
    </inertial>
  </link>

  <joint name="right_wrist_prosup" type="revolute">
    <origin xyz="0 0 -0.27" rpy="0 0 0"/>
    <parent link="right_forearm"/>
    <child link="right_hand_virtual"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="20" velocity="8"/>
  </joint>

  <joint name="right_wrist_flex" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_hand_virtual"/>
    <child link="right_hand_virtual2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="20" velocity="8"/>
  </joint>

  <joint name="right_wrist_dev" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_hand_virtual2"/>
    <child link="right_hand"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.4" upper="0.6" effort="20" velocity="8"/>
  </joint>

  <link name="jaw">
    <inertial>
      <origin xyz="0.04 0 -0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
  </link>
  <joint name="jaw_open" type="revolute">
    <origin xyz="0.05 0 0.05" rpy="0 0 0"/>
    <parent link="head"/>
    <child link="jaw"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.5" effort="10" velocity="4"/>
  </joint>
</robot>

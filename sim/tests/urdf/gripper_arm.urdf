<?xml version="1.0"?>
<!-- Written for motion-sim's loader tests: an arm on a stand with a
     continuous wrist, a gripper whose fingers mimic one driver joint
     (one through another mimic), and a prismatic slider. -->
<robot name="gripper_arm">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>

  <link name="upper">
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0158" ixy="0" ixz="0" iyy="0.0158" iyz="0" izz="0.0016"/>
    </inertial>
  </link>

  <link name="fore">
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00673" ixy="0" ixz="0" iyy="0.00673" iyz="0" izz="0.00096"/>
    </inertial>
  </link>

  <link name="wrist">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
  </link>

  <link name="palm">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="80" velocity="4"/>
  </joint>

  <joint name="elbow" type="revolute">
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <parent link="upper"/>
    <child link="fore"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.2" effort="60" velocity="4"/>
  </joint>

  <joint name="wrist_roll" type="continuous">
    <origin xyz="0 0 -0.25" rpy="0 0 0"/>
    <parent link="fore"/>
    <child link="wrist"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="6"/>
    <dynamics damping="0.1" friction="0.01"/>
  </joint>

  <joint name="wrist_flex" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="wrist"/>
    <child link="palm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.0" effort="10" velocity="4"/>
  </joint>

  <link name="finger_driver_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1e-05" ixy="0" ixz="0" iyy="1e-05" iyz="0" izz="1e-05"/>
    </inertial>
  </link>

  <link name="left_finger">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5e-06" ixy="0" ixz="0" iyy="5e-06" iyz="0" izz="5e-06"/>
    </inertial>
  </link>

  <link name="right_finger">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5e-06" ixy="0" ixz="0" iyy="5e-06" iyz="0" izz="5e-06"/>
    </inertial>
  </link>

  <link name="left_tip">
    <inertial>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
  </link>

  <joint name="finger_driver" type="revolute">
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="finger_driver_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.8" effort="5" velocity="2"/>
  </joint>

  <joint name="left_finger_joint" type="revolute">
    <origin xyz="0 0.02 -0.05" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="left_finger"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="0.0" effort="5" velocity="2"/>
    <mimic joint="finger_driver" multiplier="-1" offset="0"/>
  </joint>

  <joint name="right_finger_joint" type="revolute">
    <origin xyz="0 -0.02 -0.05" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="right_finger"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.8" effort="5" velocity="2"/>
    <mimic joint="finger_driver"/>
  </joint>

  <joint name="left_tip_joint" type="revolute">
    <origin xyz="0 0 -0.04" rpy="0 0 0"/>
    <parent link="left_finger"/>
    <child link="left_tip"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.5" effort="2" velocity="2"/>
    <mimic joint="left_finger_joint" multiplier="-0.5" offset="0.05"/>
  </joint>

  <link name="slider">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <joint name="palm_slider" type="prismatic">
    <origin xyz="0 0 -0.06" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="slider"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.02" upper="0.03" effort="20" velocity="0.1"/>
  </joint>

  <link name="spinner">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <joint name="tool_spin" type="continuous">
    <origin xyz="0 0 -0.03" rpy="0 0 0"/>
    <parent link="slider"/>
    <child link="spinner"/>
    <axis xyz="0 0 1"/>
  </joint>

  <transmission name="finger_tr"><type>transmission_interface/SimpleTransmission</type>
    <joint name="finger_driver"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="finger_motor"><mechanicalReduction>1</mechanicalReduction></actuator></transmission>

</robot>

<?xml version="1.0"?>
<!--
  Mobile manipulator for the table-wiping simulation (paper Fig. 5): a planar base (x, y, yaw)
  carrying a 7-DoF arm with the kinematics and limits of the KUKA LBR iiwa 14 R820, a force/torque
  sensor at the flange and a 30 x 5 cm wiping pad, a camera on a mast and a LiDAR on the base.

  Written for this project (primitive geometry only: boxes, cylinders, spheres, so that PyBullet's
  renderer stays fast and Pinocchio loads it without package paths). Arm joint origins, axes and
  position limits follow the iiwa 14 (link offsets 0.36 / 0.42 / 0.40 / 0.126 m, as in
  pybullet_data's kuka_iiwa/model.urdf); velocity and effort limits are the iiwa 14 data sheet's.

  The base joints base_x, base_y (prismatic) and base_yaw (revolute) are the planar pose of
  base_link in the world; the nonholonomic unicycle constraint of paper eq. (6) is imposed by
  whoever drives them (wipe_sim.world). Their "velocity" limits are the base's forward speed
  (base_x, base_y) and yaw rate (base_yaw).

  Frames: base_link on the floor at the base centre (x forward, z up). wiper: centre of the pad's
  contact surface, z along the outward pad normal (into the table while wiping), x along the pad's
  5 cm side (the wiping direction), y along its 30 cm side. camera: the camera body (x forward, z up;
  DESIGN.md's camera frame); camera_optical_frame: z forward, x right, y down (REP 103 optical
  convention), the frame of the images. Link names are the frame names of /tf.
-->
<robot name="mobile_iiwa">
  <material name="base_grey"><color rgba="0.35 0.36 0.38 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.16 1"/></material>
  <material name="arm_white"><color rgba="0.85 0.85 0.82 1"/></material>
  <material name="joint_grey"><color rgba="0.55 0.56 0.58 1"/></material>
  <material name="pad_grey"><color rgba="0.27 0.28 0.3 1"/></material>

  <link name="world"/>

  <!-- planar base: two virtual prismatic links and the yaw joint -->
  <joint name="base_x" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-20" upper="20" effort="2000" velocity="0.5"/>
  </joint>
  <link name="base_x_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="base_y" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-20" upper="20" effort="2000" velocity="0.5"/>
  </joint>
  <link name="base_y_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="base_yaw" type="revolute">
    <parent link="base_y_link"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-31.4159" upper="31.4159" effort="2000" velocity="1.0"/>
  </joint>

  <!-- 0.6 x 0.5 m base, body from 5 cm to 40 cm above the floor, wheels for looks only -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.22" rpy="0 0 0"/>
      <mass value="60"/>
      <!-- solid box 0.6 x 0.5 x 0.35 m: I = m (b^2 + c^2) / 12 -->
      <inertia ixx="1.8625" ixy="0" ixz="0" iyy="2.4125" iyz="0" izz="3.05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.35"/></geometry>
      <material name="base_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0.21 0.06" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.06" length="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 -0.21 0.06" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.06" length="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.35"/></geometry>
    </collision>
  </link>

  <!-- camera mast at the back of the base -->
  <joint name="mast_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mast_link"/>
    <origin xyz="-0.22 0 0.40" rpy="0 0 0"/>
  </joint>
  <link name="mast_link">
    <inertial>
      <origin xyz="0 0 0.58" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.225" ixy="0" ixz="0" iyy="0.225" iyz="0" izz="0.0006"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.58" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="1.16"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.58" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="1.16"/></geometry>
    </collision>
  </link>
  <!-- camera 1.6 m above the floor, pitched 0.65 rad down: sees a 1 m table 0.3 m ahead of the base -->
  <joint name="camera_joint" type="fixed">
    <parent link="mast_link"/>
    <child link="camera"/>
    <origin xyz="0.03 0 1.20" rpy="0 0.65 0"/>
  </joint>
  <link name="camera">
    <inertial><mass value="0.3"/><inertia ixx="3e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="3e-4"/></inertial>
    <visual>
      <origin xyz="-0.015 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.12 0.03"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="camera_optical_frame">
    <inertial><mass value="0.001"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>

  <!-- LiDAR on the front of the base, 0.30 m above the floor: below the chairs' seats (0.45 m),
       so chair legs, table legs and the seats' undersides are in its beams -->
  <joint name="lidar_joint" type="fixed">
    <parent link="base_link"/>
    <child link="lidar_link"/>
    <origin xyz="0.33 0 0.30" rpy="0 0 0"/>
  </joint>
  <link name="lidar_link">
    <inertial><mass value="0.5"/><inertia ixx="2e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="2e-4"/></inertial>
    <visual>
      <origin xyz="-0.01 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.05"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- KUKA LBR iiwa 14 R820, mounted on the front of the base top: shoulder 0.76 m above the floor -->
  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/>
    <child link="arm_link_0"/>
    <origin xyz="0.16 0 0.40" rpy="0 0 0"/>
  </joint>
  <link name="arm_link_0">
    <inertial>
      <origin xyz="-0.01 0 0.07" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.079" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.158"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.079" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.158"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_1" type="revolute">
    <parent link="arm_link_0"/>
    <child link="arm_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" effort="320" velocity="1.4835"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_1">
    <inertial>
      <origin xyz="0 -0.03 0.12" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.2"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_2" type="revolute">
    <parent link="arm_link_1"/>
    <child link="arm_link_2"/>
    <origin xyz="0 0 0.2025" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09439510239" upper="2.09439510239" effort="320" velocity="1.4835"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_2">
    <inertial>
      <origin xyz="0.0003 0.059 0.042" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.044"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="joint_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_3" type="revolute">
    <parent link="arm_link_2"/>
    <child link="arm_link_3"/>
    <origin xyz="0 0.2045 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" effort="176" velocity="1.7453"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_3">
    <inertial>
      <origin xyz="0 0.03 0.13" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.075" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_4" type="revolute">
    <parent link="arm_link_3"/>
    <child link="arm_link_4"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09439510239" upper="2.09439510239" effort="176" velocity="1.3090"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_4">
    <inertial>
      <origin xyz="0 0.067 0.034" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.029"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="joint_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0.09 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.18"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0.09 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.18"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_5" type="revolute">
    <parent link="arm_link_4"/>
    <child link="arm_link_5"/>
    <origin xyz="0 0.1845 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" effort="110" velocity="2.2689"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_5">
    <inertial>
      <origin xyz="0.0001 0.021 0.076" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="arm_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_6" type="revolute">
    <parent link="arm_link_5"/>
    <child link="arm_link_6"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09439510239" upper="2.09439510239" effort="40" velocity="2.3562"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_6">
    <inertial>
      <origin xyz="0 0.0006 0.0004" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.0047"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
      <material name="joint_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_7" type="revolute">
    <parent link="arm_link_6"/>
    <child link="arm_link_7"/>
    <origin xyz="0 0.081 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05432619099" upper="3.05432619099" effort="40" velocity="2.3562"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="arm_link_7">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.045"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.045"/></geometry>
    </collision>
  </link>
  <!-- media flange: 0.126 m from joint 6/7 intersection to the mounting face -->
  <joint name="flange_joint" type="fixed">
    <parent link="arm_link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <link name="flange">
    <!-- the F/T sensor body (30 mm puck) belongs to the flange side of the measuring joint -->
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="1.2e-4" ixy="0" ixz="0" iyy="1.2e-4" iyz="0" izz="2e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
    </collision>
  </link>
  <!-- the force/torque sensor: PyBullet measures the reaction in this fixed joint -->
  <!-- yawed by pi so that, with the arm bent forward in its plane (q1 = q3 = q5 = q7 = 0) and the
       pad face down, the wiping direction (wiper x) points away from the base -->
  <joint name="wiper_ft_joint" type="fixed">
    <parent link="flange"/>
    <child link="wiper"/>
    <origin xyz="0 0 0.055" rpy="0 0 3.141592653589793"/>
  </joint>
  <!-- pad 5 cm (x, wiping direction) x 30 cm (y) x 2.5 cm (z); the frame is the contact surface's centre -->
  <link name="wiper">
    <inertial>
      <origin xyz="0 0 -0.0125" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="1.133e-3" ixy="0" ixz="0" iyy="3.9e-5" iyz="0" izz="1.156e-3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0125" rpy="0 0 0"/>
      <geometry><box size="0.05 0.30 0.025"/></geometry>
      <material name="pad_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0125" rpy="0 0 0"/>
      <geometry><box size="0.05 0.30 0.025"/></geometry>
    </collision>
  </link>
</robot>

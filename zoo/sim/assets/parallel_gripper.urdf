<?xml version="1.0"?>
<!-- GraspZoo's parallel-jaw gripper for zoo.sim: a palm and two prismatic fingers.

     Frames: the base link's frame (and its inertial origin, which PyBullet uses as the base
     pose) is the tool centre point, at the fingertips' lower edge, midway between the fingers.
     z points up, away from the object; the fingers close along x; y is the jaw direction.
     Joint q of each finger is the distance of its inner face from the centre, so the opening
     is 2 q. The limits allow an opening of up to 0.16 m; zoo.sim.gripper narrows them to the
     configured maximum opening. -->
<robot name="graspzoo_parallel_gripper">
  <link name="palm">
    <contact>
      <lateral_friction value="1.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.20 0.03 0.02"/></geometry>
      <material name="grey"><color rgba="0.5 0.5 0.55 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.20 0.03 0.02"/></geometry>
    </collision>
  </link>

  <link name="left_finger">
    <contact>
      <lateral_friction value="1.0"/>
      <spinning_friction value="0.002"/>
    </contact>
    <inertial>
      <origin xyz="-0.006 0 0.03" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.00002"/>
    </inertial>
    <visual>
      <origin xyz="-0.006 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.012 0.025 0.06"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.25 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.006 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.012 0.025 0.06"/></geometry>
    </collision>
  </link>

  <link name="right_finger">
    <contact>
      <lateral_friction value="1.0"/>
      <spinning_friction value="0.002"/>
    </contact>
    <inertial>
      <origin xyz="0.006 0 0.03" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.00002"/>
    </inertial>
    <visual>
      <origin xyz="0.006 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.012 0.025 0.06"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.25 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.006 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.012 0.025 0.06"/></geometry>
    </collision>
  </link>

  <joint name="left_finger_joint" type="prismatic">
    <parent link="palm"/>
    <child link="left_finger"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.0" upper="0.08" effort="100" velocity="0.5"/>
  </joint>

  <joint name="right_finger_joint" type="prismatic">
    <parent link="palm"/>
    <child link="right_finger"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.08" effort="100" velocity="0.5"/>
  </joint>
</robot>

<?xml version="1.0"?>
<!--
  Physical equivalent of paper 000's Appendix two-link arm (Huang & Chang, TVSC).

  Two identical links: length l = 0.6 m (joint 1 to joint 2), mass m = 2 kg, centre of mass at
  0.3 m along the link, inertia about the centre of mass I_com = 0.5 kg m^2 about the joint axis.
  The arm moves in the vertical x-z plane of the base frame; gravity is Pinocchio's default
  (0, 0, -9.81) m/s^2. Both joints rotate about -y, so a positive angle lifts the link and q = 0 is
  horizontal (along +x). This gives

    M(q) = [[2.08 + 0.72 cos q2, 0.68 + 0.36 cos q2], [0.68 + 0.36 cos q2, 0.68]]
    g(q) = [17.658 cos q1 + 5.886 cos(q1 + q2), 5.886 cos(q1 + q2)]   (N m)

  The inertia about the link's own long axis (ixx = 0.01) plays no role in the planar motion; it is
  only there to make each link a valid rigid body (triangle inequality: ixx + iyy >= izz etc.).
  Effort limit 200 N m and velocity limit 20 rad/s are not from the paper (it gives none).
  Joint names must match vsc_ros.models.two_link.JOINT_NAMES. The <visual> elements (no <collision>)
  only draw the arm; no dynamics reads them.
-->
<robot name="two_link">
  <material name="link"><color rgba="0.85 0.55 0.15 1"/></material>
  <material name="joint"><color rgba="0.3 0.3 0.35 1"/></material>
  <link name="base_link"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="200" velocity="20"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <!-- drawn only (RViz, Foxglove): the link along +x to the next joint, a housing about the joint axis (y) -->
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.03" length="0.6"/></geometry>
      <material name="link"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="200" velocity="20"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <!-- drawn only (RViz, Foxglove): the link along +x to the next joint, a housing about the joint axis (y) -->
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.3 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.03" length="0.6"/></geometry>
      <material name="link"/>
    </visual>
  </link>
</robot>

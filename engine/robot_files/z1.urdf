<?xml version="1.0"?>
<!-- Unitree Z1 arm kinematics as in MuJoCo Menagerie's unitree_z1/z1.xml: joint origins in metres,
     limits in radians. Kinematics only (token inertias, no meshes). The root link is the arm's mount;
     b2z1.toml places it on the base and adds the grasp centre. -->
<robot name="z1">
  <link name="link00"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link01"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link02"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link03"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link04"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link05"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <link name="link06"><inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="joint1" type="revolute"><parent link="link00"/><child link="link01"/><origin xyz="0 0 0.0585" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.61799" upper="2.61799" effort="30" velocity="3"/></joint>
  <joint name="joint2" type="revolute"><parent link="link01"/><child link="link02"/><origin xyz="0 0 0.045" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="2.96706" effort="60" velocity="3"/></joint>
  <joint name="joint3" type="revolute"><parent link="link02"/><child link="link03"/><origin xyz="-0.35 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.87979" upper="0" effort="30" velocity="3"/></joint>
  <joint name="joint4" type="revolute"><parent link="link03"/><child link="link04"/><origin xyz="0.218 0 0.057" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.51844" upper="1.51844" effort="30" velocity="3"/></joint>
  <joint name="joint5" type="revolute"><parent link="link04"/><child link="link05"/><origin xyz="0.07 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1.3439" upper="1.3439" effort="30" velocity="3"/></joint>
  <joint name="joint6" type="revolute"><parent link="link05"/><child link="link06"/><origin xyz="0.0492 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.79253" upper="2.79253" effort="30" velocity="3"/></joint>
</robot>

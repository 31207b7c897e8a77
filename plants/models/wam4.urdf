<?xml version="1.0"?>
<!-- The 4-DOF Barrett WAM, base to tool plate. Kinematics and inertias: libbarrett, config/wam4.conf
     ("from inertial specifications Sept 2008"): standard DH alpha = (-pi/2, pi/2, -pi/2, pi/2),
     a = (0, 0, 0.045, -0.045) m, d = (0, 0, 0.55, 0) m, tool plate d = 0.36 m; masses, centres of mass
     and inertias (about the centre of mass) in the DH link frames. Joint ranges: Barrett's published ones.
     A URDF link frame is where its joint's rotation leaves it, so DH frame i is URDF link i times
     Tz(d_i) Tx(a_i) Rx(alpha_i): joint i+1 sits at that offset, and link i's inertial is the DH one
     moved by it (xyz = (a_i, 0, d_i) + Rx(alpha_i) com_i, rpy = (alpha_i, 0, 0)). -->
<robot name="wam4">
  <link name="wam/base"/>
  <link name="wam/link1">
    <inertial>
      <origin xyz="-0.00443 -0.00066 -0.12189" rpy="-1.5707963267948966 0 0"/>
      <mass value="10.7677"/>
      <inertia ixx="0.13488033" ixy="-0.00213041" ixz="-0.00012485" iyy="0.11328369" iyz="0.00068555" izz="0.0904633"/>
    </inertial>
  </link>
  <link name="wam/link2">
    <inertial>
      <origin xyz="-0.00237 -0.01542 0.03106" rpy="1.5707963267948966 0 0"/>
      <mass value="3.8749"/>
      <inertia ixx="0.02140958" ixy="0.00027172" ixz="2.461e-05" iyy="0.01377875" iyz="-0.0018192" izz="0.01558906"/>
    </inertial>
  </link>
  <link name="wam/link3">
    <inertial>
      <origin xyz="0.00674 3e-05 0.34249" rpy="-1.5707963267948966 0 0"/>
      <mass value="1.8023"/>
      <inertia ixx="0.05911077" ixy="-0.00249612" ixz="7.38e-06" iyy="0.0032455" iyz="-1.767e-05" izz="0.05927043"/>
    </inertial>
  </link>
  <link name="wam/link4">
    <inertial>
      <origin xyz="-0.03405 -0.14054 -3e-05" rpy="1.5707963267948966 0 0"/>
      <mass value="1.0651"/>
      <inertia ixx="0.01848577" ixy="2.19e-06" ixz="-0.00160868" iyy="0.01891658" iyz="5.15e-06" izz="0.00197517"/>
    </inertial>
  </link>
  <link name="wam/tool"/>
  <joint name="wam/j1" type="revolute">
    <parent link="wam/base"/>
    <child link="wam/link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="2"/>
  </joint>
  <joint name="wam/j2" type="revolute">
    <parent link="wam/link1"/>
    <child link="wam/link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="2"/>
  </joint>
  <joint name="wam/j3" type="revolute">
    <parent link="wam/link2"/>
    <child link="wam/link3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="30" velocity="2"/>
  </joint>
  <joint name="wam/j4" type="revolute">
    <parent link="wam/link3"/>
    <child link="wam/link4"/>
    <origin xyz="0.045 0 0.55" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.9" upper="3.1" effort="30" velocity="2"/>
  </joint>
  <joint name="wam/tool_plate" type="fixed">
    <parent link="wam/link4"/>
    <child link="wam/tool"/>
    <origin xyz="-0.045 -0.36 0" rpy="1.5707963267948966 0 0"/>
  </joint>
</robot>

<?xml version="1.0"?>
<!-- A 3-DOF desktop haptic device of the Touch / Phantom Omni kind: base yaw, shoulder pitch, elbow
     pitch, two 133.35 mm links (5.25 in, the published link lengths) ending at the gimbal's centre.
     The vendor publishes no inertias: these are ESTIMATES (a turret carrying two motors as a
     0.3 kg cylinder of 40 mm radius; the links as thin tubes of 35 g and, with the gimbal, 50 g),
     enough for a master whose dynamics the laws model, not an identified device. The elbow angle
     is relative to the upper arm (a serial chain), not to the ground as the device's own
     parallelogram reports it. Joint ranges are approximate. -->
<robot name="touch3">
  <link name="touch/base"/>
  <link name="touch/turret">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00016" ixy="0" ixz="0" iyy="0.00016" iyz="0" izz="0.00024"/>
    </inertial>
  </link>
  <link name="touch/upper_arm">
    <inertial>
      <origin xyz="0.066675 0 0" rpy="0 0 0"/>
      <mass value="0.035"/>
      <inertia ixx="0.0000001" ixy="0" ixz="0" iyy="0.0000519" iyz="0" izz="0.0000519"/>
    </inertial>
  </link>
  <link name="touch/forearm">
    <inertial>
      <origin xyz="0.09 0 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.0000002" ixy="0" ixz="0" iyy="0.000074" iyz="0" izz="0.000074"/>
    </inertial>
  </link>
  <link name="touch/gimbal"/>
  <joint name="touch/yaw" type="revolute">
    <parent link="touch/base"/>
    <child link="touch/turret"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.98" upper="0.98" effort="0.35" velocity="10"/>
  </joint>
  <joint name="touch/shoulder" type="revolute">
    <parent link="touch/turret"/>
    <child link="touch/upper_arm"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.5" upper="1.75" effort="0.35" velocity="10"/>
  </joint>
  <joint name="touch/elbow" type="revolute">
    <parent link="touch/upper_arm"/>
    <child link="touch/forearm"/>
    <origin xyz="0.13335 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="-0.2" effort="0.35" velocity="10"/>
  </joint>
  <joint name="touch/gimbal_centre" type="fixed">
    <parent link="touch/forearm"/>
    <child link="touch/gimbal"/>
    <origin xyz="0.13335 0 0" rpy="0 0 0"/>
  </joint>
</robot>

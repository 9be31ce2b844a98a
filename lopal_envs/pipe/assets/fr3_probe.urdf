<?xml version="1.0" ?>
<!-- Franka Research 3 arm with a pipe-inspection probe and a wrist handle (LOPAL PipeTrace-v0).
     Kinematic chain and meshes: the Franka Panda of pybullet_data (franka_panda/panda.urdf);
     FR3 and Panda share the kinematic chain (same DH parameters).
     Masses, centres of mass and inertia tensors of links 1-7: the FR3's, as in MuJoCo
     Menagerie's franka_fr3/fr3.xml (derived from Franka Robotics' franka_description, with the
     inertias balanced so that every tensor is physically valid, which PyBullet requires; its
     principal axes and moments are written here as tensors in the link frame). The joints'
     reflected rotor inertia is not in this file: lopal_envs.pipe.robot adds it (ROTOR_INERTIA).
     Joint position, velocity and torque limits: Franka Robotics, "Control parameters",
     section "Limits for Franka Research 3" (also mirrored in libfranka).
     Mesh file names are relative to pybullet_data/franka_panda; lopal_envs.pipe.robot sets
     PyBullet's search path there, so no mesh is copied into this package.
     No gripper: the flange (fr3_link8) carries
       - fr3_handle, through the fixed joint fr3_ft_sensor_joint (the wrist force-torque sensor):
         the user grasps and pushes here, so the sensor measures the user wrench alone;
       - fr3_probe, through the fixed joint fr3_probe_joint: a 12 cm rod with a rounded tip;
       - fr3_probe_tip, the centre of the tip sphere (the pose the env reports). -->
<robot name="fr3_probe">
  <material name="fr3_white"><color rgba="0.95 0.95 0.95 1"/></material>
  <material name="probe_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="handle_black"><color rgba="0.1 0.1 0.1 1"/></material>
  <link name="fr3_link0">
    <inertial><origin rpy="0 0 0" xyz="0 0 0.05"/><mass value="2.9"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
    <visual><geometry><mesh filename="meshes/collision/link0.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link0.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint1" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.333"/>
    <parent link="fr3_link0"/><child link="fr3_link1"/><axis xyz="0 0 1"/>
    <limit effort="87" lower="-2.7437" upper="2.7437" velocity="2.62"/>
  </joint>
  <link name="fr3_link1">
    <inertial><origin rpy="0 0 0" xyz="4.128e-07 -0.0181251 -0.0386036"/><mass value="2.92747"/><inertia ixx="0.0239273" ixy="1.33173e-05" ixz="-0.000114051" iyy="0.0224821" iyz="-0.00199503" izz="0.0063501"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link1.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link1.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint2" type="revolute">
    <origin rpy="-1.57079632679 0 0" xyz="0 0 0"/>
    <parent link="fr3_link1"/><child link="fr3_link2"/><axis xyz="0 0 1"/>
    <limit effort="87" lower="-1.7837" upper="1.7837" velocity="2.62"/>
  </joint>
  <link name="fr3_link2">
    <inertial><origin rpy="0 0 0" xyz="0.00318289 -0.0743222 0.00881461"/><mass value="2.93554"/><inertia ixx="0.0419389" ixy="0.000202601" ixz="0.00407778" iyy="0.0251452" iyz="-0.00422523" izz="0.0617021"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link2.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link2.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint3" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0 -0.316 0"/>
    <parent link="fr3_link2"/><child link="fr3_link3"/><axis xyz="0 0 1"/>
    <limit effort="87" lower="-2.9007" upper="2.9007" velocity="2.62"/>
  </joint>
  <link name="fr3_link3">
    <inertial><origin rpy="0 0 0" xyz="0.0407016 -0.00482006 -0.0289731"/><mass value="2.2449"/><inertia ixx="0.0241014" ixy="0.00240468" ixz="-0.00285627" iyy="0.0197405" iyz="-0.00210421" izz="0.0190445"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link3.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link3.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint4" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0.0825 0 0"/>
    <parent link="fr3_link3"/><child link="fr3_link4"/><axis xyz="0 0 1"/>
    <limit effort="87" lower="-3.0421" upper="-0.1518" velocity="2.62"/>
  </joint>
  <link name="fr3_link4">
    <inertial><origin rpy="0 0 0" xyz="-0.0459101 0.0630493 -0.00851879"/><mass value="2.6156"/><inertia ixx="0.03453" ixy="0.0132255" ixz="0.0101514" iyy="0.0288817" iyz="-0.000976307" izz="0.0412547"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link4.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link4.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint5" type="revolute">
    <origin rpy="-1.57079632679 0 0" xyz="-0.0825 0.384 0"/>
    <parent link="fr3_link4"/><child link="fr3_link5"/><axis xyz="0 0 1"/>
    <limit effort="12" lower="-2.8065" upper="2.8065" velocity="5.26"/>
  </joint>
  <link name="fr3_link5">
    <inertial><origin rpy="0 0 0" xyz="-0.00160396 0.0292536 -0.0972966"/><mass value="2.32712"/><inertia ixx="0.0516103" ixy="-0.00571518" ixz="-0.00356732" iyy="0.0478773" iyz="0.010674" izz="0.0164237"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link5.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link5.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint6" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0 0 0"/>
    <parent link="fr3_link5"/><child link="fr3_link6"/><axis xyz="0 0 1"/>
    <limit effort="12" lower="0.5445" upper="4.5169" velocity="4.18"/>
  </joint>
  <link name="fr3_link6">
    <inertial><origin rpy="0 0 0" xyz="0.0597131 -0.0410295 -0.0101693"/><mass value="1.81704"/><inertia ixx="0.00541232" ixy="0.00619345" ixz="0.00142192" iyy="0.0140583" iyz="-0.00131407" izz="0.0160808"/></inertial>
    <visual><geometry><mesh filename="meshes/visual/link6.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link6.obj"/></geometry></collision>
  </link>
  <joint name="fr3_joint7" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0.088 0 0"/>
    <parent link="fr3_link6"/><child link="fr3_link7"/><axis xyz="0 0 1"/>
    <limit effort="12" lower="-3.0159" upper="3.0159" velocity="5.26"/>
  </joint>
  <link name="fr3_link7">
    <inertial><origin rpy="0 0 0" xyz="0.00452258 0.00862619 -0.0161633"/><mass value="0.627143"/><inertia ixx="0.000210924" ixy="-2.4333e-05" ixz="4.56448e-05" iyy="0.000177186" iyz="8.74408e-05" izz="5.9932e-05"/></inertial>
    <visual><geometry><mesh filename="meshes/collision/link7.obj"/></geometry><material name="fr3_white"/></visual>
    <collision><geometry><mesh filename="meshes/collision/link7.obj"/></geometry></collision>
  </link>
  <link name="fr3_link8">
    <inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="fr3_joint8" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.107"/><parent link="fr3_link7"/><child link="fr3_link8"/>
  </joint>
  <link name="fr3_handle">
    <inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><cylinder radius="0.035" length="0.03"/></geometry><material name="handle_black"/></visual>
  </link>
  <joint name="fr3_ft_sensor_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.015"/><parent link="fr3_link8"/><child link="fr3_handle"/>
  </joint>
  <link name="fr3_probe">
    <inertial><origin rpy="0 0 0" xyz="0 0 0.06"/><mass value="0.15"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.00001"/></inertial>
    <visual><origin rpy="0 0 0" xyz="0 0 0.06"/><geometry><cylinder radius="0.006" length="0.12"/></geometry><material name="probe_grey"/></visual>
    <visual><origin rpy="0 0 0" xyz="0 0 0.12"/><geometry><sphere radius="0.008"/></geometry><material name="probe_grey"/></visual>
    <collision><origin rpy="0 0 0" xyz="0 0 0.06"/><geometry><cylinder radius="0.006" length="0.12"/></geometry></collision>
    <collision><origin rpy="0 0 0" xyz="0 0 0.12"/><geometry><sphere radius="0.008"/></geometry></collision>
  </link>
  <joint name="fr3_probe_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.03"/><parent link="fr3_link8"/><child link="fr3_probe"/>
  </joint>
  <link name="fr3_probe_tip">
    <inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="fr3_probe_tip_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.12"/><parent link="fr3_probe"/><child link="fr3_probe_tip"/>
  </joint>
</robot>

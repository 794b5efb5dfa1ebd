"""The simulated arm's model: the KUKA iiwa 7-DoF (`kuka_iiwa/model.urdf` from pybullet_data,
fixed base at the origin) extended with the wrist F/T sensor, the sponge and the contact point,
and the joint and link indices the scene (hapticlog.robots.sim.scene) drives and reads.

The URDF is extended at load time (written to a temporary file, meshes pointed at pybullet_data)
with two links on the flange, 0.045 m beyond `lbr_iiwa_link_7` (the flange face):

- `sponge`: a 0.10 x 0.07 x 0.04 m box of 0.05 kg, attached by the fixed joint `ft_sensor` whose
  frame is the flange face. `enableJointForceTorqueSensor` on that joint is the 6-axis F/T
  sensor, mounted between flange and sponge as on the real arm.
- `tcp`: a massless-in-effect marker link at the centre of the sponge's bottom (contact) face; it
  is the end-effector point for IK and for the measured position.

A URDF link rather than a `createConstraint` was chosen because a fixed URDF joint is part of the
Featherstone multibody (exact, no constraint drift, no extra solver row to tune) and its reaction
wrench is what `enableJointForceTorqueSensor` reports. Pure pybullet (no torch, no lerobot).
"""

from __future__ import annotations

import os
import tempfile

import pybullet_data

from hapticlog.robots.sim.bullet import pybullet as p  # without its banner

SPONGE_SIZE = (0.10, 0.07, 0.04)
SPONGE_MASS = 0.05
FLANGE_OFFSET = 0.045  # lbr_iiwa_link_7 frame to flange face, along the link's z axis
N_ARM_JOINTS = 7
FT_JOINT = 7  # index of the `ft_sensor` joint (= sponge link index)
TCP_LINK = 8


def _robot_urdf() -> str:
    data = pybullet_data.getDataPath()
    with open(os.path.join(data, "kuka_iiwa", "model.urdf")) as f:
        src = f.read()
    # The arm's collision meshes stay (masked out below): PyBullet derives link inertia from them
    # unless URDF_USE_INERTIA_FROM_FILE is set, and the servo/friction behaviour here is tuned on it.
    src = src.replace('filename="meshes/', f'filename="{os.path.join(data, "kuka_iiwa", "meshes")}/')
    sx, sy, sz = SPONGE_SIZE
    m = SPONGE_MASS
    ixx, iyy, izz = m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12
    extra = f"""
  <joint name="ft_sensor" type="fixed">
    <parent link="lbr_iiwa_link_7"/><child link="sponge"/>
    <origin xyz="0 0 {FLANGE_OFFSET}" rpy="0 0 0"/>
  </joint>
  <link name="sponge">
    <inertial><origin xyz="0 0 {sz / 2}"/><mass value="{m}"/>
      <inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {sz / 2}"/><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>
    <visual><origin xyz="0 0 {sz / 2}"/><geometry><box size="{sx} {sy} {sz}"/></geometry>
      <material name="sponge_yellow"><color rgba="0.95 0.85 0.2 1"/></material></visual>
  </link>
  <joint name="tcp_joint" type="fixed">
    <parent link="sponge"/><child link="tcp"/><origin xyz="0 0 {sz}" rpy="0 0 0"/>
  </joint>
  <link name="tcp">
    <inertial><mass value="0.001"/><inertia ixx="1e-8" iyy="1e-8" izz="1e-8" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
</robot>"""
    return src.replace("</robot>", extra)


def load_robot(client: int) -> int:
    """The extended iiwa loaded into PyBullet client `client` (fixed base); its body id."""
    fd, path = tempfile.mkstemp(suffix=".urdf", prefix="hapticlog_iiwa_")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_robot_urdf())
        body: int = p.loadURDF(path, useFixedBase=True, physicsClientId=client)
        return body
    finally:
        os.unlink(path)

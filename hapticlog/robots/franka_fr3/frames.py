"""franka_fr3's frames: between franky's end-effector frame and the sponge's contact face (the point
hapticlog's actions and observations name, `tool_offset` beyond it along its z axis, held face
down), and a wrist F/T sensor's axes rotated into the arm's base frame (hapticlog's world)."""

from __future__ import annotations

import math

import numpy as np

# The face-down orientation: 180 degrees about x (franky's quaternions are x, y, z, w), the pose
# franky-sim's FR3 starts in, with the hand's z axis pointing at the table.
FACE_DOWN = (1.0, 0.0, 0.0, 0.0)


def rotation(quaternion) -> np.ndarray:
    """The rotation matrix of a unit quaternion in franky's order (x, y, z, w: scipy's too)."""
    from scipy.spatial.transform import Rotation  # inside for start-up time: only a connected arm needs it

    return Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()


def face_position(ee_translation: np.ndarray, quaternion, tool_offset: float) -> np.ndarray:
    """The sponge face's position: the end-effector frame's z axis in the base frame, times the offset."""
    return ee_translation + tool_offset * rotation(quaternion)[:, 2]


def ee_pose(face: np.ndarray, tool_offset: float):
    """franky's end-effector pose (an Affine) that puts the face at `face`, face down."""
    import franky  # inside, as everywhere in the driver: franky only where an arm is driven

    down = np.array([0.0, 0.0, -1.0])  # FACE_DOWN's z axis
    return franky.Affine((face - tool_offset * down).tolist(), list(FACE_DOWN))


def sensor_to_base(quaternion, yaw_deg: float) -> np.ndarray:
    """The rotation from a wrist F/T sensor's axes, mounted `yaw_deg` about the end-effector's z axis,
    into the base frame, at the end-effector orientation `quaternion`."""
    yaw = math.radians(yaw_deg)
    sensor_to_ee = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]])
    return rotation(quaternion) @ sensor_to_ee

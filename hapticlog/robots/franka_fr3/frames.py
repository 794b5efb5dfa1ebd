"""franka_fr3's frames: between franky's end-effector frame and the sponge's contact face (the point
hapticlog's actions and observations name, `tool_offset` beyond it along its z axis, held face
down), and a wrist F/T sensor's axes rotated into the arm's base frame (hapticlog's world)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import franky

# The face-down orientation: 180 degrees about x (franky's quaternions are x, y, z, w), the pose
# franky-sim's FR3 starts in, with the hand's z axis pointing at the table.
FACE_DOWN = (1.0, 0.0, 0.0, 0.0)


def rotation(quaternion: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The rotation matrix of a unit quaternion in franky's order (x, y, z, w: scipy's too)."""
    from scipy.spatial.transform import Rotation  # inside for start-up time: only a connected arm needs it

    matrix: npt.NDArray[np.float64] = Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()
    return matrix


def face_position(
    ee_translation: npt.NDArray[np.float64], quaternion: npt.ArrayLike, tool_offset: float
) -> npt.NDArray[np.float64]:
    """The sponge face's position: the end-effector frame's z axis in the base frame, times the offset."""
    return ee_translation + tool_offset * rotation(quaternion)[:, 2]


def ee_pose(face: npt.NDArray[np.float64], tool_offset: float) -> franky.Affine:
    """franky's end-effector pose (an Affine) that puts the face at `face`, face down."""
    import franky  # inside, as everywhere in the driver: franky only where an arm is driven

    down = np.array([0.0, 0.0, -1.0])  # FACE_DOWN's z axis
    return franky.Affine((face - tool_offset * down).tolist(), list(FACE_DOWN))


def sensor_to_base(quaternion: npt.ArrayLike, yaw_deg: float) -> npt.NDArray[np.float64]:
    """The rotation from a wrist F/T sensor's axes, mounted `yaw_deg` about the end-effector's z axis,
    into the base frame, at the end-effector orientation `quaternion`."""
    yaw = math.radians(yaw_deg)
    sensor_to_ee = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]])
    rot: npt.NDArray[np.float64] = rotation(quaternion) @ sensor_to_ee
    return rot

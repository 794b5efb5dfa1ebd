"""The wrench into world axes on import: a wrist F/T sensor publishes in its own frame, which
turns with the tool, while hapticlog datasets are world-aligned (+z the table normal).

With the sensor's mounting transform on the tool (`/tf_static` in the bag: the transform whose
child is the wrench's frame_id; else `--sensor-to-tool x,y,z,qx,qy,qz,qw`) and the tool's
orientation from the pose topic, each wrench sample (f_s, tau_s) becomes

    f_world  = R_wt(t) R_ts f_s              tau_world = R_wt(t) R_ts tau_s

so force and torque are in world axes, the torque still about the sensor's origin: that is the
reference point of every hapticlog dataset (the sim's and the lab scene's sensor sits on the
flange face and reports the torque about it, docs/simulation.md), so an imported bag and a
recorded episode mean the same torque. Moving it to the tool point (the pose's position, the
sponge face 4 cm below the flange in the sim) would add p x f, a 4 cm lever arm the recorded
data does not have. The mount's translation is therefore only recorded, not applied. R_wt(t) is
the pose orientation slerped to the wrench sample's own stamp (scipy's Slerp), before the
wrench is resampled.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError
from hapticlog.mcap.messages import QUATERNION_TOLERANCE

SENSOR_TO_TOOL_FLAG = "--sensor-to-tool"


@dataclasses.dataclass(frozen=True)
class Mount:
    """Where the sensor frame `child` sits in the tool frame `parent`: x_tool = R(quat) x_s + xyz."""

    xyz: tuple[float, ...]  # (x, y, z)
    quat: tuple[float, float, float, float]  # x, y, z, w
    parent: str
    child: str
    source: str  # "/tf_static" or "--sensor-to-tool"

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def unit_quaternion(q: npt.ArrayLike, what: str) -> tuple[float, float, float, float]:
    q = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(q).all() or abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise HapticlogError(f"{what} quaternion {q.tolist()} is not a unit quaternion (norm {norm:.4g})")
    x, y, z, w = (q / norm).tolist()
    return x, y, z, w


def parse_sensor_to_tool(text: str, sensor_frame: str) -> Mount:
    """`x,y,z,qx,qy,qz,qw` (metres, unit quaternion) as the mount of the sensor on the tool."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        values = []
    if len(values) != 7 or not np.isfinite(values).all():
        raise HapticlogError(
            f"{SENSOR_TO_TOOL_FLAG} takes 7 numbers x,y,z,qx,qy,qz,qw (metres, unit quaternion), got {text!r}"
        )
    x, y, z = values[:3]
    return Mount((x, y, z), unit_quaternion(values[3:], SENSOR_TO_TOOL_FLAG), "tool", sensor_frame, SENSOR_TO_TOOL_FLAG)


def mount_from_tf_static(
    transforms: Sequence[tuple[str, str, Sequence[float], Sequence[float]]], sensor_frame: str, topic: str
) -> Mount | None:
    """The /tf_static transform (parent, child, xyz, quat) whose child is the sensor frame."""
    found = {(p, tuple(xyz), tuple(q)) for p, c, xyz, q in transforms if c == sensor_frame}
    if not found:
        return None
    if len(found) > 1:
        raise HapticlogError(f"{topic} holds {len(found)} different transforms to {sensor_frame!r}; keep one")
    ((parent, xyz, quat),) = found
    return Mount(
        xyz, unit_quaternion(quat, f"the {topic} transform {parent!r} -> {sensor_frame!r}"), parent, sensor_frame, topic
    )


def wrench_to_world(
    t_ns: npt.NDArray[np.int64],
    wrench: npt.NDArray[np.float64],
    pose_t_ns: npt.NDArray[np.int64],
    pose_quat: npt.NDArray[np.float64],
    mount: Mount,
) -> npt.NDArray[np.float64]:
    """(N, 6) wrench samples in the sensor frame at `t_ns` -> world axes, torque still about the
    sensor origin (module doc). `pose_quat` (M, 4) x, y, z, w at `pose_t_ns`, sorted."""
    from scipy.spatial.transform import Rotation, Slerp

    norms = np.linalg.norm(pose_quat, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_TOLERANCE)
    if len(bad):
        raise HapticlogError(
            f"the pose orientation at {int(pose_t_ns[bad[0]])} ns is not a unit quaternion ({pose_quat[bad[0]].tolist()}), "
            "so the wrench cannot be rotated into world axes"
        )
    if len(pose_t_ns) == 1:
        r_wt = Rotation.from_quat(np.repeat(pose_quat, len(t_ns), axis=0))
    else:
        # outside the pose's time span the sample is dropped by the resampling anyway: clamp
        t = np.clip(t_ns, pose_t_ns[0], pose_t_ns[-1]).astype(np.float64)
        r_wt = Slerp(pose_t_ns.astype(np.float64), Rotation.from_quat(pose_quat))(t)
    r_ws = r_wt * Rotation.from_quat(mount.quat)
    return np.concatenate([r_ws.apply(wrench[:, :3]), r_ws.apply(wrench[:, 3:])], axis=1)

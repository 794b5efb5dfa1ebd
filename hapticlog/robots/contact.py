"""Steps 1-2 of the exploration (hapticlog.record.exploration; not recorded): reset or go home,
then find first contact by descending at the press speed. They live among the robots because a
robot also runs them on connect: `--robot.start=contact` (pybullet_iiwa) puts the sponge in contact
before LeRobot's loop records its first frame."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import cast

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS, xyz, xyz_action
from hapticlog.errors import HapticlogError
from hapticlog.robots.protocol import OBSERVATION_NAMES, ArmRobot, HomingRobot, SimulatedRobot, is_a

PRESS_SPEED = 0.01  # m/s, normal direction
CONTACT_THRESHOLD_N = 0.2
MAX_SEARCH_M = 0.02

_DT = 1.0 / FPS
_FZ = OBSERVATION_NAMES.index("fz")

# One control period: command the position target, then measure; returns the position sent (x, y,
# z) and the observation's values in OBSERVATION_NAMES' order.
F64 = npt.NDArray[np.float64]
Frame = Callable[[F64], tuple[Sequence[float], Sequence[float]]]


def robot_frame(robot: ArmRobot) -> Frame:
    """The control period of any robot: `send_action`, then `get_observation`."""

    def frame(target: F64) -> tuple[Sequence[float], Sequence[float]]:
        sent = robot.send_action(xyz_action(target))
        obs = robot.get_observation()
        return (sent["x"], sent["y"], sent["z"]), [obs[k] for k in OBSERVATION_NAMES]

    return frame


def _first_contact(frame: Frame, target: F64, dz: float) -> float:
    """Descend `target` in place until fz exceeds the threshold; return that target height."""
    for _ in range(round(MAX_SEARCH_M / dz)):
        target[2] -= dz
        if frame(target)[1][_FZ] > CONTACT_THRESHOLD_N:
            return float(target[2])
    raise HapticlogError(
        f"no contact within {MAX_SEARCH_M * 1000:.0f} mm of descent (normal force stayed below "
        f"{CONTACT_THRESHOLD_N} N); is the table there and the sensor tared?"
    )


def start_exploration(robot: ArmRobot, frame: Frame | None = None) -> tuple[F64, float]:
    """Steps 1-2 (not recorded): reset if the robot can, then find first contact (or take the start
    pose, for a robot whose `exploration_start` is "approach"). Returns (target, z_contact): the
    commanded target the press starts from, and the contact height. `frame`: the robot's control
    period (default `robot_frame(robot)`)."""
    if is_a(robot, SimulatedRobot):
        cast(SimulatedRobot, robot).reset_to_home()  # is_a looks through a pacing proxy: no isinstance narrowing
    elif is_a(robot, HomingRobot):  # a real arm: to its start pose over the sponge, tared in free air
        cast(HomingRobot, robot).go_home()
        cast(HomingRobot, robot).tare()
    target = xyz(robot.get_observation())
    if getattr(robot, "exploration_start", "contact") == "approach":
        # The robot's protocol starts the press at its fixed approach height (hapticlog.robots.lab): where
        # the surface really is shows in the recording instead of being removed by detection.
        return target, float(target[2])
    return target, _first_contact(frame or robot_frame(robot), target, PRESS_SPEED * _DT)

"""Steps 1-2 of the exploration (hapticlog.record.exploration; not recorded): reset or go home,
then find first contact by descending at the press speed. They live among the robots because a
robot also runs them on connect: `--robot.start=contact` (pybullet_iiwa) puts the sponge in contact
before LeRobot's loop records its first frame."""

from __future__ import annotations

from typing import cast

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS, xyz, xyz_action
from hapticlog.errors import HapticlogError
from hapticlog.robots.protocol import ArmRobot, HomingRobot, SimulatedRobot, is_a

PRESS_SPEED = 0.01  # m/s, normal direction
CONTACT_THRESHOLD_N = 0.2
MAX_SEARCH_M = 0.02

_DT = 1.0 / FPS


def _first_contact(robot: ArmRobot, target: npt.NDArray[np.float64], dz: float) -> float:
    """Descend `target` in place until fz exceeds the threshold; return that target height."""
    for _ in range(round(MAX_SEARCH_M / dz)):
        target[2] -= dz
        robot.send_action(xyz_action(target))
        if robot.get_observation()["fz"] > CONTACT_THRESHOLD_N:
            return float(target[2])
    raise HapticlogError(
        f"no contact within {MAX_SEARCH_M * 1000:.0f} mm of descent (normal force stayed below "
        f"{CONTACT_THRESHOLD_N} N); is the table there and the sensor tared?"
    )


def start_exploration(robot: ArmRobot) -> tuple[npt.NDArray[np.float64], float]:
    """Steps 1-2 (not recorded): reset if the robot can, then find first contact (or take the start
    pose, for a robot whose `exploration_start` is "approach"). Returns (target, z_contact): the
    commanded target the press starts from, and the contact height."""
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
    return target, _first_contact(robot, target, PRESS_SPEED * _DT)

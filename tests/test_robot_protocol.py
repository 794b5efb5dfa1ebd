"""hapticlog.robots.protocol: what hapticlog needs of a robot, checked by isinstance, through the
pacing proxy, and refused in one line where a robot lacks it."""

from __future__ import annotations

import pytest

from hapticlog.errors import HapticlogError
from hapticlog.robots.pacing import PacedRobot
from hapticlog.robots.protocol import ArmRobot, KinaestheticRobot, SimulatedRobot, is_a


class PositionOnlyArm:
    """A robot with position control and a wrist sensor but no gravity-compensation mode."""

    name = "position_only"

    def __init__(self):
        self.connected = False

    @property
    def is_connected(self) -> bool:
        return self.connected

    def connect(self, calibrate: bool = True) -> None:
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def get_observation(self) -> dict:
        return dict.fromkeys(("x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"), 0.0)

    def send_action(self, action: dict) -> dict:
        return action


def test_hapticlogs_robots_state_what_they_provide():
    from hapticlog.robots import LabIiwa, LabIiwaConfig, PyBulletIiwa, PyBulletIiwaConfig

    for robot in (PyBulletIiwa(PyBulletIiwaConfig()), LabIiwa(LabIiwaConfig())):
        assert isinstance(robot, SimulatedRobot) and isinstance(robot, KinaestheticRobot), robot
        # the check never touches a property (the unconnected arm's table_height would raise)
        assert not robot.is_connected
        assert is_a(PacedRobot(robot), SimulatedRobot)
    arm = PositionOnlyArm()
    assert isinstance(arm, ArmRobot) and not is_a(arm, KinaestheticRobot) and not is_a(PacedRobot(arm), SimulatedRobot)
    assert not isinstance(object(), ArmRobot)


def test_a_robot_without_kinaesthetic_mode_is_refused_before_anything_is_written(tmp_path):
    from hapticlog.record.demos import record_demos
    from hapticlog.sponges import GRID

    arm = PositionOnlyArm()
    with pytest.raises(HapticlogError, match="no kinaesthetic"):
        record_demos(tmp_path / "demos", [GRID["k1-f1"]], robot=arm)
    assert not arm.connected and not (tmp_path / "demos").exists()

"""Robots hapticlog drives (the pipeline's lowest stage above the shared leaves): the simulated
KUKA iiwa and its PyBullet scene (sim/), the lab iiwa's domain models (lab/: sensor, material,
bench variability, scene), their LeRobot robot types `pybullet_iiwa` and `lab_iiwa`, the real Franka
FR3 through franky (`franka_fr3`), the factory
that makes any robot from a spec, real-time pacing, and the display check for GUI windows.

LeRobot's plugin discovery (`--robot.discover_packages_path=hapticlog.robots`) imports this package
and each module in it, and `make_device_from_device_class` looks the robot classes up here, so the
robot types are attributes of this package. They load lazily: lerobot.robots imports torch, which
recording, viewing and MCAP import/export never need.
"""

import importlib
from typing import Any

_LAZY = {
    "FrankaFR3": "hapticlog.robots.franka_fr3",
    "FrankaFR3Config": "hapticlog.robots.franka_fr3",
    "LabIiwa": "hapticlog.robots.lab_iiwa",
    "LabIiwaConfig": "hapticlog.robots.lab_iiwa",
    "PyBulletIiwa": "hapticlog.robots.pybullet_iiwa",
    "PyBulletIiwaConfig": "hapticlog.robots.pybullet_iiwa",
    "make_robot": "hapticlog.robots.factory",
}


def __getattr__(name: str) -> Any:  # the lazily imported attribute, whatever it is
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'hapticlog.robots' has no attribute {name!r}")


__all__ = sorted(_LAZY)

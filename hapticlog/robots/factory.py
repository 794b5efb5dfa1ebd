"""Making a robot: `sim` or any registered LeRobot robot type from its options (`make_robot_from_spec`),
the simulated arm without its LeRobot registration (`make_sim_robot`: lerobot.robots imports torch),
and whether a robot is simulated. LeRobot and the robot types import only when a robot is made.

lerobot 0.6.1's `make_robot_from_config` knows only its built-in types, then falls back to
`make_device_from_device_class`, which finds `PyBulletIiwa` in hapticlog.robots (config class
name minus `Config`, looked up in the config's parent package). `make_robot` states that path
explicitly.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import TYPE_CHECKING, Any

from hapticlog.errors import HapticlogError
from hapticlog.robots.options import config_from_options

if TYPE_CHECKING:
    from lerobot.robots.config import RobotConfig
    from lerobot.robots.robot import Robot

    from hapticlog.robots.sim.arm import SimArm


def make_sim_robot(gui: bool = False) -> SimArm:
    from hapticlog.robots.sim.arm import SimArm, SimArmConfig

    robot = SimArm(SimArmConfig(gui=gui))
    robot.connect()
    return robot


def make_robot(config: RobotConfig) -> Robot:
    """The robot of a config: hapticlog's own types by their module or package (hapticlog.robots.<type>,
    which has `<Name>` beside `<Name>Config`), any other through LeRobot's factory."""
    import sys

    from lerobot.robots.utils import make_robot_from_config

    parts = type(config).__module__.split(".")
    if parts[:2] == ["hapticlog", "robots"] and len(parts) > 2 and parts[2] in _OWN_TYPES:
        own = sys.modules[".".join(parts[:3])]  # the type's module, or its package (franka_fr3/)
        return getattr(own, type(config).__name__.removesuffix("Config"))(config)
    return make_robot_from_config(config)


def register_robot_types() -> None:
    """Robot config types register when their module is imported: import LeRobot's own robot
    packages (skipping those whose hardware SDKs are not installed) and third-party
    `lerobot_robot_*` plugins, as LeRobot's own scripts do."""
    import importlib
    import pkgutil

    import lerobot.robots
    from lerobot.utils.import_utils import register_third_party_plugins

    for module in pkgutil.iter_modules(lerobot.robots.__path__):
        if module.ispkg:
            with contextlib.suppress(Exception):
                importlib.import_module(f"lerobot.robots.{module.name}")
    register_third_party_plugins()


_OWN_TYPES = ("pybullet_iiwa", "lab_iiwa", "franka_fr3")  # LeRobot robot types defined in hapticlog.robots


def make_robot_from_spec(robot: str = "sim", options: dict[str, Any] | None = None, execute: bool = False) -> Robot:
    """`sim` (the PyBullet iiwa) or any registered LeRobot robot config type, with its fields
    (values as given, or strings decoded to each field's type). `execute` (hapticlog's --execute)
    arms a robot whose config has a dry-run switch of its own (`execute`, as franka_fr3's)."""
    from lerobot.robots.config import RobotConfig

    kind = "pybullet_iiwa" if robot == "sim" else robot
    # Importing hapticlog's robot types registers them with RobotConfig: only the one asked for, so a
    # real arm's commands do not load PyBullet (which prints its build line on import).
    import importlib

    for name in _OWN_TYPES if kind not in _OWN_TYPES else (kind,):
        importlib.import_module(f"hapticlog.robots.{name}")
    if kind not in RobotConfig.get_known_choices():
        register_robot_types()
    try:
        config_class = RobotConfig.get_choice_class(kind)
    except KeyError:
        known = ", ".join(sorted(RobotConfig.get_known_choices()))
        raise HapticlogError(f"unknown robot type {robot!r}; known: sim, {known}") from None
    options = dict(options or {})
    if execute and "execute" in {f.name for f in dataclasses.fields(config_class)}:
        options.setdefault("execute", "true")
    config = config_from_options(config_class, options, "--robot-option", f"robot {robot!r}")
    try:
        return make_robot(config)
    except ImportError as err:
        raise HapticlogError(f"robot {robot!r} needs a driver package that is not installed: {err}") from None
    except ValueError as err:  # the config's values checked by the robot (e.g. sponge ranges)
        raise HapticlogError(f"--robot-option: robot {robot!r}: {err}") from None


def is_simulated(robot: object) -> bool:
    from hapticlog.robots.protocol import SimulatedRobot, is_a

    return is_a(robot, SimulatedRobot)

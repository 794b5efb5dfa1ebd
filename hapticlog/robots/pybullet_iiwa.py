"""The simulated KUKA iiwa (hapticlog.robots.sim.arm) registered as the LeRobot robot type `pybullet_iiwa`.

What LeRobot's own loops (lerobot-record, -replay, -teleoperate) need beyond the arm itself, see
docs/lerobot.md: `cameras` (none), the sponge as a command-line option (`--robot.sponge=k1-f1`,
which sets stiffness and frictions) reported with every observation (`stiffness`,
`lateral_friction`, `spinning_friction`: labels stored with the recording, never policy inputs),
and `--robot.start=contact`: connect() leaves the arm where hapticlog's exploration starts (reset,
tare, first contact), so a recording's frame 0 is the press's first frame.
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from lerobot.robots.config import RobotConfig
from lerobot.robots.robot import Robot

from hapticlog.errors import HapticlogError
from hapticlog.robots.contact import start_exploration
from hapticlog.robots.sim.arm import SimArm, SimArmConfig
from hapticlog.sponges import SPONGE_NAMES, Sponge, parse_one_sponge

STARTS = ("home", "contact")

_CONNECTED: weakref.WeakSet[PyBulletIiwa] = weakref.WeakSet()


class SpongeOption(Protocol):
    """The fields apply_sponge_option reads and sets (pybullet_iiwa's and lab_iiwa's configs)."""

    sponge: str | None
    start: str
    stiffness: float
    lateral_friction: float
    spinning_friction: float


def apply_sponge_option(config: SpongeOption) -> None:
    """`config.sponge` (a grid name or `k=..:mu=..`) overrides its stiffness and frictions; `start`
    must be one of STARTS. Shared by the robot configs that LeRobot's command line fills in."""
    if config.start not in STARTS:
        raise HapticlogError(f"--robot.start={config.start!r}: use one of {', '.join(STARTS)}")
    if config.sponge is not None:
        s = parse_one_sponge(config.sponge, "--robot.sponge")
        config.stiffness, config.lateral_friction, config.spinning_friction = (
            s.stiffness,
            s.lateral_friction,
            s.spinning_friction,
        )


def connected_arm() -> PyBulletIiwa:
    """The one simulated arm connected in this process: what a simulated demonstrator's hand holds
    (hapticlog's LeRobot teleoperator feels the wrench through it, as a person's hand would)."""
    arms = [a for a in _CONNECTED if a.is_connected]
    if len(arms) != 1:
        raise HapticlogError(
            f"the simulated demonstrator needs exactly one connected pybullet_iiwa or lab_iiwa arm in this "
            f"process, found {len(arms)}: use it with --robot.type=pybullet_iiwa (or lab_iiwa)"
        )
    return arms[0]


@RobotConfig.register_subclass("pybullet_iiwa")
@dataclasses.dataclass
class PyBulletIiwaConfig(RobotConfig, SimArmConfig):  # type: ignore[misc]  # LeRobot is untyped
    sponge: str | None = None  # a grid name (k1-f1 .. k4-f3) or k=..:mu=..[:spin=..]
    start: str = "home"  # where connect() leaves the arm: home, or contact (the exploration start)

    def __post_init__(self) -> None:  # RobotConfig's does not chain to SimArmConfig's: call both
        RobotConfig.__post_init__(self)
        apply_sponge_option(self)
        SimArmConfig.__post_init__(self)


class PyBulletIiwa(SimArm, Robot):  # type: ignore[misc]  # LeRobot is untyped
    config_class = PyBulletIiwaConfig
    name = "pybullet_iiwa"

    def __init__(self, config: PyBulletIiwaConfig) -> None:
        Robot.__init__(self, config)
        SimArm.__init__(self, config)
        self.cameras: dict[str, Any] = {}  # LeRobot's loops size their image writers by len(robot.cameras)
        self.sponge = Sponge(config.stiffness, config.lateral_friction, config.spinning_friction, name=config.sponge)
        # (target, z_contact) after connect with start=contact
        self.contact_start: tuple[npt.NDArray[np.float64], float] | None = None

    @property
    def observation_features(self) -> dict[str, type]:
        return {**super().observation_features, **dict.fromkeys(SPONGE_NAMES, float)}

    def get_observation(self) -> dict[str, float]:
        obs = super().get_observation()
        obs.update(
            zip(
                SPONGE_NAMES,
                (self.sponge.stiffness, self.sponge.lateral_friction, self.sponge.spinning_friction),
                strict=True,
            )
        )
        return obs

    def set_sponge(self, sponge: Sponge) -> None:
        super().set_sponge(sponge)
        self.sponge = sponge

    def connect(self, calibrate: bool = True) -> None:
        SimArm.connect(self, calibrate)
        self._connected()

    def _connected(self) -> None:
        _CONNECTED.add(self)
        if getattr(self.config, "start", "home") == "contact":
            self.contact_start = start_exploration(self)

    def felt(self) -> dict[str, float]:
        """What a hand on the arm feels now (no time passes): the kinaesthetic follower's input."""
        return self._felt()

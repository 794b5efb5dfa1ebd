"""The simulated KUKA iiwa (hapticlog.robots.sim.arm) registered as the LeRobot robot type `pybullet_iiwa`.

What LeRobot's own loops (lerobot-record, -replay, -teleoperate) need beyond the arm itself, see
docs/lerobot.md: `cameras` (none), the sponge as a command-line option (`--robot.sponge=k1-f1`,
which sets stiffness and frictions) reported with every observation (`stiffness`,
`lateral_friction`, `spinning_friction`: labels stored with the recording, never policy inputs),
and `--robot.start=contact`: connect() leaves the arm where hapticlog's exploration starts (reset,
tare, first contact), so a recording's frame 0 is the press's first frame.

`--robot.max_relative_target` (m per 10 ms action, default 2.5 mm: hapticlog's replay speed limit,
0.25 m/s, for one frame, as franka_fr3's) is the arm's declared step limit, the field LeRobot's own
arms have under that name: a target farther than that from the previous one (after a connect or
reset, from the home position the arm holds) is clipped to it, with a warning, and the clipped
action is returned. hapticlog's recorders keep every step of a recording within it (the lift and
approaches are recorded frames, hapticlog.episode), so `lerobot-replay` of one is never clipped.
`null` (None) sets no limit: the registered study's arm, which ran before the limit existed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import weakref
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from lerobot.robots.config import RobotConfig
from lerobot.robots.robot import Robot

from hapticlog.errors import HapticlogError
from hapticlog.robots.contact import start_exploration
from hapticlog.robots.protocol import action_xyz, clip_step
from hapticlog.robots.sim.arm import SimArm, SimArmConfig
from hapticlog.sponges import SPONGE_NAMES, Sponge, parse_one_sponge

STARTS = ("home", "contact")
# m per 10 ms action: hapticlog's replay speed limit (hapticlog.limits.SafetyLimits.max_speed, 0.25 m/s)
# for one frame, as franka_fr3's; at most the iiwa's hard speed limit for one frame (2.0 m/s: 20 mm)
MAX_RELATIVE_TARGET = 0.0025
MAX_RELATIVE_TARGET_CEILING = 0.02

_log = logging.getLogger(__name__)
_CONNECTED: weakref.WeakSet[PyBulletIiwa] = weakref.WeakSet()


class SpongeOption(Protocol):
    """The fields apply_sponge_option reads and sets (pybullet_iiwa's and lab_iiwa's configs)."""

    sponge: str | None
    start: str
    max_relative_target: float | None
    stiffness: float
    lateral_friction: float
    spinning_friction: float


def apply_sponge_option(config: SpongeOption) -> None:
    """`config.sponge` (a grid name or `k=..:mu=..`) overrides its stiffness and frictions; `start`
    must be one of STARTS. Shared by the robot configs that LeRobot's command line fills in."""
    if config.start not in STARTS:
        raise HapticlogError(f"--robot.start={config.start!r}: use one of {', '.join(STARTS)}")
    step = config.max_relative_target
    if step is not None:
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not math.isfinite(step):
            raise HapticlogError(f"--robot.max_relative_target={step!r}: expected a number of metres per step")
        if not 0 < step <= MAX_RELATIVE_TARGET_CEILING:
            raise HapticlogError(
                f"--robot.max_relative_target={step:g}: expected a step in (0, {MAX_RELATIVE_TARGET_CEILING:g}] m "
                "(the iiwa's hard speed limit, 2.0 m/s, for one 10 ms action), or null for none"
            )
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
    max_relative_target: float | None = MAX_RELATIVE_TARGET  # m per action: a longer step is clipped to it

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
        self._last_target: npt.NDArray[np.float64] | None = None  # the last target sent (None: after connect or reset)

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

    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        """SimArm's, with a step longer than `max_relative_target` clipped to it (module docstring)."""
        limit = getattr(self.config, "max_relative_target", MAX_RELATIVE_TARGET)
        if self.kinaesthetic or limit is None:
            return SimArm.send_action(self, action)  # (a compliant arm refuses it: SimArm says so)
        target = action_xyz(action)
        # after a connect or reset the arm holds its home position: the first step is measured from there
        previous = self.home_position if self._last_target is None else self._last_target
        target, length = clip_step(previous, target, limit)
        if length > limit:
            _log.warning(
                "%s: a step of %.3f mm is longer than max_relative_target (%.3f mm); clipped",
                self.name,
                length * 1000,
                limit * 1000,
            )
        sent = SimArm.send_action(self, dict(zip(("x", "y", "z"), target.tolist(), strict=True)))
        self._last_target = target
        return sent

    def reset_to_home(self) -> None:
        super().reset_to_home()
        self._last_target = None

    def stop_kinaesthetic(self) -> None:
        super().stop_kinaesthetic()  # the arm holds where the hand left it: the next step is from there
        if self.last_kinaesthetic_target is not None:
            self._last_target = self.last_kinaesthetic_target.copy()

    def connect(self, calibrate: bool = True) -> None:
        SimArm.connect(self, calibrate)
        self._last_target = None
        self._connected()

    def _connected(self) -> None:
        _CONNECTED.add(self)
        if getattr(self.config, "start", "home") == "contact":
            self.contact_start = start_exploration(self)

    def felt(self) -> dict[str, float]:
        """What a hand on the arm feels now (no time passes): the kinaesthetic follower's input."""
        return self._felt()

"""hapticlog's demonstration protocol as a LeRobot Teleoperator, so lerobot-record records a
demonstration episode exactly as `hapticlog record demo` does:

    frames 0-399     the paper's exploration (hapticlog.record.exploration: press, lateral), commanded
    frames 400-439   the lift clear of the table, as explore() does after frame 399 (phase transit,
                     hapticlog.episode.LIFT_FRAMES): recorded, so the actions are the whole command
                     history and lerobot-replay never steps farther than the arm's step limit
    frames 440-2439  the simulated demonstrator's 20 s wipe (hapticlog.record.demonstrator), the person
                     moving the compliant arm; its hand position is the action
    frame 2440       the hand holds still: its observation is the one measured after the wipe's last
                     action, then the episode ends (episode_end): 2441 frames

Each get_action() is one 10 ms frame. The hand feels the arm it holds: the demonstrator reads
the wrench of the one simulated arm connected in this process (hapticlog.robots.connected_arm),
which must have been connected with `--robot.start=contact` (reset, tare, first contact, as
explore() starts). The hand is a stiff position source acting through the arm's servo
(hapticlog.robots.sim.arm), so sending its position as an action moves the arm exactly as the arm's
kinaesthetic mode would: hapticlog's recording of the same sponge and seed is reproduced, one
frame later (LeRobot stores the observation read BEFORE each frame's action, hapticlog the one
after it). That is why the episode has one frame more than hapticlog's: hapticlog's reader pairs
LeRobot's observation k+1 with action k (hapticlog.dataset.lerobot_recorded) and reads exactly
`hapticlog record demo`'s 2440 frames (the protocol's 2400 and the lift).

A real arm in gravity-compensation mode fits the same place as a teleoperator whose get_action()
returns the arm's measured position (the person is the controller); see docs/lerobot.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import numpy.typing as npt
from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.teleoperator import Teleoperator

from hapticlog.episode import EXPLORATION_FRAMES, LIFT_FRAMES, POSITION_NAMES, WIPE_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.record.demonstrator import DemonstratorConfig, SimulatedDemonstrator
from hapticlog.record.exploration import advance_exploration, lift_targets
from hapticlog.robots.protocol import NeedsNoCalibration
from hapticlog.robots.pybullet_iiwa import PyBulletIiwa, connected_arm

from .episode_end import end_episode


@TeleoperatorConfig.register_subclass("hapticlog_demonstrator")
@dataclasses.dataclass(kw_only=True)
class HapticlogDemonstratorConfig(TeleoperatorConfig, DemonstratorConfig):  # type: ignore[misc]  # LeRobot is untyped
    """Every hapticlog DemonstratorConfig field is a `--teleop.<field>` option (seed, radius, ...)."""

    explore: bool = True  # command the exploration (frames 0-399) before the wipe


class ExploringOperator(NeedsNoCalibration, Teleoperator):  # type: ignore[misc]  # LeRobot is untyped
    """The episode protocol both hapticlog operators share, one action per recorded frame (the
    operator never moves the arm itself, so the actions are its whole command history): take the
    one connected arm (started at contact), command the exploration (frames 0-399), then
    `_transit_frames` frames of whatever `_transit_target(j)` says (the lift, an approach), the
    2000 wipe frames `_start_wipe` / `_wipe_target(j)` say, `_retreat_frames` frames of
    `_retreat_target(j)`, and one last frame holding still. lerobot-record's episode ends after it
    (episode_end), its observation the one measured after the last commanded action; if its timer
    ends the episode first, it is shorter (record_checks refuses a timer that would)."""

    _retreat_frames = 0

    def __init__(self, config: TeleoperatorConfig) -> None:
        super().__init__(config)
        self.config = config
        self._connected = False
        self._arm: PyBulletIiwa | None = None
        self._frame = 0
        self._target: npt.NDArray[np.float64] = np.full(3, np.nan)  # the contact start, from _take_arm
        self._z_contact = 0.0
        self._lift: list[npt.NDArray[np.float64]] = []
        self._wiping = False

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(POSITION_NAMES, float)

    @property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def arm(self) -> PyBulletIiwa:
        """The arm taken at the first get_action()."""
        if self._arm is None:
            raise HapticlogError(f"{self.name}: no arm yet; the first get_action() takes it")
        return self._arm

    @property
    def _transit_frames(self) -> int:
        """Frames between the exploration and the wipe: the lift (none without the exploration)."""
        return LIFT_FRAMES if self._explores() else 0

    @property
    def last_frame(self) -> int:
        """The number of the episode's last frame (the one holding still)."""
        return EXPLORATION_FRAMES + self._transit_frames + WIPE_FRAMES + self._retreat_frames

    def connect(self, calibrate: bool = True) -> None:
        # The arm is found at the first get_action(): LeRobot connects the teleoperator first.
        self._connected = True

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        self._connected = False
        self._arm = None

    def _take_arm(self) -> None:
        arm = connected_arm()
        if arm.contact_start is None:
            raise HapticlogError(
                f"{self.name}: the arm must start where the exploration starts; pass --robot.start=contact"
            )
        target, self._z_contact = arm.contact_start
        self._arm, self._target = arm, np.array(target, dtype=float)
        self._frame = 0 if self._explores() else EXPLORATION_FRAMES

    def _explores(self) -> bool:
        return True

    def _measured(self) -> npt.NDArray[np.float64]:
        obs = self.arm.get_observation()
        return np.array([obs["x"], obs["y"], obs["z"]])

    def _on_exploration_frame(self, i: int) -> None:
        pass

    def _transit_target(self, j: int) -> npt.ArrayLike:
        """Transit frame j's target: the lift (as hapticlog.record.exploration.explore)."""
        if j == 0:
            self._lift = lift_targets(self._target, self._z_contact)
        return self._lift[j]

    def _start_wipe(self) -> None:
        raise NotImplementedError

    def _wipe_target(self, j: int) -> npt.ArrayLike:
        raise NotImplementedError

    def _retreat_target(self, j: int) -> npt.ArrayLike:
        raise NotImplementedError

    def _on_last_frame(self) -> None:
        pass

    def get_action(self) -> dict[str, float]:
        if self._arm is None:
            self._take_arm()
        i = self._frame
        self._frame += 1
        if 0 < i <= EXPLORATION_FRAMES and self._explores():
            self._on_exploration_frame(i - 1)  # the measurement after exploration frame i-1's action
        wipe = EXPLORATION_FRAMES + self._transit_frames  # the wipe's first frame
        if i < EXPLORATION_FRAMES:
            advance_exploration(self._target, i)
        elif i < wipe:
            self._target = np.asarray(self._transit_target(i - EXPLORATION_FRAMES), dtype=float)
        elif i < wipe + WIPE_FRAMES:
            if not self._wiping:
                self._wiping = True
                self._start_wipe()
            self._target = np.asarray(self._wipe_target(i - wipe), dtype=float)
        elif i < self.last_frame:
            self._target = np.asarray(self._retreat_target(i - wipe - WIPE_FRAMES), dtype=float)
        elif i == self.last_frame:
            self._on_last_frame()  # the target stays: the arm holds still
            end_episode()
        return dict(zip(POSITION_NAMES, self._target.tolist(), strict=True))


class HapticlogDemonstrator(ExploringOperator):
    config_class = HapticlogDemonstratorConfig
    name = "hapticlog_demonstrator"
    config: HapticlogDemonstratorConfig

    def _explores(self) -> bool:
        return self.config.explore

    def _start_wipe(self) -> None:
        obs = self.arm.get_observation()  # measured after the lift's last action
        fields = {f.name: getattr(self.config, f.name) for f in dataclasses.fields(DemonstratorConfig)}
        self._hand = SimulatedDemonstrator(DemonstratorConfig(**fields), (obs["x"], obs["y"], obs["z"]))

    def _wipe_target(self, j: int) -> tuple[float, float, float]:
        return self._hand(self.arm.felt())

"""A trained haptic_lfd policy run on hapticlog's arm inside LeRobot's recording loop
(`lerobot-record --teleop.type=hapticlog_policy --teleop.policy=POL`), docs/lerobot.md.

What `hapticlog replay --policy POL` does, frame by frame in LeRobot's loop, so LeRobot records
it in hapticlog's schema: the policy's side commands the paper's exploration (frames 0-399) and
buffers the wrench measured after each of its frames; then, between recorded frames, the lift,
the motion generated from that wrench (hapticlog.train.inference, the verified checkpoint loader),
hapticlog's safety plan (hapticlog.replay.plan_motion: motion and approach checked against the
limits before anything moves) and the approach; frames 400-2399 play the motion open loop, each
measurement checked by hapticlog's ForceMonitor; a force stop holds and lifts (hapticlog.replay.safety)
and the arm then stays there. After a complete wipe the arm retreats upwards, as hapticlog replay's.
Frame 2400 is the last one recorded: its observation is the one measured after the wipe's last
action (LeRobot stores each frame's observation before its action), checked by the force monitor
before the retreat, so the episode has 2401 frames (episode_end).

Why not lerobot-rollout: in 0.6.1 it hands the policy only a robot's `.pos`/`.vel` features
(rollout/context.py), one frame at a time, so no wrench reaches a haptic_lfd policy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from lerobot.teleoperators.config import TeleoperatorConfig

from hapticlog.episode import EXPLORATION_FRAMES, WRENCH_NAMES
from hapticlog.errors import HapticlogError
from hapticlog.limits import SafetyLimits
from hapticlog.robots.pybullet_iiwa import PyBulletIiwa

from .demonstrator import ExploringOperator


@TeleoperatorConfig.register_subclass("hapticlog_policy")
@dataclasses.dataclass(kw_only=True)
class HapticlogPolicyConfig(TeleoperatorConfig):  # type: ignore[misc]  # LeRobot is untyped
    policy: str = ""  # a trained haptic_lfd checkpoint folder (hapticlog train lfd, lerobot-train)


class HapticlogPolicy(ExploringOperator):
    config_class = HapticlogPolicyConfig
    name = "hapticlog_policy"
    config: HapticlogPolicyConfig

    def __init__(self, config: HapticlogPolicyConfig) -> None:
        if not config.policy:
            raise HapticlogError("hapticlog_policy: pass --teleop.policy=DIR, a trained haptic_lfd checkpoint")
        super().__init__(config)
        self._forces = np.empty((EXPLORATION_FRAMES, len(WRENCH_NAMES)))
        self._stopped = False

    def _on_exploration_frame(self, i: int) -> None:
        obs = self.arm.get_observation()
        self._forces[i] = [obs[k] for k in WRENCH_NAMES]

    def _start_wipe(self) -> None:
        from hapticlog.replay.player import default_limits, plan_motion, policy_motion
        from hapticlog.replay.safety import ForceMonitor, hold_and_lift

        self._lift()
        self._motion = policy_motion(self.config.policy, self._forces)
        self._limits = default_limits(self.arm)
        _, approach = plan_motion(self.arm, self._motion, self._limits)  # SafetyError before moving
        self._monitor = ForceMonitor(self._limits)
        for j, target in enumerate(approach):
            if self._monitor.check(self._send(target), j, "approach") is not None:
                self._stop(hold_and_lift)
                return

    def _stop(self, hold_and_lift: Callable[[PyBulletIiwa, SafetyLimits], object]) -> None:
        hold_and_lift(self.arm, self._limits)
        self._stopped = True
        obs = self.arm.get_observation()
        self._hold = np.array([obs["x"], obs["y"], obs["z"]])

    def _wipe_target(self, i: int) -> npt.NDArray[np.floating[Any]]:
        from hapticlog.replay.safety import hold_and_lift

        if not self._stopped and i > 0 and self._monitor.check(self.arm.get_observation(), i - 1, "playback"):
            self._stop(hold_and_lift)
        return self._hold if self._stopped else self._motion[i]

    def _after_wipe(self) -> None:
        from hapticlog.replay.safety import hold_and_lift

        if not self._stopped:  # the last frame's measurement, then the retreat
            if self._monitor.check(self.arm.get_observation(), len(self._motion) - 1, "playback") is None:
                hold_and_lift(self.arm, dataclasses.replace(self._limits, hold_frames=0))
            else:
                hold_and_lift(self.arm, self._limits)
            obs = self.arm.get_observation()
            self._target = np.array([obs["x"], obs["y"], obs["z"]])

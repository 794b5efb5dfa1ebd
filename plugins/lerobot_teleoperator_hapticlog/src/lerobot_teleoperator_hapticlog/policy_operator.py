"""A trained haptic_lfd policy run on hapticlog's arm inside LeRobot's recording loop
(`lerobot-record --teleop.type=hapticlog_policy --teleop.policy=POL`), docs/lerobot.md.

What `hapticlog replay --policy POL` does, frame by frame in LeRobot's loop, so LeRobot records
it in hapticlog's schema, every commanded position a recorded frame (the operator never moves the
arm itself, so lerobot-replay of the recording sends the whole command history, each step within
the arm's step limit):

    frames 0-399      the paper's exploration, commanded; the wrench measured after each is buffered
    frames 400-439    the lift clear of the sponge (phase transit); at frame 400 the motion is
                      generated from the buffered wrench (hapticlog.train.inference, the verified
                      checkpoint loader) and checked against hapticlog's replay limits on its own
    frames 440-539    the approach to the motion's start (transit), planned and checked with the
                      motion at frame 440 as hapticlog replay plans it (hapticlog.replay.plan_motion,
                      a SafetyError before it moves): a minimum-jerk line from the measured position
                      at half the limits, first holding there to APPROACH_FRAMES (refused if longer)
    frames 540-2539   the motion, open loop, each measurement checked by hapticlog's ForceMonitor
    frames 2540-2739  the retreat (transit, RETREAT_FRAMES): the rise clear, then holding there
    frame 2740        holding still; its observation is the one measured after the last action, and
                      the episode ends (episode_end): 2741 frames

A force stop (approach or motion) plays hapticlog's hold and lift (hapticlog.replay.safety,
`hold_and_lift_targets`) over the next frames, one target each, then holds at its top until the
episode's last frame.

Why not lerobot-rollout: in 0.6.1 it hands the policy only a robot's `.pos`/`.vel` features
(rollout/context.py), one frame at a time, so no wrench reaches a haptic_lfd policy.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import numpy.typing as npt
from lerobot.teleoperators.config import TeleoperatorConfig

from hapticlog.episode import APPROACH_FRAMES, EXPLORATION_FRAMES, LIFT_FRAMES, RETREAT_FRAMES, WRENCH_NAMES
from hapticlog.errors import HapticlogError
from hapticlog.limits import SafetyLimits

from .demonstrator import ExploringOperator

F64 = npt.NDArray[np.float64]
_log = logging.getLogger(__name__)


@TeleoperatorConfig.register_subclass("hapticlog_policy")
@dataclasses.dataclass(kw_only=True)
class HapticlogPolicyConfig(TeleoperatorConfig):  # type: ignore[misc]  # LeRobot is untyped
    policy: str = ""  # a trained haptic_lfd checkpoint folder (hapticlog train lfd, lerobot-train)


class HapticlogPolicy(ExploringOperator):
    config_class = HapticlogPolicyConfig
    name = "hapticlog_policy"
    config: HapticlogPolicyConfig
    _retreat_frames = RETREAT_FRAMES

    def __init__(self, config: HapticlogPolicyConfig) -> None:
        if not config.policy:
            raise HapticlogError("hapticlog_policy: pass --teleop.policy=DIR, a trained haptic_lfd checkpoint")
        super().__init__(config)
        self._forces = np.empty((EXPLORATION_FRAMES, len(WRENCH_NAMES)))
        self._stopped = False
        self._queue: list[F64] = []  # after a force stop: the hold and lift; after the wipe: the retreat

    @property
    def _transit_frames(self) -> int:
        return LIFT_FRAMES + APPROACH_FRAMES

    def _on_exploration_frame(self, i: int) -> None:
        obs = self.arm.get_observation()
        self._forces[i] = [obs[k] for k in WRENCH_NAMES]

    def _generate(self) -> None:
        """Generate the motion and check it on its own before the lift starts."""
        from hapticlog.replay.player import check_motion, default_limits, policy_motion

        self._motion = policy_motion(self.config.policy, self._forces)
        self._limits = default_limits(self.arm)
        check_motion(self.arm, self._motion, self._limits)

    def _plan(self) -> None:
        """After the lift, as hapticlog replay plans it (plan_motion, from the measured position): the
        approach, held first to APPROACH_FRAMES, and the whole plan checked before the approach moves."""
        from hapticlog.replay.player import plan_motion
        from hapticlog.replay.safety import ForceMonitor, SafetyError, hold_and_lift_targets

        start, self._approach = plan_motion(self.arm, self._motion, self._limits, approach_frames=APPROACH_FRAMES)
        if len(self._approach) > APPROACH_FRAMES:
            gap = float(np.linalg.norm(self._motion[0] - start))
            raise SafetyError(
                f"the policy's motion starts {gap * 1000:.0f} mm from the lifted arm, farther than the recorded "
                f"approach ({APPROACH_FRAMES} frames, {APPROACH_FRAMES / 100:g} s at half the speed and acceleration "
                f"limits) goes; play it with `hapticlog replay --policy`, whose approach takes as long as it needs"
            )
        if len(hold_and_lift_targets(start, self._limits)) > RETREAT_FRAMES:
            raise SafetyError(f"the hold and lift after a force stop would outlast the {RETREAT_FRAMES} retreat frames")
        self._monitor = ForceMonitor(self._limits)

    def _stops(self, phase: str, frame: int) -> bool:
        """Whether the arm is stopped: already, or now by the force monitor on the measurement after
        the previous action (then the hold and lift are queued, one target per frame)."""
        stop = None if self._stopped else self._monitor.check(self.arm.get_observation(), frame, phase)
        if stop is not None:
            self._stopped = True
            self._queue_lift(self._limits)
            # lerobot-record has no way to report it (it exits 0), and the recording's phases come from
            # its frame numbers, so the frames after the stop read as wipe frames: say so, once
            _log.warning(
                "%s: %s; the rest of the episode holds and lifts the arm, and reads as wipe frames "
                "(hapticlog replay --policy records where a stop was)",
                self.name,
                stop,
            )
        return self._stopped

    def _queue_lift(self, limits: SafetyLimits) -> None:
        """Queue hapticlog replay's hold and lift from the measured position, reached from the last
        action in steps within the arm's limit (hapticlog.replay.safety.bridged)."""
        from hapticlog.replay.safety import bridged, hold_and_lift_targets, step_limit_of

        targets = hold_and_lift_targets(self._measured(), limits)
        self._queue = list(bridged(self._target, targets, step_limit_of(self.arm)))

    def _queued(self) -> F64:
        """The next queued target; its last one held."""
        return self._queue.pop(0) if len(self._queue) > 1 else self._queue[0]

    def _transit_target(self, j: int) -> npt.ArrayLike:
        if j == 0:
            self._generate()
        if j < LIFT_FRAMES:
            return super()._transit_target(j)  # the lift
        k = j - LIFT_FRAMES  # the approach's frame
        if k == 0:
            self._plan()
        if k > 0 and self._stops("approach", k - 1):
            return self._queued()
        target: F64 = self._approach[k]
        return target

    def _start_wipe(self) -> None:
        pass

    def _wipe_target(self, j: int) -> npt.ArrayLike:
        if self._stops(*(("approach", APPROACH_FRAMES - 1) if j == 0 else ("playback", j - 1))):
            return self._queued()
        target: F64 = self._motion[j]
        return target

    def _retreat_target(self, j: int) -> npt.ArrayLike:
        if j == 0 and not self._stops("playback", len(self._motion) - 1):
            # a complete wipe: the retreat, a rise without the hold (as hapticlog replay's)
            self._queue_lift(dataclasses.replace(self._limits, hold_frames=0))
        return self._queued()

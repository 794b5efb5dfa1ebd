"""Safety limits for open-loop playback: checked on the whole plan before the arm moves, and a
force monitor while it plays.

* `SafetyLimits` (the box, speed, acceleration, start-jump and force limits), `HardLimits` (the
  robot's own ceiling), `hard_limits_of`, `SafetyError`: defined in hapticlog.limits (no numpy,
  so the CLI reads its defaults there) and re-exported here.
* `check_trajectory(traj, limits, start_xyz=None)` raises `SafetyError` naming the first violation
  (what, frame, value, limit) and returns None when the plan is acceptable. Velocity and
  acceleration are finite differences at 100 Hz; with `start_xyz` the current position is
  prepended, so the first step counts as motion too.
* `ForceMonitor`: called with every measurement during playback; on a force over the limit the
  player stops commanding the trajectory, holds the measured position, then lifts clear vertically
  (`hold_and_lift`), and the `ForceStop` event records the frame and force.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS, WRENCH_NAMES, xyz, xyz_action
from hapticlog.limits import (
    ABOVE_TABLE,
    BELOW_TABLE,
    UNDECLARED_HARD_LIMITS,
    HardLimits,
    SafetyError,
    SafetyLimits,
    hard_limits_of,
)

# the limits are re-exported: their public home is here too
__all__ = [
    "ABOVE_TABLE",
    "BELOW_TABLE",
    "UNDECLARED_HARD_LIMITS",
    "ForceMonitor",
    "ForceStop",
    "HardLimits",
    "SafetyError",
    "SafetyLimits",
    "approach_path",
    "bridged",
    "check_trajectory",
    "hard_limits_of",
    "hold_and_lift",
    "hold_and_lift_targets",
    "step_limit_of",
]

if TYPE_CHECKING:
    from hapticlog.robots.protocol import ArmRobot

_DT = 1.0 / FPS
F64 = npt.NDArray[np.float64]


def check_trajectory(traj: npt.ArrayLike, limits: SafetyLimits, start_xyz: npt.ArrayLike | None = None) -> None:
    """Refuse (SafetyError) a commanded trajectory (T, 3) in metres at 100 Hz that leaves the box,
    moves too fast, accelerates too hard, or starts too far from `start_xyz`."""
    traj = np.asarray(traj, dtype=float)
    if traj.ndim != 2 or traj.shape[1] != 3 or len(traj) == 0:
        raise SafetyError(f"trajectory must have shape (T, 3) with T >= 1, got {traj.shape}")
    bad = np.flatnonzero(~np.isfinite(traj).all(axis=1))
    if len(bad):
        raise SafetyError(f"trajectory frame {bad[0]} is not finite: {traj[bad[0]].tolist()}")
    lo, hi = np.asarray(limits.box_min), np.asarray(limits.box_max)
    for axis in range(3):
        name = "xyz"[axis]
        below = np.flatnonzero(traj[:, axis] < lo[axis])
        above = np.flatnonzero(traj[:, axis] > hi[axis])
        first = min([a[0] for a in (below, above) if len(a)], default=None)
        if first is not None:
            v = traj[first, axis]
            side, limit = ("below the minimum", lo[axis]) if v < lo[axis] else ("above the maximum", hi[axis])
            raise SafetyError(
                f"trajectory leaves the workspace box at frame {first}: {name} = {v:.4f} m is {side} "
                f"{limit:.4f} m (box {name} in [{lo[axis]:.4f}, {hi[axis]:.4f}] m)"
            )
    offset = 0
    if start_xyz is not None:
        start = np.asarray(start_xyz, dtype=float).reshape(3)
        jump = float(np.linalg.norm(traj[0] - start))
        if jump > limits.max_start_jump:
            raise SafetyError(
                f"trajectory frame 0 {np.round(traj[0], 4).tolist()} is {jump * 1000:.1f} mm from the current "
                f"position {np.round(start, 4).tolist()}; the limit is {limits.max_start_jump * 1000:.1f} mm "
                "(approach the first point first)"
            )
        traj = cast(F64, np.concatenate([start[None], traj]))  # numpy's stub gives Any here
        offset = 1  # velocity sample i of the extended path ends at trajectory frame i
    if len(traj) >= 2:
        speed = np.linalg.norm(np.diff(traj, axis=0), axis=1) / _DT
        i = int(np.argmax(speed))
        if speed[i] > limits.max_speed:
            first = int(np.flatnonzero(speed > limits.max_speed)[0])
            raise SafetyError(
                f"trajectory too fast at frame {first + 1 - offset}: {speed[first]:.3f} m/s exceeds the "
                f"{limits.max_speed:.3f} m/s limit (peak {speed[i]:.3f} m/s at frame {i + 1 - offset})"
            )
    if len(traj) >= 3:
        acc = np.linalg.norm(np.diff(traj, n=2, axis=0), axis=1) / _DT**2
        i = int(np.argmax(acc))
        if acc[i] > limits.max_acceleration:
            first = int(np.flatnonzero(acc > limits.max_acceleration)[0])
            raise SafetyError(
                f"trajectory accelerates too hard at frame {first + 1 - offset}: {acc[first]:.2f} m/s^2 exceeds "
                f"the {limits.max_acceleration:.2f} m/s^2 limit (peak {acc[i]:.2f} m/s^2 at frame {i + 1 - offset})"
            )


def approach_path(
    start: npt.ArrayLike, goal: npt.ArrayLike, limits: SafetyLimits, *, fraction: float = 0.5, min_frames: int = 10
) -> F64:
    """A minimum-jerk straight line from `start` to `goal` (both excluded/included: the frames
    after `start`, ending exactly at `goal`), slow enough that its peak speed and acceleration
    stay below `fraction` of the limits. Returns (N, 3)."""
    start = np.asarray(start, dtype=float).reshape(3)
    goal = np.asarray(goal, dtype=float).reshape(3)
    dist = float(np.linalg.norm(goal - start))
    # Minimum jerk: peak speed 1.875 D / T, peak acceleration 5.774 D / T^2.
    t_v = 1.875 * dist / (fraction * limits.max_speed)
    t_a = math.sqrt(5.774 * dist / (fraction * limits.max_acceleration))
    n = max(min_frames, math.ceil(max(t_v, t_a) * FPS))
    u = np.arange(1, n + 1) / n
    s = u**3 * (10 - 15 * u + 6 * u**2)
    path: F64 = start + s[:, None] * (goal - start)
    return path


@dataclasses.dataclass
class ForceStop:
    frame: int  # index in the playback where the limit was exceeded (-1 = during the approach)
    phase: str  # "approach" or "playback"
    force: list[float]  # the measured wrench (fx, fy, fz, tx, ty, tz)
    reason: str

    def __str__(self) -> str:
        where = f"playback frame {self.frame}" if self.phase == "playback" else f"approach frame {self.frame}"
        return f"force stop at {where}: {self.reason}; held, then lifted clear"

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class ForceMonitor:
    """Checks each measurement (a robot observation dict) against the force limits."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self.peak_normal = 0.0
        self.peak_force = 0.0

    def check(self, obs: dict[str, Any], frame: int, phase: str) -> ForceStop | None:
        f = np.array([obs[k] for k in WRENCH_NAMES], dtype=float)
        normal = abs(f[2])
        total = float(np.linalg.norm(f[:3]))
        self.peak_normal = max(self.peak_normal, normal)
        self.peak_force = max(self.peak_force, total)
        if not np.isfinite(f).all():
            return ForceStop(frame, phase, f.tolist(), "the F/T reading is not finite")
        if normal > self.limits.max_normal_force:
            return ForceStop(
                frame,
                phase,
                f.tolist(),
                f"normal force |fz| = {normal:.1f} N exceeds the {self.limits.max_normal_force:.1f} N limit",
            )
        if total > self.limits.max_force:
            return ForceStop(
                frame, phase, f.tolist(), f"force |f| = {total:.1f} N exceeds the {self.limits.max_force:.1f} N limit"
            )
        return None


def hold_and_lift_targets(here: npt.ArrayLike, limits: SafetyLimits) -> F64:
    """What `hold_and_lift` commands from the measured position `here` (clipped to the box):
    `hold_frames` frames there, the minimum-jerk rise by `lift_height` (clipped to the box top),
    then 10 frames at the top for the servo to catch up. (N, 3)."""
    here = np.clip(np.asarray(here, dtype=float).reshape(3), limits.box_min, limits.box_max)
    top = here.copy()
    top[2] = min(here[2] + limits.lift_height, limits.box_max[2])
    parts = [np.repeat(here[None], limits.hold_frames, axis=0), approach_path(here, top, limits)]
    targets: F64 = np.concatenate([*parts, np.repeat(top[None], 10, axis=0)])
    return targets


BRIDGE_FRACTION = 0.9  # of the arm's step limit, per bridging step


def step_limit_of(robot: object) -> float | None:
    """The longest step per action the robot declares (LeRobot's `max_relative_target`, m), if any."""
    limit = getattr(getattr(getattr(robot, "wrapped", robot), "config", None), "max_relative_target", None)
    return float(limit) if isinstance(limit, int | float) and not isinstance(limit, bool) else None


def bridged(last: npt.ArrayLike, targets: F64, max_step: float | None) -> F64:
    """`targets`, preceded by a straight line from `last` (the target commanded before them) when their
    first is farther than `max_step` from it, in as many even steps as that takes: a hold at the
    measured position after a press would otherwise ask the arm for one step of the whole gap
    between where it was commanded and where the sponge held it, which an arm with a step limit
    clips (and a recording would then not be the command history). Steps of at most 90 % of
    `max_step`: a dataset stores the actions as float32, whose rounding must not take a step over."""
    last = np.asarray(last, dtype=float).reshape(3)
    gap = float(np.linalg.norm(targets[0] - last))
    if max_step is None or gap <= BRIDGE_FRACTION * max_step:
        return targets
    n = math.ceil(gap / (BRIDGE_FRACTION * max_step))
    line = last + (targets[0] - last) * (np.arange(1, n)[:, None] / n)
    out: F64 = np.concatenate([line, targets])
    return out


def hold_and_lift(robot: ArmRobot, limits: SafetyLimits) -> F64:
    """After a force stop: command the measured position for `hold_frames` (the arm stops pushing
    further), then rise vertically (minimum jerk, within the speed/acceleration limits) by
    `lift_height`, clipped to the box top (`hold_and_lift_targets`). Returns the measured
    positions of those frames (N, 3)."""
    measured: list[F64] = []
    for target in hold_and_lift_targets(xyz(robot.get_observation()), limits):
        robot.send_action(xyz_action(target))
        measured.append(xyz(robot.get_observation()))
    return np.asarray(measured, dtype=float).reshape(-1, 3)

"""Safety limits for open-loop playback: checked on the whole plan before the arm moves, and a
force monitor while it plays.

* `SafetyLimits`: a workspace box (default: the table's footprint in x/y, z from 4 cm below the
  table top to 30 cm above it), maximum speed and acceleration of the commanded positions, maximum
  jump from the arm's current position to the first commanded point, and force limits (normal
  force |fz| and the norm of the force vector).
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

import numpy as np

from hapticlog.episode import FPS, WRENCH_NAMES
from hapticlog.errors import HapticlogError

_DT = 1.0 / FPS


class SafetyError(HapticlogError):
    """A plan or a playback broke a safety limit; the message says what, where, and the limit."""


@dataclasses.dataclass
class SafetyLimits:
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    max_speed: float = 0.25  # m/s, commanded
    # m/s^2, commanded. Not 2.5: a recorded demonstration's measured positions, replayed as commands,
    # reach 4.9 m/s^2 for a frame at the kinaesthetic hand-over and ~3 m/s^2 where the approach
    # (ending at rest) meets a motion already moving at 3 cm/s; a 1 mm one-frame jump gives 10.
    max_acceleration: float = 6.0
    max_normal_force: float = 60.0  # N, |fz|
    max_force: float = 60.0  # N, |(fx, fy, fz)|
    max_start_jump: float = 0.002  # m, current position to the first commanded point
    hold_frames: int = 20  # frames holding the measured position after a force stop (0.2 s)
    lift_height: float = 0.05  # m, vertical lift after a force stop (clipped to the box)

    def __post_init__(self) -> None:
        self.box_min = tuple(float(v) for v in self.box_min)
        self.box_max = tuple(float(v) for v in self.box_max)
        for axis, lo, hi in zip("xyz", self.box_min, self.box_max, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise SafetyError(f"workspace box {axis}: [{lo}, {hi}] is not a valid interval")
        for name in ("max_speed", "max_acceleration", "max_normal_force", "max_force", "max_start_jump", "lift_height"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise SafetyError(f"safety limit {name} must be positive, got {value}")
        if self.hold_frames < 0:
            raise SafetyError(f"hold_frames must be >= 0, got {self.hold_frames}")

    @classmethod
    def for_table(
        cls,
        table_height: float | None = None,
        *,
        centre_xy: tuple[float, float] | None = None,
        half_extents: tuple[float, float] | None = None,
        below: float = 0.04,
        above: float = 0.30,
        **kwargs,
    ) -> SafetyLimits:
        """Box over the table footprint, z in [table_height - below, table_height + above]."""
        from hapticlog.workspace import DEFAULT_TABLE_HEIGHT, TABLE_CENTRE_XY, TABLE_HALF_EXTENTS

        th = DEFAULT_TABLE_HEIGHT if table_height is None else float(table_height)
        cx, cy = TABLE_CENTRE_XY if centre_xy is None else centre_xy
        hx, hy = TABLE_HALF_EXTENTS if half_extents is None else half_extents
        return cls((cx - hx, cy - hy, th - below), (cx + hx, cy + hy, th + above), **kwargs)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    def in_box(self, xyz) -> bool:
        xyz = np.asarray(xyz, dtype=float)
        return bool(np.all(xyz >= np.asarray(self.box_min)) and np.all(xyz <= np.asarray(self.box_max)))


def check_trajectory(traj, limits: SafetyLimits, start_xyz=None) -> None:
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
        traj = np.concatenate([start[None], traj])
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


def approach_path(start, goal, limits: SafetyLimits, *, fraction: float = 0.5, min_frames: int = 10) -> np.ndarray:
    """A minimum-jerk straight line from `start` to `goal` (both excluded/included: the frames
    after `start`, ending exactly at `goal`), slow enough that its peak speed and acceleration
    stay below `fraction` of the limits. Returns (N, 3)."""
    start = np.asarray(start, dtype=float).reshape(3)
    goal = np.asarray(goal, dtype=float).reshape(3)
    dist = float(np.linalg.norm(goal - start))
    # Minimum jerk: peak speed 1.875 D / T, peak acceleration 5.774 D / T^2.
    t_v = 1.875 * dist / (fraction * limits.max_speed)
    t_a = math.sqrt(5.774 * dist / (fraction * limits.max_acceleration))
    n = max(min_frames, int(math.ceil(max(t_v, t_a) * FPS)))
    u = np.arange(1, n + 1) / n
    s = u**3 * (10 - 15 * u + 6 * u**2)
    return start + s[:, None] * (goal - start)


@dataclasses.dataclass
class ForceStop:
    frame: int  # index in the playback where the limit was exceeded (-1 = during the approach)
    phase: str  # "approach" or "playback"
    force: list[float]  # the measured wrench (fx, fy, fz, tx, ty, tz)
    reason: str

    def __str__(self) -> str:
        where = f"playback frame {self.frame}" if self.phase == "playback" else f"approach frame {self.frame}"
        return f"force stop at {where}: {self.reason}; held, then lifted clear"

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


class ForceMonitor:
    """Checks each measurement (a robot observation dict) against the force limits."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self.peak_normal = 0.0
        self.peak_force = 0.0

    def check(self, obs: dict, frame: int, phase: str) -> ForceStop | None:
        f = np.array([obs[k] for k in WRENCH_NAMES], dtype=float)
        normal = abs(f[2])
        total = float(np.linalg.norm(f[:3]))
        self.peak_normal = max(self.peak_normal, normal)
        self.peak_force = max(self.peak_force, total)
        if not np.isfinite(f).all():
            return ForceStop(frame, phase, f.tolist(), "the F/T reading is not finite")
        if normal > self.limits.max_normal_force:
            return ForceStop(
                frame, phase, f.tolist(),
                f"normal force |fz| = {normal:.1f} N exceeds the {self.limits.max_normal_force:.1f} N limit",
            )
        if total > self.limits.max_force:
            return ForceStop(
                frame, phase, f.tolist(), f"force |f| = {total:.1f} N exceeds the {self.limits.max_force:.1f} N limit"
            )
        return None


def hold_and_lift(robot, limits: SafetyLimits) -> np.ndarray:
    """After a force stop: command the measured position for `hold_frames` (the arm stops pushing
    further), then rise vertically (minimum jerk, within the speed/acceleration limits) by
    `lift_height`, clipped to the box top. Returns the measured positions of those frames (N, 3)."""
    obs = robot.get_observation()
    here = np.array([obs["x"], obs["y"], obs["z"]], dtype=float)
    here = np.clip(here, limits.box_min, limits.box_max)
    measured = []

    def go(target):
        robot.send_action({"x": float(target[0]), "y": float(target[1]), "z": float(target[2])})
        o = robot.get_observation()
        measured.append((o["x"], o["y"], o["z"]))

    for _ in range(limits.hold_frames):
        go(here)
    top = here.copy()
    top[2] = min(here[2] + limits.lift_height, limits.box_max[2])
    for target in approach_path(here, top, limits):
        go(target)
    for _ in range(10):  # let the servo catch up at the top
        go(top)
    return np.asarray(measured, dtype=float).reshape(-1, 3)

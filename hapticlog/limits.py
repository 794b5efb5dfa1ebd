"""The safety limits of a replay and the robot's hard limits above them: values, validation and
ceilings only, free of numpy so the CLI can take its option defaults from here at start-up.
The checks of plans and forces against them are in hapticlog.replay.safety (docs/replay.md).

* `SafetyLimits`: a workspace box (default: the table's footprint in x/y, z from 4 cm below the
  table top to 30 cm above it), maximum speed and acceleration of the commanded positions, maximum
  jump from the arm's current position to the first commanded point, force limits (normal force
  |fz| and the norm of the force vector), and the table height the box was built on. Zero,
  negative, NaN or infinite values are refused.
* `HardLimits`: what a robot itself can do and measure (Cartesian speed and acceleration, the F/T
  sensor's rated force) and how far its workspace box and start jump may reach (below and above
  the table top, current position to first command). A robot declares them as `hard_limits`; `SafetyLimits.check_within`
  refuses limits above them, so no option can lift the ceiling (`hard_limits_of`: a robot that
  declares none is capped at the defaults).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import Any, SupportsFloat

from hapticlog.errors import HapticlogError


class SafetyError(HapticlogError):
    """A plan or a playback broke a safety limit; the message says what, where, and the limit."""


BELOW_TABLE = 0.04  # m the default box reaches below the table top (the sponge is 4 cm thick)
ABOVE_TABLE = 0.30  # m the default box reaches above it
TABLE_HEIGHT_TOLERANCE = 1e-6  # m; a --table-height must be the robot's own, not roughly


def _xyz_floats(v: Iterable[SupportsFloat]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


@dataclasses.dataclass(frozen=True)
class HardLimits:
    """The robot's own limits: no SafetyLimits may exceed them."""

    max_speed: float  # m/s, end effector, Cartesian
    max_acceleration: float  # m/s^2
    max_force: float  # N, the force/torque sensor's rated range (its smallest force axis)
    max_below_table: float  # m the workspace box may reach below the table top
    max_above_table: float  # m the box may reach above it
    max_start_jump: float  # m, current position to the first commanded point
    source: str  # where the numbers come from, quoted in refusals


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
    table_height: float | None = None  # m, world z of the table top the box was built on (for_table)

    def __post_init__(self) -> None:
        self.box_min = _xyz_floats(self.box_min)
        self.box_max = _xyz_floats(self.box_max)
        for axis, lo, hi in zip("xyz", self.box_min, self.box_max, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise SafetyError(f"workspace box {axis}: [{lo}, {hi}] is not a valid interval")
        for name in ("max_speed", "max_acceleration", "max_normal_force", "max_force", "max_start_jump", "lift_height"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise SafetyError(f"safety limit {name} must be a positive finite number, got {value}")
        if self.hold_frames < 0:
            raise SafetyError(f"hold_frames must be >= 0, got {self.hold_frames}")
        if self.table_height is not None and not math.isfinite(self.table_height):
            raise SafetyError(f"table height must be finite, got {self.table_height}")

    @classmethod
    def default(cls, name: str) -> Any:  # the field's default: a float, int or None
        """The default of one field (the CLI's option defaults come from here)."""
        return next(f.default for f in dataclasses.fields(cls) if f.name == name)

    def check_within(self, hard: HardLimits) -> None:
        """Refuse (SafetyError) any limit above the robot's hard limit."""
        checks = [
            ("max_speed", self.max_speed, hard.max_speed, "m/s"),
            ("max_acceleration", self.max_acceleration, hard.max_acceleration, "m/s^2"),
            ("max_force", self.max_force, hard.max_force, "N"),
            ("max_normal_force", self.max_normal_force, hard.max_force, "N"),
            ("max_start_jump", self.max_start_jump, hard.max_start_jump, "m"),
        ]
        if self.table_height is not None:  # the box's reach around the table top (--below/--above-table)
            checks += [
                ("below_table", self.table_height - self.box_min[2], hard.max_below_table, "m"),
                ("above_table", self.box_max[2] - self.table_height, hard.max_above_table, "m"),
            ]
        for name, value, ceiling, unit in checks:
            # A hair of float rounding (th - (th - below)) must not refuse a value equal to the ceiling.
            if value > ceiling + 1e-12:
                raise SafetyError(
                    f"safety limit {name} = {value:g} {unit} is above the robot's hard limit of {ceiling:g} {unit} "
                    f"({hard.source})"
                )

    def check_table_height(self, robot_table_height: float | None) -> None:
        """Refuse a box built on another table height than the robot's own (when it knows it)."""
        if robot_table_height is None or self.table_height is None:
            return
        if abs(self.table_height - float(robot_table_height)) > TABLE_HEIGHT_TOLERANCE:
            raise SafetyError(
                f"table height {self.table_height:g} m disagrees with the robot's own table height "
                f"{float(robot_table_height):g} m; the workspace box must sit on the real table"
            )

    @classmethod
    def for_table(
        cls,
        table_height: float | None = None,
        *,
        centre_xy: tuple[float, float] | None = None,
        half_extents: tuple[float, float] | None = None,
        below: float = BELOW_TABLE,
        above: float = ABOVE_TABLE,
        **kwargs: Any,  # the other SafetyLimits fields
    ) -> SafetyLimits:
        """Box over the table footprint, z in [table_height - below, table_height + above]."""
        from hapticlog.workspace import DEFAULT_TABLE_HEIGHT, TABLE_CENTRE_XY, TABLE_HALF_EXTENTS

        th = DEFAULT_TABLE_HEIGHT if table_height is None else float(table_height)
        cx, cy = TABLE_CENTRE_XY if centre_xy is None else centre_xy
        hx, hy = TABLE_HALF_EXTENTS if half_extents is None else half_extents
        return cls((cx - hx, cy - hy, th - below), (cx + hx, cy + hy, th + above), table_height=th, **kwargs)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def in_box(self, xyz: Iterable[SupportsFloat]) -> bool:
        return all(lo <= float(v) <= hi for v, lo, hi in zip(xyz, self.box_min, self.box_max, strict=True))


# A robot that declares no hard limits can only be given limits at or below the defaults.
UNDECLARED_HARD_LIMITS = HardLimits(
    max_speed=SafetyLimits.default("max_speed"),
    max_acceleration=SafetyLimits.default("max_acceleration"),
    max_force=SafetyLimits.default("max_force"),
    max_below_table=BELOW_TABLE,
    max_above_table=ABOVE_TABLE,
    max_start_jump=SafetyLimits.default("max_start_jump"),
    source="the robot declares no hard limits, so hapticlog's defaults are the ceiling",
)


def hard_limits_of(robot: object) -> HardLimits:
    hard = getattr(robot, "hard_limits", None)
    return hard if isinstance(hard, HardLimits) else UNDECLARED_HARD_LIMITS

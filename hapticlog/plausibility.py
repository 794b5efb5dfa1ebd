"""What a wrench or a position may be, for every path that takes frames in: a bag being imported
(hapticlog.mcap.read), a dataset being read (hapticlog.dataset.reader, which also feeds training,
replay and export). One table, so a value refused on import is refused on read, and the reverse.

Wrench plausibility is per component. Wrist F/T sensors saturate near their rated range (ATI flags
"out of range" at 105 % of the calibration): ATI Axia80-M20 (SI-500-20) 500 N Fx/Fy, 900 N Fz,
20 N·m; Robotiq FT 300-S 300 N, 30 N·m; ATI Gamma SI-32-2.5 32 N. The limits are 10x the largest
of those, so no real reading reaches them, and far below float32's 3.4e38 (the datasets' dtype), so
a refused value can never have become inf. Positions are metres in the robot's world frame: 10 m is
beyond any arm's reach, and a position in millimetres (an arm's 0.5 m is 500) is past it. See
docs/mcap.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

MAX_FORCE_N = 10_000.0
MAX_TORQUE_NM = 1_000.0
MAX_POSITION_M = 10.0

_SENSOR = "beyond any wrist F/T sensor's range: a corrupt message or other units?"
_METRES = "hapticlog expects metres: is it in millimetres?"


@dataclasses.dataclass(frozen=True)
class Limit:
    what: str  # "forces", "torques", "positions"
    columns: slice  # of the (T, 6) wrench or (T, 3) position
    limit: float
    unit: str
    why: str


WRENCH_LIMITS = (
    Limit("forces", slice(0, 3), MAX_FORCE_N, "N", _SENSOR),
    Limit("torques", slice(3, 6), MAX_TORQUE_NM, "N·m", _SENSOR),
)
POSITION_LIMITS = (Limit("positions", slice(0, 3), MAX_POSITION_M, "m", _METRES),)


def first_over(values: npt.NDArray[np.float64], limit: Limit) -> int | None:
    """The first row of `values` with a |component| in `limit.columns` above `limit.limit`, or None.
    NaN compares false: finiteness is checked separately, with its own message."""
    over = np.flatnonzero((np.abs(values[:, limit.columns]) > limit.limit).any(axis=1))
    return int(over[0]) if len(over) else None


def refusal(limit: Limit, values: npt.NDArray[np.float64], where: str) -> str:
    """The one-line refusal of `values` breaking `limit`, `where` naming the first row over it."""
    worst = float(np.abs(values[:, limit.columns]).max())
    return (
        f"{limit.what} up to {worst:.4g} {limit.unit} ({where}); hapticlog refuses more than "
        f"{limit.limit:g} {limit.unit} ({limit.why})"
    )

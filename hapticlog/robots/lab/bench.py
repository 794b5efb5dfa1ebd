"""The lab bench's trial-to-trial variability: table height, tool tilt, friction (docs/lab.md).

Each trial (one mounting of a sponge: an exploration and what follows it until the next reset)
draws, from `numpy.random.SeedSequence([seed, trial, *bits of the sponge's values])` only:

* table height offset  ~ U(-TABLE_OFFSET_MAX, +TABLE_OFFSET_MAX)   (contact variability)
* tool tilt about x, y ~ U(-TILT_MAX, +TILT_MAX) each                (contact variability)
* friction scale       = exp(FRICTION_LOG_STD z), z ~ N(0, 1) clipped to +-FRICTION_CLIP
                                                                    (friction variation)

The clip keeps the grid's friction order in every trial: adjacent levels are 3x apart and the
largest ratio two trials can put between them is exp(2 * 0.1 * 3) = 1.82 < 3.

The approach height is fixed relative to the nominal table (APPROACH_CLEARANCE above it), above
the lowest point the face can reach, 2 mm + (0.05 + 0.035) m sin 2 deg = 5.0 mm: exploration starts
there in free air and presses from it, so where the surface really is shows in the recording.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from hapticlog.sponges import Sponge

TABLE_OFFSET_MAX = 0.002  # m
TILT_MAX = math.radians(2.0)
FRICTION_LOG_STD = 0.10
FRICTION_CLIP = 3.0
APPROACH_CLEARANCE = 0.006  # m above the nominal table: the face's start height
FACE_SIZE = (0.10, 0.07)  # m, the sponge's contact face (hapticlog.robots.sim.model.SPONGE_SIZE)
FACE_GRID = (5, 4)  # contact points over the face, cell centres


@dataclasses.dataclass(frozen=True)
class BenchTrial:
    table_offset: float = 0.0  # m, + = table higher than nominal
    tilt_x: float = 0.0  # rad, tool face rotation about world x
    tilt_y: float = 0.0  # rad, about world y
    friction_scale: float = 1.0


def _float_bits(x: float) -> int:
    return int(np.float64(x).view(np.uint64))


def trial_seed(seed: int, sponge: Sponge, trial: int) -> np.random.SeedSequence:
    bits = (_float_bits(v) for v in (sponge.stiffness, sponge.lateral_friction, sponge.spinning_friction))
    return np.random.SeedSequence([int(seed), int(trial), *bits])


def draw_trial(
    rng: np.random.Generator, contact_variability: bool = True, friction_variation: bool = True
) -> BenchTrial:
    """Always draws the same four numbers in the same order; switches only zero their effect."""
    offset = rng.uniform(-TABLE_OFFSET_MAX, TABLE_OFFSET_MAX)
    tilt = rng.uniform(-TILT_MAX, TILT_MAX, size=2)
    z = float(np.clip(rng.standard_normal(), -FRICTION_CLIP, FRICTION_CLIP))
    c = 1.0 if contact_variability else 0.0
    return BenchTrial(
        table_offset=c * float(offset),
        tilt_x=c * float(tilt[0]),
        tilt_y=c * float(tilt[1]),
        friction_scale=math.exp(FRICTION_LOG_STD * z) if friction_variation else 1.0,
    )


def face_offsets(trial: BenchTrial) -> npt.NDArray[np.float64]:
    """World offsets (N, 3) of the face's contact points from the tcp (face centre), tilted."""
    nx, ny = FACE_GRID
    sx, sy = FACE_SIZE
    x = (np.arange(nx) + 0.5) / nx * sx - sx / 2
    y = (np.arange(ny) + 0.5) / ny * sy - sy / 2
    pts = np.array([(a, b, 0.0) for a in x for b in y])
    cx, sxn = math.cos(trial.tilt_x), math.sin(trial.tilt_x)
    cy, syn = math.cos(trial.tilt_y), math.sin(trial.tilt_y)
    rx = np.array([[1, 0, 0], [0, cx, -sxn], [0, sxn, cx]])
    ry = np.array([[cy, 0, syn], [0, 1, 0], [-syn, 0, cy]])
    offsets: npt.NDArray[np.float64] = pts @ (rx @ ry).T
    return offsets

"""The in-memory episode every part of hapticlog exchanges, and the dataset schema it maps to.

One episode is a run of 100 Hz frames: the wrench measured by the wrist F/T sensor, the measured
end-effector position and the commanded one, and the phase of each frame. Exploration episodes are
400 frames (200 `press` + 200 `lateral`); demonstration episodes are 2400 (exploration, then 2000
`wipe`).

A recording also holds the frames in which the arm is moved between those trajectories, phase
`transit`: the lift clear of the sponge after the exploration (`LIFT_FRAMES`), a replay's approach
to its motion's start and its retreat after it. They are recorded so that a recording's actions are
the arm's whole command history (lerobot-replay sends them, each step within the arm's step
limit), and they are no part of the paper's trajectories: `Episode.protocol()` drops them, and the
reader hands every consumer of the protocol its 400 / 2400 frames without them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, SupportsFloat

import numpy as np
import numpy.typing as npt

FPS = 100
PRESS_FRAMES = 200
LATERAL_FRAMES = 200
EXPLORATION_FRAMES = PRESS_FRAMES + LATERAL_FRAMES
WIPE_FRAMES = 2000
DEMO_FRAMES = EXPLORATION_FRAMES + WIPE_FRAMES
# The lift after the exploration (hapticlog.record.exploration): 0.05 m (from 0.02 m pressed to 0.03 m
# above contact) in a smoothstep, whose largest step is 1.5x its mean: 40 frames keep every step
# under 1.9 mm, within the 2.5 mm step limit hapticlog's arms declare (max_relative_target)
LIFT_FRAMES = 40
# hapticlog_policy in lerobot-record (phases there come from frame numbers, so its transits have fixed
# lengths): the approach from the lifted arm to the motion's start, and the retreat after the wipe
# (the force stop's hold and lift, when one came late, then the rise clear, then holding still)
APPROACH_FRAMES = 100
RETREAT_FRAMES = 200

PHASES = ("press", "lateral", "wipe", "transit")
TRANSIT = PHASES.index("transit")
WRENCH_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")
POSITION_NAMES = ("x", "y", "z")

FORCE_KEY = "observation.force"
STATE_KEY = "observation.state"
ACTION_KEY = "action"

# LeRobot feature spec for every hapticlog dataset (exploration, demonstration, replay).
FEATURES = {
    FORCE_KEY: {"dtype": "float32", "shape": (6,), "names": list(WRENCH_NAMES)},
    STATE_KEY: {"dtype": "float32", "shape": (3,), "names": list(POSITION_NAMES)},
    ACTION_KEY: {"dtype": "float32", "shape": (3,), "names": list(POSITION_NAMES)},
}


@dataclasses.dataclass
class Episode:
    # (T, 6) N and N·m: the wrench by the environment on the sponge in world-aligned axes (+z the
    # table normal, up), the torque about the F/T sensor's origin on the flange face (docs/simulation.md)
    force: npt.NDArray[np.floating[Any]]  # float32 after __post_init__, as are the next two
    state: npt.NDArray[np.floating[Any]]  # (T, 3) measured end-effector position, m, world frame
    action: npt.NDArray[np.floating[Any]]  # (T, 3) commanded end-effector position, m, world frame
    phase: npt.NDArray[np.integer[Any]]  # (T,) int index into PHASES (int64 after __post_init__)

    def __post_init__(self) -> None:
        self.force = np.ascontiguousarray(self.force, dtype=np.float32)
        self.state = np.ascontiguousarray(self.state, dtype=np.float32)
        self.action = np.ascontiguousarray(self.action, dtype=np.float32)
        self.phase = np.ascontiguousarray(self.phase, dtype=np.int64)
        n = len(self.force)
        shapes = {"force": (n, 6), "state": (n, 3), "action": (n, 3), "phase": (n,)}
        for field, shape in shapes.items():
            got = getattr(self, field).shape
            if got != shape:
                raise ValueError(f"episode {field} has shape {got}, expected {shape}")
        if n == 0:
            raise ValueError("episode has no frames")
        for field in ("force", "state", "action"):
            if not np.isfinite(getattr(self, field)).all():
                raise ValueError(f"episode {field} contains NaN or inf")
        if self.phase.min() < 0 or self.phase.max() >= len(PHASES):
            raise ValueError(f"episode phase indices must be in [0, {len(PHASES)})")

    def __len__(self) -> int:
        return len(self.force)

    @property
    def tasks(self) -> list[str]:
        return [PHASES[i] for i in self.phase]

    def protocol(self) -> Episode:
        """The episode without its transit frames: the paper's trajectories (exploration, wipe)."""
        keep = self.phase != TRANSIT
        if keep.all():
            return self
        return Episode(self.force[keep], self.state[keep], self.action[keep], self.phase[keep])

    def slice(self, start: int, stop: int) -> Episode:
        return Episode(self.force[start:stop], self.state[start:stop], self.action[start:stop], self.phase[start:stop])

    @staticmethod
    def concat(parts: list[Episode]) -> Episode:
        return Episode(
            np.concatenate([p.force for p in parts]),
            np.concatenate([p.state for p in parts]),
            np.concatenate([p.action for p in parts]),
            np.concatenate([p.phase for p in parts]),
        )


def exploration_phases() -> npt.NDArray[np.int64]:
    return np.repeat([PHASES.index("press"), PHASES.index("lateral")], [PRESS_FRAMES, LATERAL_FRAMES])


def protocol_phases(frame_index: npt.ArrayLike, transit_before_wipe: npt.ArrayLike = 0) -> npt.NDArray[np.int64]:
    """The phase index of each frame number in hapticlog's protocol: press, lateral, then
    `transit_before_wipe` transit frames (the lift, an approach; one count, or one per frame), the
    wipe, and transit after it."""
    frame = np.asarray(frame_index)
    wipe_start = EXPLORATION_FRAMES + np.asarray(transit_before_wipe)
    phase = np.full(frame.shape, PHASES.index("wipe"), dtype=np.int64)
    phase[frame < EXPLORATION_FRAMES] = PHASES.index("lateral")
    phase[frame < PRESS_FRAMES] = PHASES.index("press")
    phase[(frame >= EXPLORATION_FRAMES) & (frame < wipe_start)] = TRANSIT
    phase[frame >= wipe_start + WIPE_FRAMES] = TRANSIT
    return phase


def frames_episode(frames: Sequence[tuple[npt.ArrayLike, Mapping[str, Any]]], phase: int) -> Episode:
    """Recorded frames, (commanded position, the robot observation measured after it) pairs, as an
    Episode of one phase."""
    force = [[obs[k] for k in WRENCH_NAMES] for _, obs in frames]
    state = [xyz(obs) for _, obs in frames]
    action = [np.asarray(target, dtype=float) for target, _ in frames]
    return Episode(np.array(force), np.array(state), np.array(action), np.full(len(frames), phase))


def xyz(values: Mapping[str, Any]) -> npt.NDArray[np.float64]:
    """The (3,) position of a robot observation or action dict {"x", "y", "z", ...}, in metres."""
    return np.array([values["x"], values["y"], values["z"]], dtype=float)


def xyz_action(position: Iterable[SupportsFloat]) -> dict[str, float]:
    """A position (3-sequence, metres) as a robot action {"x", "y", "z"} of Python floats."""
    x, y, z = (float(v) for v in position)
    return {"x": x, "y": y, "z": z}

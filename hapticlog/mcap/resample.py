"""Resampling cleaned streams onto the 100 Hz frame grid (`resample`).\n\n* Resampling to exactly `FPS` (100 Hz) on the grid t0 + k/FPS, t0 = the later of the two topics'
first stamps, up to the earlier of their last stamps (the overlap). The wrench, when its median
message interval is shorter than 1/FPS, is resampled by a *tent-weighted mean*: every source
sample at t splits its weight linearly between the two grid points around it, and each grid
point is the weighted mean of the samples within +-1/FPS. That is a triangular (Bartlett)
anti-aliasing filter of half-width 1/FPS: gain sinc^2(f/FPS), i.e. zeros at 100, 200, 300 Hz...,
sidelobes below -26 dB, the mean of a constant signal preserved exactly, irregular or dropped
samples handled without assuming a uniform source rate; for a 100 Hz source it reduces to
linear interpolation exactly. Slower wrench streams and all positions are linearly
interpolated. A gap longer than `max_gap` (default 0.1 s) in any used stream is refused.\n"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from hapticlog.episode import (
    FPS,
)
from hapticlog.errors import HapticlogError
from hapticlog.mcap.clean import RawStreams, check_gaps
from hapticlog.mcap.messages import FRAME_NS, MAX_GAP_LIMIT_S
from hapticlog.mcap.ros_topics import (
    DEFAULT_MAX_GAP_S,
)


@dataclasses.dataclass
class Resampled:
    """Streams on the common 100 Hz grid: frame k is at `t0_ns + k * FRAME_NS`."""

    t0_ns: int
    force: npt.NDArray[np.float64]  # (n, 6)
    state: npt.NDArray[np.float64]  # (n, 3)
    action: npt.NDArray[np.float64] | None  # (n, 3) when a command topic was read
    notes: list[str]

    def __len__(self) -> int:
        return len(self.force)


def tent_resample(
    t_ns: npt.NDArray[np.int64], values: npt.NDArray[np.float64], t0_ns: int, n: int, frame_ns: int = FRAME_NS
) -> npt.NDArray[np.float64]:
    """Resample a fast, possibly irregular stream to the grid t0 + k*frame by a tent-weighted mean.

    A sample at t = t0 + (k + a) * frame, 0 <= a < 1, adds weight (1 - a) to grid point k and a to
    k + 1; each grid point is the weighted mean of its samples (a triangular window of half-width
    one frame). Grid points without any sample within one frame are linearly interpolated.
    """
    rel = t_ns - t0_ns
    keep = (rel > -frame_ns) & (rel < n * frame_ns)
    rel, vals = rel[keep], values[keep]
    k = np.floor_divide(rel, frame_ns)
    a = (rel - k * frame_ns) / frame_ns
    idx = np.concatenate([k, k + 1]) + 1  # shift so k = -1 is index 0
    w = np.concatenate([1.0 - a, a])
    den = np.bincount(idx, weights=w, minlength=n + 2)[1 : n + 1]
    out = np.empty((n, values.shape[1]))
    for j in range(values.shape[1]):
        num = np.bincount(idx, weights=w * np.concatenate([vals[:, j], vals[:, j]]), minlength=n + 2)[1 : n + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, j] = num / den
    empty = den <= 1e-12
    if empty.any():
        grid = (np.arange(n) * frame_ns).astype(np.float64)
        for j in range(values.shape[1]):
            out[empty, j] = np.interp(grid[empty], (t_ns - t0_ns).astype(np.float64), values[:, j])
    return out


def linear_resample(
    t_ns: npt.NDArray[np.int64], values: npt.NDArray[np.float64], t0_ns: int, n: int, frame_ns: int = FRAME_NS
) -> npt.NDArray[np.float64]:
    grid = (np.arange(n) * frame_ns).astype(np.float64)
    rel = (t_ns - t0_ns).astype(np.float64)
    return np.stack([np.interp(grid, rel, values[:, j]) for j in range(values.shape[1])], axis=1)


def check_max_gap(max_gap: float) -> None:
    if not (isinstance(max_gap, (int, float)) and 0 < max_gap <= MAX_GAP_LIMIT_S):
        raise HapticlogError(f"--max-gap must be a number of seconds in (0, {MAX_GAP_LIMIT_S:g}], got {max_gap}")


def resample(raw: RawStreams, *, max_gap: float = DEFAULT_MAX_GAP_S) -> Resampled:
    """Put the streams on the common 100 Hz grid spanning their overlap (see the module doc)."""
    check_max_gap(max_gap)
    streams = [s for s in (raw.wrench, raw.pose, raw.command) if s is not None]
    t0 = max(int(s.t_ns[0]) for s in streams)
    t1 = min(int(s.t_ns[-1]) for s in streams)
    if t1 < t0:
        raise HapticlogError(
            "the topics do not overlap in time ("
            + ", ".join(f"{s.topic} {s.t_ns[0] / 1e9:.3f}..{s.t_ns[-1] / 1e9:.3f} s" for s in streams)
            + ")"
        )
    n = (t1 - t0) // FRAME_NS + 1
    max_gap_ns = round(max_gap * 1e9)
    for s in streams:
        check_gaps(s, t0, t1, max_gap_ns)
    notes = []
    w = raw.wrench
    dt = np.diff(w.t_ns)
    median_dt = float(np.median(dt)) if len(dt) else float("inf")
    if median_dt < FRAME_NS:
        force = tent_resample(w.t_ns, w.values, t0, n)
        notes.append(
            f"{w.topic} at ~{1e9 / median_dt:.0f} Hz was resampled to {FPS} Hz by a tent-weighted mean (anti-aliasing)"
        )
    else:
        force = linear_resample(w.t_ns, w.values, t0, n)
    state = linear_resample(raw.pose.t_ns, raw.pose.values, t0, n)
    action = linear_resample(raw.command.t_ns, raw.command.values, t0, n) if raw.command is not None else None
    return Resampled(t0, force, state, action, notes)

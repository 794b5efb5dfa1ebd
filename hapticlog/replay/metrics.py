"""The RMS differences hapticlog reports between a played (or generated) episode and a reference:
one definition for `hapticlog replay`, the Rerun comparison view and the experiment."""

from __future__ import annotations

from typing import Any, TypedDict

import numpy as np
import numpy.typing as npt

from hapticlog.episode import Episode


class EpisodeMetrics(TypedDict):
    """`episode_metrics`: a played episode against a reference, over the frames both have."""

    frames_compared: int
    motion_rmse_m: float
    normal_force_rmse_n: float
    force_rmse_n: float
    wrench_rmse: float


class TrackingError(TypedDict):
    """`tracking_error`: measured vs commanded position in the same frame, m."""

    mean_m: float
    p99_m: float
    max_m: float


def rmse(a: npt.NDArray[np.floating[Any]], b: npt.NDArray[np.floating[Any]]) -> float:
    """sqrt(mean over frames of ||a_t - b_t||^2), over the frames both (T, ...) arrays have."""
    n = min(len(a), len(b))
    d = np.asarray(a[:n], dtype=np.float64) - np.asarray(b[:n], dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum(d.reshape(n, -1) ** 2, axis=1))))


def episode_metrics(played: Episode, reference: Episode) -> EpisodeMetrics:
    """Frame-aligned from frame 0, over the frames both have:

    * motion_rmse_m: measured positions, xyz (m);
    * normal_force_rmse_n: fz (N);
    * force_rmse_n: the force vector (fx, fy, fz) (N);
    * wrench_rmse: all six channels, per-channel mean (N and N·m mixed).
    """
    n = min(len(played), len(reference))
    return {
        "frames_compared": int(n),
        "motion_rmse_m": rmse(played.state, reference.state),
        "normal_force_rmse_n": rmse(played.force[:, 2:3], reference.force[:, 2:3]),
        "force_rmse_n": rmse(played.force[:, :3], reference.force[:, :3]),
        "wrench_rmse": float(rmse(played.force, reference.force) / np.sqrt(6.0)),
    }


def tracking_error(played: Episode) -> TrackingError:
    """How closely the arm followed the commands: per frame, the distance between the measured
    position and the position commanded in the same frame (open loop: the lag is part of the error),
    mean, 99th percentile and maximum over the played frames, in metres."""
    d = np.linalg.norm(np.asarray(played.state, np.float64) - np.asarray(played.action, np.float64), axis=1)
    return {"mean_m": float(d.mean()), "p99_m": float(np.percentile(d, 99)), "max_m": float(d.max())}

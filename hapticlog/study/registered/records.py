"""The registered study's records as typed dicts: what a case's endpoints are, what a replicate's
record (replicates/rNN.json) holds. Typed dicts, not dataclasses: they are written to and read from
JSON as they are, and the analysis (statistics, failure_rule) and the report read them by key."""

from __future__ import annotations

from typing import Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt


class Endpoints(TypedDict):
    """One case's three endpoints (None where it failed) and its failure, if any."""

    force_rmse: float | None  # N
    z_rmse: float | None  # mm
    xyz_rmse: float | None  # mm
    failed: bool
    failure: str | None


class CaseRecord(Endpoints):
    """One model's motion on one test sponge of one split."""

    split: str
    model: str
    sponge: str


class ReplicateRecord(TypedDict):
    replicate: int
    seeds: dict[str, int]
    cases: list[CaseRecord]
    probe_r2: dict[str, list[float]]  # encoder -> R^2 for (log k, log mu)
    timing_s: dict[str, float]  # stage -> seconds, "total", and "side_by_side" (replicates at once)
    # in memory only (with keep_profiles): force profiles and latents for the figures, saved as .npz
    _arrays: NotRequired[dict[str, npt.NDArray[np.floating[Any]]]]

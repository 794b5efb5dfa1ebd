"""The study's typed records: a trained model (`Run`), what one generated motion is identified by
(`Case`, also the key of every playback) and what a playback gave (`Playback`). Frozen where they
are keys, so they hash, compare and pickle across the playback pool."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

DEMONSTRATION = "demonstration"  # the method name of a demonstration's own motion, played back


@dataclasses.dataclass(frozen=True)
class Case:
    """One motion: model (split, method, M, seed) on one test sponge; or a demonstration."""

    split: str
    method: str  # "baseline" | "pretrained" | DEMONSTRATION
    m: int | None  # pre-training set size; None for the baseline and demonstrations
    seed: int | None
    sponge: str

    @classmethod
    def demonstration(cls, sponge: str) -> Case:
        return cls("", DEMONSTRATION, None, None, sponge)


@dataclasses.dataclass(frozen=True)
class Run:
    """One step-2 model of the study and the folder its checkpoint is in."""

    split: str
    method: str  # "baseline" | "pretrained"
    m: int | None
    seed: int
    model_dir: Path

    def case(self, sponge: str) -> Case:
        return Case(self.split, self.method, self.m, self.seed, sponge)


@dataclasses.dataclass
class Playback:
    """A motion explored-then-played open loop: the measured wipe, or why it was refused."""

    key: Case
    completed: bool
    refused: str | None = None
    force: npt.NDArray[np.floating[Any]] | None = None  # (frames, 6) N, N m
    state: npt.NDArray[np.floating[Any]] | None = None  # (frames, 3) m
    peak_normal_force: float = float("nan")

    @property
    def played(self) -> bool:
        """Some frames were played (completed, or stopped by the force monitor); not refused."""
        return self.refused is None

    @property
    def frames(self) -> tuple[npt.NDArray[np.floating[Any]], npt.NDArray[np.floating[Any]]]:
        """(force, state) of a played playback; a refused one has none to give."""
        if self.force is None or self.state is None:
            raise HapticlogError(f"the playback of {self.key} has no frames ({self.refused})")
        return self.force, self.state

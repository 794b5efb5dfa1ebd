"""The study's configuration: the paper's Table I splits, its reported force RMSEs, the replay
limits every playback runs under, and `ExperimentConfig` (what `hapticlog experiment` sets)."""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable
from pathlib import Path

from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID

# Paper Table I: which grid sponges train and which test, by (stiffness level, friction level).
LevelRule = Callable[[int, int], bool]
SPLITS: dict[str, tuple[LevelRule, LevelRule]] = {
    "stiffness_interpolation": (lambda k, f: k in (1, 4), lambda k, f: k in (2, 3)),
    "stiffness_extrapolation": (lambda k, f: k in (2, 3), lambda k, f: k in (1, 4)),
    "friction_interpolation": (lambda k, f: f in (1, 3), lambda k, f: f == 2),
    "friction_extrapolation": (lambda k, f: f in (1, 2), lambda k, f: f == 3),
}
# Paper Table II, force-profile RMSE (N) on the real robot: (baseline, pre-trained M=1000).
PAPER_FORCE_RMSE = {
    "stiffness_interpolation": ((12.5, 5.1), (5.6, 2.2)),
    "stiffness_extrapolation": ((25.1, 22.9), (6.4, 3.6)),
    "friction_interpolation": ((9.0, 0.6), (5.4, 0.4)),
    "friction_extrapolation": ((13.2, 5.0), (4.4, 1.7)),
}
# The study plays back exactly what each model generated, as the paper does, so in simulation the
# safety limits of `hapticlog replay` are relaxed: the force stop (60 N by default) is raised, the
# box reaches 8 cm below the table top (4 cm by default), and the acceleration limit (6 m/s^2,
# which a one-layer decoder's sample-to-sample ripple of ~0.1 mm already exceeds) is raised to the
# arm's own hard limit (12 m/s^2, IIWA_HARD_LIMITS: no replay may exceed it); the speed limit
# stays. A motion still refused is reported as such and left out of the force RMSE (its motion
# RMSE still counts).
# Simulation processes: 2, or fewer on a machine with fewer CPUs (more than the CPUs are refused).
DEFAULT_WORKERS = min(2, os.cpu_count() or 1)

# The arm as both studies ran it, before recordings kept their lift (issue 25): the lift after each
# exploration in 10 frames (steps up to 7.5 mm), and no step limit on the arm (lab_iiwa's
# max_relative_target None). Kept so that main re-runs the registered results bit for bit.
STUDY_LIFT_FRAMES = 10
STUDY_MAX_RELATIVE_TARGET = None

STUDY_LIMITS = {"max_force": 400.0, "max_normal_force": 400.0, "below": 0.08, "max_acceleration": 12.0}


def split_sponges(split: str) -> tuple[list[str], list[str]]:
    train_rule, test_rule = SPLITS[split]
    levels = {n: s.levels for n, s in GRID.items() if s.levels is not None}  # all of GRID: grid sponges
    train = [n for n, lv in levels.items() if train_rule(*lv)]
    test = [n for n, lv in levels.items() if test_rule(*lv)]
    return train, test


@dataclasses.dataclass
class ExperimentConfig:
    out: Path
    explore_episodes: int = 1000
    m_values: tuple[int, ...] = (10, 200, 1000)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    splits: tuple[str, ...] = tuple(SPLITS)
    workers: int = DEFAULT_WORKERS
    explore_root: Path | None = None
    demo_root: Path | None = None
    data_seed: int = 0
    probe_episodes: int = 200
    pretrain_epochs: int | None = None  # None: the paper's 200
    lfd_epochs: int | None = None  # None: the paper's 10000
    exploratory_actions: bool = True  # Fig. 7: encoders on pressing only / lateral only
    rrd: Path | None = None  # a Rerun recording of one test sponge's generated vs reference motion
    progress: bool = dataclasses.field(default_factory=lambda: sys.stderr.isatty())  # bars only on a terminal

    def __post_init__(self) -> None:
        from hapticlog.record.workers import check_workers

        self.out = Path(self.out)
        check_workers(self.workers)
        unknown = [s for s in self.splits if s not in SPLITS]
        if unknown:
            raise HapticlogError(f"unknown split {unknown[0]!r}; splits are {', '.join(SPLITS)}")
        if max(self.m_values) > self.explore_episodes:
            raise HapticlogError(f"M={max(self.m_values)} needs at least that many exploration episodes")

"""Datasets that LeRobot records from hapticlog's arms get hapticlog's schema.

LeRobot 0.6.1 turns a robot's scalar observation features into ONE `observation.state` vector
(lerobot.utils.feature_utils.hw_to_dataset_features, called by
lerobot.datasets.pipeline_features.aggregate_pipeline_dataset_features), and lerobot-record's
command line offers no way to pass the robot-observation processor that could regroup them
(`record()` takes processors only as Python arguments). So the arm's x..tz would be recorded as
one (9,) `observation.state`, which hapticlog and the haptic_lfd policy refuse.

`install_feature_groups()` wraps the function aggregate_pipeline_dataset_features calls: for an
observation whose scalar keys are exactly those of pybullet_iiwa / lab_iiwa it returns
hapticlog's groups (`observation.force` (6,) fx..tz, `observation.state` (3,) x, y, z, and
`label.sponge` (3,), the sponge label, hapticlog.dataset.labels.SPONGE_KEY); every other robot's
features are passed through to LeRobot's function unchanged. LeRobot's build_dataset_frame then
fills each `observation.*` group by its names.

The label is `label.sponge`, as in every dataset hapticlog's own writer makes, so that no policy
takes it as input (LeRobot's policy features are the `observation*` and `action*` keys) and
LeRobot's merge, which compares features exactly, accepts a recording beside a `hapticlog record`
dataset. But LeRobot's build_dataset_frame fills only the features whose key starts with the
prefix it is given (`observation`, `action`), so `install_feature_groups()` also wraps the name
lerobot-record's record_loop calls (lerobot.scripts.lerobot_record.build_dataset_frame, where it
is looked up, when that module is loaded): for the observation frame of a feature set holding
hapticlog's `label.sponge` it adds the label from the observation, and returns LeRobot's frame
unchanged for every other feature set and for the action frame. Recordings made before carry
the label as `observation.sponge` (hapticlog.dataset.lerobot_recorded.RECORDED_SPONGE_KEY),
still read.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np
from lerobot.datasets import pipeline_features
from lerobot.utils.constants import OBS_STR

from hapticlog.dataset.labels import SPONGE_KEY
from hapticlog.episode import FORCE_KEY, POSITION_NAMES, STATE_KEY, WRENCH_NAMES
from hapticlog.lerobot_version import check_lerobot_version, require
from hapticlog.sponges import SPONGE_NAMES

HAPTICLOG_GROUPS = {FORCE_KEY: WRENCH_NAMES, STATE_KEY: POSITION_NAMES, SPONGE_KEY: SPONGE_NAMES}
_ARM_KEYS = frozenset(name for names in HAPTICLOG_GROUPS.values() for name in names)

Features = dict[str, dict[str, Any]]  # a LeRobot feature set: {key: {"dtype", "shape", "names", ...}}
HwToFeatures = Callable[[dict[str, Any], str, bool], Features]  # pipeline_features.hw_to_dataset_features
BuildFrame = Callable[[Features, dict[str, Any], str], dict[str, Any]]  # lerobot_record.build_dataset_frame


def _grouped(original: HwToFeatures, hw_features: dict[str, Any], prefix: str, use_video: bool = True) -> Features:
    scalars = {k for k, v in hw_features.items() if v is float}
    if prefix != OBS_STR or scalars != _ARM_KEYS:
        return original(hw_features, prefix, use_video)
    out = {
        key: {"dtype": "float32", "shape": (len(names),), "names": list(names)}
        for key, names in HAPTICLOG_GROUPS.items()
    }
    rest = {k: v for k, v in hw_features.items() if k not in scalars}  # cameras, if a config adds any
    if rest:
        out.update(original(rest, prefix, use_video))
    return out


def _labelled(original: BuildFrame, ds_features: Features, values: dict[str, Any], prefix: str) -> dict[str, Any]:
    frame = original(ds_features, values, prefix)
    spec = ds_features.get(SPONGE_KEY)
    names = spec.get("names") if isinstance(spec, dict) else None
    if prefix != OBS_STR or names != list(SPONGE_NAMES) or not all(name in values for name in names):
        return frame
    frame[SPONGE_KEY] = np.array([values[name] for name in names], dtype=np.float32)
    return frame


def _record_modules() -> list[ModuleType]:
    """lerobot-record's module(s), if loaded: its console script imports it before LeRobot imports
    the plugins; `python -m` runs it as __main__. Empty in every other program."""
    modules = (sys.modules.get(name) for name in ("lerobot.scripts.lerobot_record", "__main__"))
    return [m for m in modules if m is not None and callable(getattr(m, "record_loop", None))]


def install_frame_label(module: ModuleType) -> None:
    """Idempotent: wrap `build_dataset_frame` in lerobot-record's `module` once."""
    require(module, "build_dataset_frame")
    current = module.build_dataset_frame
    if getattr(current, "_hapticlog_label", False):
        return
    wrapped = functools.wraps(current)(functools.partial(_labelled, current))
    wrapped._hapticlog_label = True  # type: ignore[attr-defined]
    module.build_dataset_frame = wrapped  # type: ignore[attr-defined]  # set on LeRobot's module


def install_feature_groups() -> None:
    """Idempotent: wrap pipeline_features.hw_to_dataset_features once, and lerobot-record's
    build_dataset_frame if lerobot-record is the program."""
    check_lerobot_version()
    require(pipeline_features, "hw_to_dataset_features")
    for module in _record_modules():
        install_frame_label(module)
    current = pipeline_features.hw_to_dataset_features
    if getattr(current, "_hapticlog_groups", False):
        return
    wrapped = functools.wraps(current)(functools.partial(_grouped, current))
    wrapped._hapticlog_groups = True  # type: ignore[attr-defined]
    pipeline_features.hw_to_dataset_features = wrapped

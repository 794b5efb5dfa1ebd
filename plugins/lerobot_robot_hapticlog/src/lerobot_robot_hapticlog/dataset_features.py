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
`observation.sponge` (3,), the sponge label); every other robot's features are passed through to
LeRobot's function unchanged. LeRobot's build_dataset_frame then fills each group by its names.
"""

from __future__ import annotations

import functools

from lerobot.datasets import pipeline_features
from lerobot.utils.constants import OBS_STR

from hapticlog.dataset.lerobot_recorded import RECORDED_SPONGE_KEY
from hapticlog.episode import FORCE_KEY, POSITION_NAMES, STATE_KEY, WRENCH_NAMES
from hapticlog.lerobot_version import check_lerobot_version, require
from hapticlog.sponges import SPONGE_NAMES

HAPTICLOG_GROUPS = {FORCE_KEY: WRENCH_NAMES, STATE_KEY: POSITION_NAMES, RECORDED_SPONGE_KEY: SPONGE_NAMES}
_ARM_KEYS = frozenset(name for names in HAPTICLOG_GROUPS.values() for name in names)


def _grouped(original, hw_features: dict, prefix: str, use_video: bool = True) -> dict:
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


def install_feature_groups() -> None:
    """Idempotent: wrap pipeline_features.hw_to_dataset_features once."""
    check_lerobot_version()
    require(pipeline_features, "hw_to_dataset_features")
    current = pipeline_features.hw_to_dataset_features
    if getattr(current, "_hapticlog_groups", False):
        return
    wrapped = functools.wraps(current)(functools.partial(_grouped, current))
    wrapped._hapticlog_groups = True
    pipeline_features.hw_to_dataset_features = wrapped

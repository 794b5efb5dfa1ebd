"""Datasets recorded by LeRobot's own `lerobot-record` from hapticlog's arms, read as hapticlog's.

With hapticlog's LeRobot plugins (plugins/, docs/lerobot.md) lerobot-record writes hapticlog's
schema (`observation.force`, `observation.state`, `action`) plus `observation.sponge`, the
sponge the robot was given (`--robot.sponge`), constant over each episode. What LeRobot does not
write is hapticlog's own metadata, so the reader (hapticlog.dataset) takes it from the recording
instead, with nothing converted or added to the folder:

* meta/hapticlog.json absent: a dataset whose info.json names robot_type pybullet_iiwa or lab_iiwa
  and has `observation.sponge` is a `demo` dataset (what the hapticlog_demonstrator teleoperator
  records) -- `lerobot_recorded_meta`;
* meta/sponges.jsonl absent: each episode's sponge is its `observation.sponge`, as for every
  hapticlog dataset (hapticlog.dataset.labels).
"""

from __future__ import annotations

import json
from pathlib import Path

from hapticlog.dataset.labels import SPONGE_KEY, feature_kind

ROBOT_TYPES = ("pybullet_iiwa", "lab_iiwa")


def _info(root: Path) -> dict:
    try:
        info = json.loads((root / "meta/info.json").read_text())
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def is_lerobot_recorded(root: str | Path) -> bool:
    info = _info(Path(root))
    # hapticlog's own datasets carry the label feature too, with their kind (dataset.labels)
    features = info.get("features") or {}
    return info.get("robot_type") in ROBOT_TYPES and SPONGE_KEY in features and feature_kind(info) is None


def lerobot_recorded_meta(root: str | Path) -> dict | None:
    """hapticlog's dataset metadata for a lerobot-record recording of hapticlog's arm, else None."""
    root = Path(root)
    if not is_lerobot_recorded(root):
        return None
    return {
        "kind": "demo",
        "format_version": 1,
        "recording": {"robot": _info(root)["robot_type"], "recorded_by": "lerobot-record"},
    }

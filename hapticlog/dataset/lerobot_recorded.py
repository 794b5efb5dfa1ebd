"""Datasets recorded by LeRobot's own `lerobot-record` from hapticlog's arms, read as hapticlog's.

With hapticlog's LeRobot plugins (plugins/, docs/lerobot.md) lerobot-record writes hapticlog's
schema (`observation.force`, `observation.state`, `action`) plus `observation.sponge`, the
sponge the robot was given (`--robot.sponge`), constant over each episode. What LeRobot does not
write is hapticlog's own metadata, so the reader (hapticlog.dataset) takes it from the recording
instead, with nothing converted or added to the folder:

* meta/hapticlog.json absent: a dataset whose info.json names robot_type pybullet_iiwa or lab_iiwa
  and has `observation.sponge` is a recording of one of hapticlog's operators; its kind is the one
  the teleoperator plugin marked in that feature's `info` (RECORDED_KIND_KEY) at record time (`demo` for
  hapticlog_demonstrator, `replay` for hapticlog_policy; `demo` for recordings made before the
  mark) -- `lerobot_recorded_meta`;
* meta/sponges.jsonl absent: each episode's sponge is its `observation.sponge`, as for every
  hapticlog dataset (hapticlog.dataset.labels);
* the frames are read in hapticlog's alignment (`align_frames`): LeRobot stores each frame's
  observation read BEFORE its action, hapticlog the one measured AFTER it, so LeRobot's
  observation k+1 is hapticlog's observation k. The reader pairs them that way (an episode of N
  LeRobot frames is read as N-1 hapticlog frames, the operators record one frame more for it) and
  labels the phases by the protocol's frame numbers (lerobot-record gives every frame one task).
  The metadata says so (`recording.alignment`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hapticlog.dataset.files import HAPTICLOG_META
from hapticlog.dataset.labels import SPONGE_KEY, feature_kind
from hapticlog.episode import protocol_phases
from hapticlog.errors import HapticlogError

ROBOT_TYPES = ("pybullet_iiwa", "lab_iiwa")
RECORDED_KIND_KEY = "hapticlog_lerobot_record_kind"  # in observation.sponge's info, set at record time
ALIGNMENT = "observation k+1 read as frame k (LeRobot stores the observation before each action); phases by frame"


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


def in_lerobot_alignment(root: str | Path) -> bool:
    """True for a lerobot-record recording read through lerobot_recorded_meta (no meta/hapticlog.json):
    its frames are stored in LeRobot's alignment. A dataset hapticlog wrote never is, whatever its
    meta/hapticlog.json copies from a source."""
    return not (Path(root) / HAPTICLOG_META).exists() and is_lerobot_recorded(root)


def _marked(info: dict) -> str | None:
    extra = ((info.get("features") or {}).get(SPONGE_KEY) or {}).get("info")
    kind = extra.get(RECORDED_KIND_KEY) if isinstance(extra, dict) else None
    return kind if kind in ("demo", "replay") else None


def lerobot_recorded_meta(root: str | Path) -> dict | None:
    """hapticlog's dataset metadata for a lerobot-record recording of hapticlog's arm, else None."""
    root = Path(root)
    if not is_lerobot_recorded(root):
        return None
    info = _info(root)
    return {
        "kind": _marked(info) or "demo",
        "format_version": 1,
        "recording": {"robot": info["robot_type"], "recorded_by": "lerobot-record", "alignment": ALIGNMENT},
    }


def align_frames(cols: dict[str, np.ndarray], observation_keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """LeRobot-recorded columns (in episode, frame order) in hapticlog's alignment: each episode's
    observations from its second frame on, paired with the actions from its first frame on (its
    last action, sent after the last measurement, is dropped), and the protocol's phases."""
    ep = cols["episode_index"]
    first = np.r_[True, ep[1:] != ep[:-1]]
    last = np.r_[ep[1:] != ep[:-1], True]
    if np.any(first & last):
        raise HapticlogError(f"episode {ep[first & last][0]} has one frame: no observation after its action")
    out = {key: (v[~first] if key in observation_keys else v[~last]) for key, v in cols.items()}
    out["phase"] = protocol_phases(out["frame_index"])
    return out

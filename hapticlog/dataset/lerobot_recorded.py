"""Datasets recorded by LeRobot's own `lerobot-record` from hapticlog's arms, read as hapticlog's.

With hapticlog's LeRobot plugins (plugins/, docs/lerobot.md) lerobot-record writes hapticlog's
schema (`observation.force`, `observation.state`, `action`) plus `label.sponge`, the
sponge the robot was given (`--robot.sponge`), constant over each episode (recordings made
before carry it as `observation.sponge`, RECORDED_SPONGE_KEY, still read). What LeRobot does not
write is hapticlog's own metadata, so the reader (hapticlog.dataset) takes it from the recording
instead, with nothing converted or added to the folder:

* meta/hapticlog.json absent: a dataset whose info.json names robot_type pybullet_iiwa or lab_iiwa
  and has a sponge label (`label.sponge`, or `observation.sponge` in older ones) is a recording of one of hapticlog's operators; its kind is the one
  the teleoperator plugin marked in that feature's `info` at record time (`demo` for
  hapticlog_demonstrator, `replay` for hapticlog_policy; `demo` for recordings made before the
  mark) -- `lerobot_recorded_meta`. The mark is hapticlog's one kind mark, `hapticlog_kind`, the
  same that hapticlog's writer puts there (dataset.labels), so LeRobot's merge, which compares the
  features' `info` exactly, accepts a recording and a `hapticlog record demo` dataset together
  (and still refuses a demo beside an exploration). Recordings made before that carry
  OLD_RECORDED_KIND_KEY instead, still read. Which recorder made an episode is not a mark: it is in
  the episode itself, its length (`recorded_by_lerobot_record`): the operators record one frame
  more than the protocol (2401 frames, 2001 without the exploration), hapticlog's own episodes are
  the protocol's (400, 2000, 2400). A dataset LeRobot's merge made of both is refused in one line
  (`mixed_alignment`): its episodes are in two frame alignments and reading them as one would
  shift one of the two by a frame;
* meta/sponges.jsonl absent: each episode's sponge is its label feature, as for every hapticlog
  dataset (hapticlog.dataset.labels): `label.sponge`, which no policy takes as input, the key
  hapticlog's own writer uses too (the robot plugin adds it to the frames lerobot-record builds,
  which LeRobot fills from `observation.*` and `action*` features only); `observation.sponge` in
  recordings made before;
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
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.dataset.files import HAPTICLOG_META
from hapticlog.dataset.labels import OLD_SPONGE_KEY, feature_kind, sponge_key
from hapticlog.episode import (
    APPROACH_FRAMES,
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    LIFT_FRAMES,
    RETREAT_FRAMES,
    protocol_phases,
)
from hapticlog.errors import HapticlogError

ROBOT_TYPES = ("pybullet_iiwa", "lab_iiwa")
# the sponge label's key in lerobot-record's recordings made before the plugins wrote
# dataset.labels.SPONGE_KEY (`label.sponge`, no policy's input) as hapticlog's own writer does:
# `observation.sponge`, read (sponge_key), never written; and where older recordings kept their mark
RECORDED_SPONGE_KEY = OLD_SPONGE_KEY
# the mark lerobot-record recordings carried in observation.sponge's info before they carried
# hapticlog_kind (dataset.labels.KIND_INFO_KEY): read, never written
OLD_RECORDED_KIND_KEY = "hapticlog_lerobot_record_kind"
ALIGNMENT = "observation k+1 read as frame k (LeRobot stores the observation before each action); phases by frame"


def _info(root: Path) -> dict[str, Any]:
    try:
        info = json.loads((root / "meta/info.json").read_text())
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


# The lengths of a lerobot-record episode of hapticlog's operators (record_checks.episode_frames), each
# with the transit frames it records before its wipe (hapticlog.episode; a recording's phases come from
# its frame numbers): the protocol's frames and the one more LeRobot's alignment needs, and the lift
# (and the policy's approach and retreat) recorded since issue 25; without them in recordings made
# before, or from the wipe (`--teleop.explore=false`, no lift). hapticlog's own episodes are never these.
LEROBOT_RECORD_TRANSIT = {
    DEMO_FRAMES + 1 + LIFT_FRAMES: LIFT_FRAMES,  # hapticlog_demonstrator
    DEMO_FRAMES + 1 + LIFT_FRAMES + APPROACH_FRAMES + RETREAT_FRAMES: LIFT_FRAMES + APPROACH_FRAMES,  # hapticlog_policy
    DEMO_FRAMES + 1: 0,  # either, recorded before issue 25
    DEMO_FRAMES + 1 - EXPLORATION_FRAMES: 0,  # hapticlog_demonstrator --teleop.explore=false
}
LEROBOT_RECORD_LENGTHS = tuple(LEROBOT_RECORD_TRANSIT)


def _old_marked(info: dict[str, Any]) -> str | None:
    extra = ((info.get("features") or {}).get(RECORDED_SPONGE_KEY) or {}).get("info")
    kind = extra.get(OLD_RECORDED_KIND_KEY) if isinstance(extra, dict) else None
    return kind if kind in ("demo", "replay") else None


def episode_lengths(root: Path) -> list[int]:
    """Each episode's length from meta/episodes (LeRobot's per-episode metadata), [] if unreadable
    (the reader's own checks refuse a damaged one, naming the file)."""
    import pyarrow.parquet as pq

    try:
        return [
            int(n)
            for p in sorted((root / "meta/episodes").glob("*/*.parquet"))
            for n in pq.read_table(p, columns=["length"]).column("length").to_pylist()
        ]
    except Exception:
        return []


def recorded_by_lerobot_record(root: Path) -> list[bool]:
    """Per episode: whether lerobot-record recorded it (LeRobot's frame alignment), by its length."""
    return [n in LEROBOT_RECORD_LENGTHS for n in episode_lengths(root)]


def _candidate(info: dict[str, Any]) -> bool:
    features = info.get("features") or {}
    return info.get("robot_type") in ROBOT_TYPES and sponge_key(features) is not None


def mixed_alignment(root: str | Path) -> str | None:
    """One line refusing a dataset, without meta/hapticlog.json, whose episodes were recorded by both
    lerobot-record and hapticlog (what LeRobot's merge of the two makes), else None."""
    root = Path(root)
    if (root / HAPTICLOG_META).exists() or not _candidate(_info(root)):
        return None
    by_lerobot = recorded_by_lerobot_record(root)
    if all(by_lerobot) or not any(by_lerobot):
        return None
    a, b = by_lerobot.index(True), by_lerobot.index(False)
    return (
        f"{root} holds episodes recorded by lerobot-record (episode {a}, LeRobot's frame alignment: each "
        f"observation read before its action) and by hapticlog (episode {b}, the observation measured after "
        "it), as LeRobot's merge makes them, and reading them as one would shift one of the two by a frame: "
        "merge them with `hapticlog dataset merge`, which reads each source in its own alignment"
    )


def is_lerobot_recorded(root: str | Path) -> bool:
    root = Path(root)
    info = _info(root)
    if not _candidate(info):
        return False
    if _old_marked(info) is not None or feature_kind(info) is None:
        return True  # an older recording's mark, or one made before any mark
    # hapticlog_kind: written by both recorders; a recording's episodes have lerobot-record's lengths
    by_lerobot = recorded_by_lerobot_record(root)
    return bool(by_lerobot) and all(by_lerobot)


def in_lerobot_alignment(root: str | Path) -> bool:
    """True for a lerobot-record recording read through lerobot_recorded_meta (no meta/hapticlog.json):
    its frames are stored in LeRobot's alignment. A dataset hapticlog wrote never is, whatever its
    meta/hapticlog.json copies from a source."""
    return not (Path(root) / HAPTICLOG_META).exists() and is_lerobot_recorded(root)


def lerobot_recorded_meta(root: str | Path) -> dict[str, Any] | None:
    """hapticlog's dataset metadata for a lerobot-record recording of hapticlog's arm, else None."""
    root = Path(root)
    if not is_lerobot_recorded(root):
        return None
    info = _info(root)
    kind = _old_marked(info) or feature_kind(info)
    return {
        "kind": kind if kind in ("demo", "replay") else "demo",
        "format_version": 1,
        "recording": {"robot": info["robot_type"], "recorded_by": "lerobot-record", "alignment": ALIGNMENT},
    }


def align_frames(cols: dict[str, npt.NDArray[Any]], observation_keys: tuple[str, ...]) -> dict[str, npt.NDArray[Any]]:
    """LeRobot-recorded columns (in episode, frame order) in hapticlog's alignment: each episode's
    observations from its second frame on, paired with the actions from its first frame on (its
    last action, sent after the last measurement, is dropped), and the protocol's phases."""
    ep = cols["episode_index"]
    first = np.r_[True, ep[1:] != ep[:-1]]
    last = np.r_[ep[1:] != ep[:-1], True]
    if np.any(first & last):
        raise HapticlogError(f"episode {ep[first & last][0]} has one frame: no observation after its action")
    out = {key: (v[~first] if key in observation_keys else v[~last]) for key, v in cols.items()}
    # each episode's transit frames before its wipe, by its length (LEROBOT_RECORD_TRANSIT)
    starts = np.flatnonzero(first)
    lengths = np.diff(np.r_[starts, len(ep)])
    transit = np.repeat([LEROBOT_RECORD_TRANSIT.get(int(n), 0) for n in lengths], lengths - 1)
    out["phase"] = protocol_phases(out["frame_index"], transit)
    return out

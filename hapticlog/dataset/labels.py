"""Sponge labels and the dataset kind, carried in the data so that LeRobot's tools keep them.

LeRobot's `delete_episodes`, `split_dataset`, `merge_datasets` and `aggregate_datasets` (and
`lerobot-edit-dataset`) rewrite a dataset from its features, frames, tasks and per-episode
metadata; they drop every other file in `meta/`, hapticlog's `meta/sponges.jsonl` and
`meta/hapticlog.json` included. So every dataset hapticlog writes also carries:

* `label.sponge` (3,) float32 (stiffness, lateral friction, spinning friction), constant over
  each episode: the episode's sponge, moved with its frames by every tool. LeRobot's per-episode
  statistics of it (meta/episodes, min == max) give each episode's label by its own
  `episode_index`, without reading the frames.
* the dataset kind in that feature's `info` (`{"hapticlog_kind": "demo"}`): info.json's features
  are copied verbatim by every tool, and `aggregate_datasets` refuses to merge datasets whose
  features differ, so an exploration and a demo dataset can never be merged into one.

Why `label.sponge` and not `observation.sponge`: LeRobot builds a policy's inputs from every
feature whose key starts with `observation` (lerobot.utils.feature_utils.dataset_to_policy_features,
as lerobot-train does) and skips a key that starts with neither `observation` nor `action`, so a
policy trained on an `observation.sponge` dataset is handed the answer. `label.` names what the
feature is, keeps LeRobot's dotted naming, and leaves room for other labels.

`observation.sponge` (OLD_SPONGE_KEY) is still read, and kept: datasets written before the rename
carry it, and an append keeps a dataset's one schema, so hapticlog's writer appends it to such a
dataset, and lerobot-record recordings made through hapticlog's plugins before they wrote
`label.sponge` carry it (LeRobot's recorder builds each frame from the features that start with
`observation` or `action` only; the robot plugin now adds the label to its frames).
`meta/sponges.jsonl` stays as the record of each episode's extras (the demonstrator's seed, a
replay's metrics, a bag's provenance) and of exact float64 values; when present, every line is
checked against its episode's label in the data and a disagreement is refused (a stale file
copied next to an edited dataset). When absent the labels in the data are used.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.dataset.files import RESTORE, SPONGES_META, one_line
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, SPONGE_NAMES, Sponge

SPONGE_KEY = "label.sponge"  # what hapticlog's writer gives a new dataset
OLD_SPONGE_KEY = "observation.sponge"  # older datasets and lerobot-record recordings: a policy input
SPONGE_KEYS = (SPONGE_KEY, OLD_SPONGE_KEY)
KIND_INFO_KEY = "hapticlog_kind"
DROP_SPONGES = f"delete {SPONGES_META} to use the labels in the data"


def sponge_key(features: dict[str, Any] | None) -> str | None:
    """The key of the sponge label among a dataset's `features` (SPONGE_KEYS), or None."""
    return next((key for key in SPONGE_KEYS if key in (features or {})), None)


def sponge_feature(kind: str | None) -> dict[str, Any]:
    """The sponge label's feature spec (under SPONGE_KEY in a new dataset) of `kind`."""
    spec: dict[str, Any] = {"dtype": "float32", "shape": (3,), "names": list(SPONGE_NAMES)}
    if kind is not None:
        spec["info"] = {KIND_INFO_KEY: kind}
    return spec


def feature_kind(info: dict[str, Any]) -> str | None:
    """The kind recorded in info.json's sponge label feature, or None."""
    features = info.get("features") or {}
    spec = features.get(sponge_key(features) or SPONGE_KEY)
    extra = spec.get("info") if isinstance(spec, dict) else None
    kind = extra.get(KIND_INFO_KEY) if isinstance(extra, dict) else None
    return kind if isinstance(kind, str) else None


def sponge_values(sponge: Sponge, frames: int) -> npt.NDArray[np.float32]:
    """The (frames, 3) float32 sponge label column of one episode."""
    return np.tile(np.asarray(sponge.values, dtype=np.float32), (frames, 1))


def _grid_sponge(values: npt.NDArray[np.floating[Any]]) -> Sponge | None:
    # float32 in the dataset: equal to a grid sponge to float32 precision
    for s in GRID.values():
        if np.array_equal(values, np.asarray(s.values, dtype=np.float32).astype(float)):
            return s
    return None


def data_sponges(root: Path, total: int, key: str = SPONGE_KEY) -> list[Sponge]:
    """The sponges of episodes 0..total-1 from the label feature `key`, found by each row's own
    episode_index in LeRobot's per-episode statistics (min and max must agree: one sponge per
    episode). A grid sponge comes back with its name and exact values, any other with its float32
    values."""
    import pyarrow.parquet as pq

    lo_col, hi_col = f"stats/{key}/min", f"stats/{key}/max"
    by_episode: dict[int, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}  # (min, max)
    for path in sorted((root / "meta/episodes").glob("chunk-*/file-*.parquet")):
        try:
            rows = pq.read_table(
                path, columns=["episode_index", lo_col, hi_col], page_checksum_verification=True
            ).to_pylist()
        except Exception as err:  # pyarrow raises several types for a missing column or damaged file
            raise HapticlogError(f"{path}: no {key} statistics ({one_line(err)}); {RESTORE}") from None
        for row in rows:
            by_episode[row["episode_index"]] = (np.asarray(row[lo_col], float), np.asarray(row[hi_col], float))
    sponges = []
    for i in range(total):
        if i not in by_episode:
            raise HapticlogError(f"{root}: meta/episodes has no {key} statistics for episode {i}; {RESTORE}")
        lo, hi = by_episode[i]
        if lo.shape != (3,) or not np.array_equal(lo, hi):
            raise HapticlogError(
                f"{root}: episode {i}'s {key} changes within the episode ({lo.tolist()} .. {hi.tolist()}); "
                "record one sponge per episode"
            )
        sponge = _grid_sponge(lo)
        if sponge is None:
            try:
                stiffness, lateral, spinning = map(float, lo)
                sponge = Sponge(stiffness, lateral, spinning)
            except ValueError as err:
                raise HapticlogError(f"{root}: episode {i}'s {key}: {err}") from None
        sponges.append(sponge)
    return sponges


def _jsonl_records(root: Path, total: int) -> list[tuple[dict[str, Any], Sponge]]:
    """The first `total` lines of meta/sponges.jsonl, each parsed and checked to name its episode;
    lines past them must continue the numbering (an uncommitted commit's, removed by repair)."""
    path = root / SPONGES_META
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise HapticlogError(f"{path} is missing or damaged ({one_line(err)}); {RESTORE}") from None
    if len(lines) < total:
        raise HapticlogError(f"{root}: {SPONGES_META} lists {len(lines)} sponges for {total} episodes; {RESTORE}")
    out = []
    for i, line in enumerate(lines):
        try:
            record = json.loads(line)
            sponge = Sponge.from_json(record) if i < total else None
        except ValueError as err:  # json.JSONDecodeError is one
            if i >= total:
                break  # a torn line of an uncommitted commit
            raise HapticlogError(
                f"{path} line {i + 1} (episode {i}): {' '.join(str(err).split())}; {RESTORE}"
            ) from None
        label = record.get("episode_index") if isinstance(record, dict) else None
        if label != i:
            raise HapticlogError(f"{path} line {i + 1} is labelled episode {label!r}, expected {i}; {RESTORE}")
        if sponge is not None:
            out.append((record, sponge))
    return out


def read_sponges(root: Path, info: dict[str, Any]) -> tuple[list[dict[str, Any]], list[Sponge]]:
    """(records, sponges) of the committed episodes, each label checked against its episode.

    With a sponge label feature (SPONGE_KEYS) in the data, that is the label; a meta/sponges.jsonl
    line must name the same episode and the same sponge (to float32 precision), else one line
    refuses it.
    Without it (datasets written before labels travelled), meta/sponges.jsonl is the label."""
    total = info["total_episodes"]
    key = sponge_key(info.get("features"))
    in_data = key is not None
    if key is not None:
        sponges = data_sponges(root, total, key)
        if not (root / SPONGES_META).exists():
            return [{"episode_index": i, **s.to_json()} for i, s in enumerate(sponges)], sponges
    records = _jsonl_records(root, total)
    if in_data:
        for i, ((_, listed), carried) in enumerate(zip(records, sponges, strict=True)):
            if not np.array_equal(np.asarray(listed.values, np.float32), np.asarray(carried.values, np.float32)):
                raise HapticlogError(
                    f"{root / SPONGES_META} line {i + 1} labels episode {i} {_label(listed)}, but the episode's "
                    f"{key} is {_label(carried)}: the file does not belong to these episodes (a dataset "
                    f"edited by another tool?); {DROP_SPONGES}"
                )
    return [r for r, _ in records], [s for _, s in records]


def _label(sponge: Sponge) -> str:
    values = ", ".join(f"{v:g}" for v in sponge.values)
    return f"{sponge.name} ({values})" if sponge.name else f"({values})"


def committed_sponge_lines(root: Path, info: dict[str, Any]) -> list[str]:
    """The meta/sponges.jsonl lines of the `info["total_episodes"]` committed episodes; rebuilt from
    the labels in the data when the file is gone (a dataset LeRobot's tools rewrote)."""
    path = root / SPONGES_META
    if path.exists():
        return path.read_text().splitlines()[: info["total_episodes"]]
    records, _ = read_sponges(root, info)
    return [json.dumps(record) for record in records]

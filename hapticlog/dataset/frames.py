"""One commit's episodes laid out as LeRobot v3.0 stores them: the data file's frame columns
(hapticlog's features plus LeRobot's index columns) and the episodes-metadata rows with each
episode's stats. Written to disk by hapticlog.dataset.writer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.dataset.labels import SPONGE_KEYS, sponge_values
from hapticlog.dataset.lerobot_format import episode_stats_fast
from hapticlog.episode import ACTION_KEY, FORCE_KEY, FPS, PHASES, STATE_KEY, Episode
from hapticlog.sponges import Sponge


def frames_and_rows(
    episodes: Sequence[tuple[Episode, Sponge]],
    names: Sequence[str],
    tasks: dict[str, int],
    chunk: int,
    file: int,
    first_episode: int,
    first_frame: int,
) -> tuple[dict[str, npt.NDArray[Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """The columns `names` of one data file holding `episodes` (numbered from `first_episode`, their
    frames from `first_frame`), the episodes-metadata rows pointing into data file (chunk, file), and
    each episode's stats."""
    phase_to_task = np.array([tasks.get(p, -1) for p in PHASES], dtype=np.int64)
    columns: dict[str, list[npt.NDArray[Any]]] = {k: [] for k in names}
    rows: list[dict[str, Any]] = []
    episode_stats: list[dict[str, Any]] = []
    frame = first_frame
    for offset, (ep, sponge) in enumerate(episodes):
        n = len(ep)
        ep_index = first_episode + offset
        buffer = {
            FORCE_KEY: ep.force,
            STATE_KEY: ep.state,
            ACTION_KEY: ep.action,
            "timestamp": (np.arange(n) / FPS).astype(np.float32),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, ep_index, dtype=np.int64),
            "index": np.arange(frame, frame + n, dtype=np.int64),
            "task_index": phase_to_task[ep.phase],
        }
        # under the dataset's one label key (an append to an older dataset keeps observation.sponge)
        buffer |= dict.fromkeys(SPONGE_KEYS, sponge_values(sponge, n))
        buffer = {key: buffer[key] for key in columns}
        for key in columns:
            columns[key].append(buffer[key])
        stats = episode_stats_fast(buffer)
        episode_stats.append(stats)
        row = {
            "episode_index": ep_index,
            "tasks": [PHASES[i] for i in dict.fromkeys(ep.phase.tolist())],
            "length": n,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": frame,
            "dataset_to_index": frame + n,
        }
        # flatten_dict({"stats": stats})'s keys, in its order, without its recursion per episode
        row.update({f"stats/{key}/{name}": v.tolist() for key, st in stats.items() for name, v in st.items()})
        row["meta/episodes/chunk_index"] = chunk
        row["meta/episodes/file_index"] = file
        rows.append(row)
        frame += n
    return {k: np.concatenate(v) for k, v in columns.items()}, rows, episode_stats

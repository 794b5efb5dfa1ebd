"""Reading hapticlog datasets back fast without lerobot.datasets: `HapticDataset` (episodes,
sponges, meta) and `read_hapticlog_meta`, each read checked against the last commit."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from hapticlog.dataset.files import FORMAT_VERSION, HAPTICLOG_META, KINDS, RESTORE, a_dataset, one_line, read_json
from hapticlog.dataset.labels import SPONGE_KEYS, feature_kind, read_sponges, sponge_key
from hapticlog.dataset.lerobot_format import DEFAULT_FEATURES
from hapticlog.dataset.lerobot_recorded import (
    align_frames,
    in_lerobot_alignment,
    lerobot_recorded_meta,
    mixed_alignment,
)
from hapticlog.dataset.verify import check_info, read_commit, read_task_names
from hapticlog.episode import (
    ACTION_KEY,
    EXPLORATION_FRAMES,
    FEATURES,
    FORCE_KEY,
    FPS,
    PHASES,
    PRESS_FRAMES,
    STATE_KEY,
    TRANSIT,
    Episode,
    protocol_phases,
)
from hapticlog.errors import HapticlogError
from hapticlog.plausibility import POSITION_LIMITS, WRENCH_LIMITS, first_over, refusal
from hapticlog.sponges import Sponge


def read_hapticlog_meta(root: str | Path) -> dict[str, Any]:
    root = Path(root)
    if not root.exists():
        raise HapticlogError(f"no dataset at {root}: the directory does not exist")
    if not (root / "meta/info.json").exists():
        raise HapticlogError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    path = root / HAPTICLOG_META
    features = read_json(root / "meta/info.json").get("features")
    carried = feature_kind({"features": features})  # the kind LeRobot's tools keep (dataset.labels)
    if not path.exists() and (mixed := mixed_alignment(root)) is not None:
        raise HapticlogError(mixed)  # LeRobot's merge of a lerobot-record recording and a hapticlog dataset
    if not path.exists() and (recorded := lerobot_recorded_meta(root)) is not None:
        return recorded  # recorded by lerobot-record (hapticlog.dataset.lerobot_recorded)
    if not path.exists() and carried in KINDS:
        # meta/hapticlog.json dropped by LeRobot's tools (delete_episodes, split, merge, aggregate)
        return {"kind": carried, "format_version": FORMAT_VERSION, "recording": {}}
    if not path.exists():
        raise HapticlogError(f"{root} is a LeRobot dataset but was not recorded by hapticlog (no {HAPTICLOG_META})")
    meta = read_json(path)
    if not isinstance(meta, dict) or meta.get("kind") not in KINDS:
        kind = meta.get("kind") if isinstance(meta, dict) else meta
        raise HapticlogError(f"{path} names an unknown dataset kind {kind!r}")
    check_recording(path, meta)
    if carried is not None and carried != meta["kind"]:
        raise HapticlogError(
            f"{path} says {a_dataset(meta['kind'])}, but the frames are {a_dataset(carried)} (meta/info.json, "
            f"{sponge_key(features)}): the file does not belong to this dataset; delete it to use the kind in the data"
        )
    return meta


# The types of the recording settings hapticlog reads back (resume checks, view, the study).
_RECORDING_TYPES: dict[str, tuple[type, ...]] = {
    "seed": (int,),
    "robot": (str,),
    "physics_hz": (int, float),
    "table_height": (int, float),
}


def check_recording(path: Path, meta: dict[str, Any]) -> None:
    """meta/hapticlog.json's format version and recording settings are what hapticlog wrote: one
    check for every command, so `dataset info` refuses what an append would."""
    version = meta.get("format_version")
    if type(version) is not int or not 1 <= version <= FORMAT_VERSION:
        raise HapticlogError(
            f"{path}: format_version is {version!r}; this hapticlog reads versions 1..{FORMAT_VERSION}; {RESTORE}"
        )
    recording = meta.get("recording", {})
    if not isinstance(recording, dict):
        raise HapticlogError(f"{path}: recording is {recording!r}, not the recording settings; {RESTORE}")

    def ok(value: object, types: tuple[type, ...]) -> bool:
        return isinstance(value, types) and not isinstance(value, bool)

    for key, types in _RECORDING_TYPES.items():
        value = recording.get(key)
        # a merge keeps a setting its sources disagree on as a list, one per source (dataset.edit)
        values = value if isinstance(value, list) and "merged_from" in recording else [value]
        if value is not None and not all(ok(v, types) for v in values):
            want = " or ".join(t.__name__ for t in types)
            raise HapticlogError(f"{path}: recording.{key} is {value!r}, not {a_type(want)}; {RESTORE}")


def a_type(name: str) -> str:
    return {"int": "an integer", "str": "a name", "int or float": "a number"}.get(name, name)


class HapticDataset:
    """Read side: the frames of a hapticlog dataset as numpy arrays, straight from the parquet
    files (LeRobotDataset would work too but builds torch tensors and an HF cache per load).

    `episode(i)`, `episode_lengths()`, `exploration_forces()` and `wipe_motion()` are the protocol's
    frames (exploration, wipe): the transit frames a recording holds between them (the lift, a
    replay's approach and retreat; hapticlog.episode) are left out. `recorded_episode(i)` is every
    frame as recorded, what a copy of the episode or a view of the recording shows."""

    def __init__(
        self,
        root: Path,
        hl_meta: dict[str, Any],
        info: dict[str, Any],
        table: dict[str, npt.NDArray[Any]],
        sponges: list[Sponge],
        sponge_extra: list[dict[str, Any]],
    ) -> None:
        self.root = root
        self.kind: str = hl_meta["kind"]
        self.meta = hl_meta
        self.info = info
        self._recorded = table
        keep = table["phase"] != TRANSIT
        self._columns = table if keep.all() else {key: v[keep] for key, v in table.items()}
        self.sponges = sponges
        self.sponge_records = sponge_extra
        self._bounds = _episode_bounds(self._columns["episode_index"])
        self._recorded_bounds = _episode_bounds(table["episode_index"])
        self.num_episodes = len(self._recorded_bounds) - 1

    @classmethod
    def open(cls, root: str | Path, kind: str | None = None) -> HapticDataset:
        """Read the committed episodes (files a crashed commit left are ignored), refusing with
        one HapticlogError naming the file and field of anything that disagrees or is not finite."""
        import pyarrow as pa

        root = Path(root)
        hl_meta = read_hapticlog_meta(root)
        if kind is not None and hl_meta["kind"] != kind:
            raise HapticlogError(f"{root} is {a_dataset(hl_meta['kind'])}, but {a_dataset(kind)} is needed")
        info = read_json(root / "meta/info.json")
        check_info(root, info, {**FEATURES, **DEFAULT_FEATURES}, exact=True)
        total = info["total_episodes"]
        if total == 0:
            raise HapticlogError(f"{root} holds no episodes")
        columns = {key: pa.list_(pa.float32(), FEATURES[key]["shape"][0]) for key in _FLOAT_KEYS}
        columns |= dict.fromkeys(("episode_index", "frame_index", "index", "task_index"), pa.int64())
        columns["timestamp"] = pa.float32()
        label = sponge_key(info["features"])  # label.sponge, or observation.sponge in older datasets
        if label is not None:
            columns[label] = pa.list_(pa.float32(), 3)
        commit = read_commit(root, info, columns, lists_ok=True)
        task_names = read_task_names(root)  # a lerobot-record recording's are the user's task text
        parts = [_read_frames(path, rows, list(columns), len(task_names)) for path, rows in commit.data_files.items()]
        cols = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
        records, sponges = read_sponges(root, info)
        if in_lerobot_alignment(root):  # recorded by lerobot-record: phases by frame number
            cols = align_frames(cols, (FORCE_KEY, STATE_KEY, *SPONGE_KEYS))
        else:  # hapticlog's own: each frame's task is its phase
            phase_of_task = np.array([PHASES.index(name) for name in task_names], dtype=np.int64)
            cols["phase"] = phase_of_task[cols["task_index"]]
            _check_phases(root, cols)
        if label is not None:
            _check_sponge_column(root, cols, sponges, label)
        return cls(root, hl_meta, info, cols, sponges, records)

    def _check_index(self, index: int) -> None:
        if not 0 <= index < self.num_episodes:
            raise HapticlogError(
                f"episode {index} is out of range: {self.root} has episodes 0..{self.num_episodes - 1}"
            )

    def episode(self, index: int) -> Episode:
        """Episode `index`'s protocol frames (no transit)."""
        self._check_index(index)
        return _episode(self._columns, self._bounds, index)

    def recorded_episode(self, index: int) -> Episode:
        """Episode `index` as recorded, transit frames included."""
        self._check_index(index)
        return _episode(self._recorded, self._recorded_bounds, index)

    def episode_lengths(self) -> npt.NDArray[np.int64]:
        """Each episode's protocol frames (no transit)."""
        return np.diff(self._bounds)

    def recorded_episode_lengths(self) -> npt.NDArray[np.int64]:
        """Each episode's frames as recorded, transit included."""
        return np.diff(self._recorded_bounds)

    def _stacked(self, key: str, start: int, stop: int, indices: list[int] | None) -> npt.NDArray[np.float32]:
        indices = list(range(self.num_episodes)) if indices is None else indices
        lengths = self.episode_lengths()
        short = [i for i in indices if lengths[i] < stop]
        if short:
            raise HapticlogError(
                f"{self.root}: episode {short[0]} has {lengths[short[0]]} frames, fewer than the {stop} needed"
            )
        return np.stack([self._columns[key][self._bounds[i] + start : self._bounds[i] + stop] for i in indices])

    def exploration_forces(
        self, max_episodes: int | None = None, indices: list[int] | None = None
    ) -> npt.NDArray[np.float32]:
        """(E, 400, 6) exploration wrench: the first 400 frames of each episode."""
        if indices is None and max_episodes is not None:
            indices = list(range(min(max_episodes, self.num_episodes)))
        return self._stacked(FORCE_KEY, 0, EXPLORATION_FRAMES, indices)

    def wipe_motion(self, indices: list[int] | None = None) -> npt.NDArray[np.float32]:
        """(E, 2000, 3) demonstrated wiping motion (measured end-effector xyz) of demo episodes."""
        from hapticlog.episode import DEMO_FRAMES

        return self._stacked(STATE_KEY, EXPLORATION_FRAMES, DEMO_FRAMES, indices)

    def episodes_of_sponge(self, name: str) -> list[int]:
        return [i for i, s in enumerate(self.sponges) if s.name == name]


def _episode_bounds(episode_index: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    return np.flatnonzero(np.diff(episode_index, prepend=-1, append=-2))  # start of each episode + end


def _episode(c: dict[str, npt.NDArray[Any]], bounds: npt.NDArray[np.int64], index: int) -> Episode:
    a, b = bounds[index], bounds[index + 1]
    return Episode(c[FORCE_KEY][a:b], c[STATE_KEY][a:b], c[ACTION_KEY][a:b], c["phase"][a:b])


_FLOAT_KEYS = (FORCE_KEY, STATE_KEY, ACTION_KEY)
# LeRobot's own default tolerance_s (LeRobotDataset) for a timestamp against frame_index / fps
TIMESTAMP_TOLERANCE_S = 1e-4


def _check_phases(root: Path, cols: dict[str, npt.NDArray[Any]]) -> None:
    """Every frame's task follows the protocol: a press or lateral frame is at its protocol frame
    number (0-199, 200-399), and once an episode is past its exploration (wiping, or in transit:
    the lift, a replay's approach and retreat) it does not explore again (a replay of a recorded
    wipe is all wipe and transit). Swapped indices in meta/tasks.parquet would otherwise relabel
    every frame without a trace."""
    phase, frame, episode = cols["phase"], cols["frame_index"], cols["episode_index"]
    exploring = (phase == PHASES.index("press")) | (phase == PHASES.index("lateral"))
    misplaced = exploring & (phase != protocol_phases(frame))
    stage = np.where(exploring, phase, len(PHASES))  # press < lateral < (wipe and transit, in any order)
    same_episode = np.r_[False, episode[1:] == episode[:-1]]
    backwards = same_episode & (stage < np.r_[stage[:1], stage[:-1]])
    wrong = np.flatnonzero(misplaced | backwards)
    if len(wrong):
        j = wrong[0]
        raise HapticlogError(
            f"{root}: episode {episode[j]} frame {frame[j]} is labelled {PHASES[phase[j]]!r}, which hapticlog's "
            f"protocol does not put there (frames 0-{PRESS_FRAMES - 1} press, {PRESS_FRAMES}-{EXPLORATION_FRAMES - 1} "
            f"lateral, then wipe and transit to the end): meta/tasks.parquet or the data's task_index was edited; "
            f"{RESTORE}"
        )


def _check_sponge_column(root: Path, cols: dict[str, npt.NDArray[Any]], sponges: list[Sponge], key: str) -> None:
    """Every frame's sponge label (column `key`) is its episode's label (one sponge per episode)."""
    labels = np.asarray([s.values for s in sponges], dtype=np.float32)[cols["episode_index"]]
    wrong = np.flatnonzero((cols[key] != labels).any(axis=1))
    if len(wrong):
        j = wrong[0]
        raise HapticlogError(
            f"{root}: {key} at episode {cols['episode_index'][j]} frame {cols['frame_index'][j]} is "
            f"{cols[key][j].tolist()}, not the episode's sponge {labels[j].tolist()} (one sponge per "
            f"episode); {RESTORE}"
        )


def _read_frames(
    path: Path, rows: list[dict[str, Any]], columns: list[str], num_tasks: int
) -> dict[str, npt.NDArray[Any]]:
    """One data file's frames as numpy, in (episode, frame) order, checked against its episodes'
    metadata rows: the episodes and frame numbers it should hold, finite values, known tasks."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, columns=columns, page_checksum_verification=True)  # files.write_parquet_atomically
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise HapticlogError(f"{path} is damaged or truncated ({one_line(err)}); {RESTORE}") from None
    cols = {}
    for key in ("episode_index", "frame_index", "index", "task_index", "timestamp"):
        cols[key] = table.column(key).to_numpy()
    for key in [k for k in (*_FLOAT_KEYS, *SPONGE_KEYS) if k in columns]:
        width = cast(int, FEATURES[key]["shape"][0]) if key in FEATURES else 3
        column = table.column(key).combine_chunks()
        if pa.types.is_fixed_size_list(column.type):
            missing = column.is_null().to_numpy(zero_copy_only=False)  # a null row
            values = column.values.slice(column.offset * width, len(column) * width)
        else:  # a variable-size list (LeRobot's merge): check each row
            lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
            if column.null_count or not np.all(lengths == width):
                raise HapticlogError(f"{path}: {key} has rows that are not {width} values long; {RESTORE}")
            missing = np.zeros(len(column), dtype=bool)
            values = column.flatten()
        if values.null_count:  # a null value in a row
            missing |= values.is_null().to_numpy(zero_copy_only=False).reshape(-1, width).any(axis=1)
        if missing.any():
            j = int(np.argmax(missing))
            raise HapticlogError(
                f"{path}: {key} has a missing value (null) at episode {cols['episode_index'][j]} frame "
                f"{cols['frame_index'][j]}; re-record or re-import that episode into a new dataset"
            )
        cols[key] = values.to_numpy().reshape(-1, width).astype(np.float32, copy=False)
    lengths = [r["length"] for r in rows]
    expected_episode = np.repeat([r["episode_index"] for r in rows], lengths)
    expected_frame = np.concatenate([np.arange(n) for n in lengths])
    expected_index = np.arange(rows[0]["dataset_from_index"], rows[-1]["dataset_to_index"])
    # In order, row for row: LeRobot slices an episode's frames by dataset_from_index..to_index, so
    # shuffled rows would give it (and any tool) other frames than the metadata says.
    for key, expected in (
        ("episode_index", expected_episode),
        ("frame_index", expected_frame),
        ("index", expected_index),
    ):
        if not np.array_equal(cols[key], expected):
            j = int(np.argmax(cols[key] != expected)) if len(cols[key]) == len(expected) else 0
            raise HapticlogError(
                f"{path}: row {j} has {key} {cols[key][j] if len(cols[key]) else None}, but the episodes metadata puts "
                f"{expected[j]} there (episodes {rows[0]['episode_index']}..{rows[-1]['episode_index']}): rows "
                f"missing, added or out of order; {RESTORE}"
            )
    late = np.flatnonzero(np.abs(cols["timestamp"] - cols["frame_index"] / FPS) > TIMESTAMP_TOLERANCE_S)
    if len(late):
        j = late[0]
        raise HapticlogError(
            f"{path}: timestamp {cols['timestamp'][j]:g} s at episode {cols['episode_index'][j]} frame "
            f"{cols['frame_index'][j]} is not frame_index / {FPS} Hz ({cols['frame_index'][j] / FPS:g} s); {RESTORE}"
        )
    for key in _FLOAT_KEYS:
        bad = np.flatnonzero(~np.isfinite(cols[key]).all(axis=1))
        if len(bad):
            j = bad[0]
            raise HapticlogError(
                f"{path}: {key} is not finite (NaN or infinite) at episode {cols['episode_index'][j]} frame "
                f"{cols['frame_index'][j]}; re-record or re-import that episode into a new dataset"
            )
    for key, limits in ((FORCE_KEY, WRENCH_LIMITS), (STATE_KEY, POSITION_LIMITS), (ACTION_KEY, POSITION_LIMITS)):
        for limit in limits:  # the same limits as a bag import (hapticlog.plausibility)
            over = first_over(cols[key], limit)
            if over is not None:
                where = f"the first at episode {cols['episode_index'][over]} frame {cols['frame_index'][over]}"
                raise HapticlogError(
                    f"{path}: {key} has {refusal(limit, cols[key], where)}; re-record or re-import that episode"
                )
    bad = np.flatnonzero((cols["task_index"] < 0) | (cols["task_index"] >= num_tasks))
    if len(bad):
        j = bad[0]
        raise HapticlogError(
            f"{path}: task_index {cols['task_index'][j]} at episode {cols['episode_index'][j]} frame "
            f"{cols['frame_index'][j]} is not in meta/tasks.parquet; {RESTORE}"
        )
    return cols

"""What the last commit of a dataset references, checked against the files on disk: info.json
against hapticlog's schema (`check_info`), the committed episodes and data files (`read_commit`, a
`Commit`), the tasks (`read_task_names`), and all an append relies on (`verify_for_append`), none of
it changing anything (docs/datasets.md). Finishing or undoing an interrupted commit is repair's."""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hapticlog.dataset.files import RESTORE, one_line, read_json
from hapticlog.dataset.labels import read_sponges, sponge_feature, sponge_key
from hapticlog.dataset.lerobot_format import (
    CODEBASE_VERSION,
    DEFAULT_DATA_PATH,
    DEFAULT_FEATURES,
    DEFAULT_TASKS_PATH,
    hf_arrow_schema,
    load_tasks,
)
from hapticlog.dataset.lerobot_recorded import in_lerobot_alignment
from hapticlog.episode import (
    FEATURES,
    FPS,
    PHASES,
)
from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    import pyarrow as pa
    import pyarrow.parquet as pq

_NUMBERED = re.compile(r"chunk-(\d+)/file-(\d+)\.parquet")
EPISODE_COLUMNS = (
    "episode_index",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
)


def numbered_files(folder: Path) -> dict[tuple[int, int], Path]:
    """{(chunk, file): path} of the `chunk-C/file-F.parquet` files under `folder`, in order."""
    found = {}
    for path in folder.glob("chunk-*/file-*.parquet"):
        m = _NUMBERED.fullmatch(f"{path.parent.name}/{path.name}")
        if m:
            found[(int(m[1]), int(m[2]))] = path
    return dict(sorted(found.items()))


def next_file_number(root: Path, chunks_size: int) -> int:
    """Past every data and episodes-metadata file there is under `root`, so no commit can land on one."""
    keys = [*numbered_files(root / "data"), *numbered_files(root / "meta/episodes")]
    if not keys:
        return 0
    chunk, file = max(keys)
    return chunk * chunks_size + file + 1


def _type_ok(got: pa.DataType, want: pa.DataType, lists_ok: bool) -> bool:
    """`got` is `want`, or (`lists_ok`) a variable-size list of `want`'s fixed-size list values:
    what LeRobot's merge and aggregate write (pandas keeps no list sizes)."""
    import pyarrow as pa

    if got == want:
        return True
    return (
        lists_ok
        and pa.types.is_fixed_size_list(want)
        and (pa.types.is_list(got) or pa.types.is_large_list(got))
        and got.value_type == want.value_type
    )


def _open_parquet(path: Path, columns: Mapping[str, Any], lists_ok: bool = False) -> pq.ParquetFile:
    """A `pq.ParquetFile` with the named columns (and arrow types, where given), or one error."""
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)  # the writer writes page checksums
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise HapticlogError(f"{path} is damaged or truncated ({one_line(err)}); {RESTORE}") from None
    schema = pf.schema_arrow
    for name, arrow_type in columns.items():
        if name not in schema.names:
            raise HapticlogError(f"{path} has no {name!r} column; {RESTORE}")
        got = schema.field(name).type
        if arrow_type is None or _type_ok(got, arrow_type, lists_ok):
            continue
        if _type_ok(got, arrow_type, True):  # readable, but an append would mix list types
            raise HapticlogError(
                f"{path}: column {name!r} is a variable-size list, as LeRobot's merge/aggregate write, so hapticlog "
                "cannot append to this dataset; copy it first with `hapticlog dataset select DIR --out NEW "
                "--episodes 0-N` (nothing was changed)"
            )
        raise HapticlogError(f"{path}: column {name!r} is {got}, expected {arrow_type}; {RESTORE}")
    return pf


def _column_range(pf: pq.ParquetFile, name: str) -> tuple[int, int] | None:
    """(min, max) of a column from the row groups' statistics, without reading it."""
    j = pf.schema_arrow.get_field_index(name)
    lo: int | None = None
    hi: int | None = None
    for g in range(pf.metadata.num_row_groups):
        st = pf.metadata.row_group(g).column(j).statistics
        if st is None or not st.has_min_max:
            return None
        lo = st.min if lo is None else min(lo, st.min)
        hi = st.max if hi is None else max(hi, st.max)
    return None if lo is None or hi is None else (lo, hi)


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_info(root: Path, info: dict[str, Any], features: Mapping[str, dict[str, Any]], exact: bool) -> None:
    """info.json's rate, counters and features against hapticlog's schema (`exact`: no others)."""
    path = root / "meta/info.json"
    fps = info.get("fps")
    if exact and fps == FPS and type(fps) is not int:  # 100.0 == 100, but LeRobot's info.fps is an int
        raise HapticlogError(f"{path}: fps is {fps!r}, not the integer {FPS}; {RESTORE}")
    if fps != FPS or isinstance(fps, bool):
        raise HapticlogError(
            f"{path}: fps is {fps!r}, but hapticlog datasets are {FPS} Hz, so this one was not recorded "
            "by hapticlog or was edited; use a new --root (nothing was changed)"
        )
    # An append (`exact`) writes by these and LeRobot reads by them: another format version or data
    # path would put the new episodes where (or in a layout) the rest of the dataset is not.
    for key, want in (("codebase_version", CODEBASE_VERSION), ("data_path", DEFAULT_DATA_PATH)):
        if exact and info.get(key) != want:
            raise HapticlogError(f"{path}: {key} is {info.get(key)!r}, expected {want!r}; {RESTORE}")
    if exact and not isinstance(info.get("robot_type"), str | None):
        raise HapticlogError(f"{path}: robot_type is {info.get('robot_type')!r}, not a name; {RESTORE}")
    for key in ("total_episodes", "total_frames", "chunks_size"):
        value = info.get(key)
        if not _is_count(value) or (key == "chunks_size" and value == 0):
            raise HapticlogError(f"{path} is damaged: {key} is {value!r}, not a count; {RESTORE}")
    train = (info.get("splits") or {}).get("train") if isinstance(info.get("splits"), dict) else None
    if train is not None and train != f"0:{info['total_episodes']}":
        raise HapticlogError(
            f"{path} disagrees with itself: total_episodes is {info['total_episodes']} but splits.train "
            f"is {train!r}; {RESTORE}"
        )
    got_features = info.get("features")
    if not isinstance(got_features, dict):
        raise HapticlogError(f"{path} is damaged: no features; {RESTORE}")
    # the label feature is optional: datasets written before labels travelled do not have it; older
    # ones carry it as observation.sponge (dataset.labels.SPONGE_KEYS), and an append keeps that key
    label = sponge_key(got_features)
    optional = {label: sponge_feature(None)} if label is not None else {}
    for key, spec in {**features, **optional}.items():
        got = got_features.get(key)
        if not isinstance(got, dict):
            raise HapticlogError(f"{root} has no {key!r} feature (wrench and positions are required)")
        shape = got.get("shape")
        if not isinstance(shape, list) or shape != list(spec["shape"]):
            raise HapticlogError(f"{root}: feature {key!r} has shape {shape!r}, expected {list(spec['shape'])}")
        if got.get("dtype") != spec["dtype"]:
            raise HapticlogError(f"{root}: feature {key!r} is {got.get('dtype')!r}, expected {spec['dtype']!r}")
    extra = sorted(set(got_features) - set(features) - set(optional))
    if exact and extra:
        raise HapticlogError(
            f"{root}: feature {extra[0]!r} is not in hapticlog's schema ({', '.join(features)}), so "
            "hapticlog cannot append to it (nothing was changed)"
        )


@dataclasses.dataclass
class Commit:
    """The files the last commit (info.json) references, checked, and the files it does not."""

    data_files: dict[Path, list[dict[str, Any]]]  # data file -> its committed episode rows, in episode order
    meta_files: list[Path]  # episodes-metadata files holding committed episodes
    leftovers: list[Path]  # unreferenced files numbered past every committed one: a crashed commit's
    strays: list[Path]  # unreferenced files numbered among committed ones: not ours to remove


def read_commit(root: Path, info: dict[str, Any], data_columns: Mapping[str, Any], lists_ok: bool = False) -> Commit:
    """Check that meta/episodes and the data files hold exactly the episodes and frames info.json
    commits: episodes 0..N-1 once each, contiguous frame ranges adding up to total_frames, every
    referenced data file present, readable, with `data_columns` and the frames it should hold
    (`lists_ok`: the reader also takes a variable-size list column for a fixed-size one)."""
    total, frames = info["total_episodes"], info["total_frames"]
    rows: list[dict[str, Any]] = []
    committed_meta: dict[tuple[int, int], Path] = {}
    uncommitted_meta: dict[tuple[int, int], Path] = {}
    for key, path in numbered_files(root / "meta/episodes").items():
        pf = _open_parquet(path, dict.fromkeys(EPISODE_COLUMNS))
        table = pf.read(columns=list(EPISODE_COLUMNS))
        indices = table.column("episode_index").to_pylist()
        if not indices:
            raise HapticlogError(f"{path} holds no episodes; move it out of {root} (nothing was changed)")
        if min(indices) >= total:  # written by a commit that never reached info.json
            uncommitted_meta[key] = path
            continue
        if max(indices) >= total:
            raise HapticlogError(
                f"{path} holds episodes {min(indices)}..{max(indices)}, but meta/info.json commits "
                f"{total} episodes; one of the two was edited, {RESTORE}"
            )
        committed_meta[key] = path
        rows += [{**row, "_file": path} for row in table.to_pylist()]
    rows.sort(key=lambda r: r["episode_index"])
    indices = [r["episode_index"] for r in rows]
    if indices != list(range(total)):
        counts = Counter(indices)
        dup = next((i for i, c in counts.items() if c > 1), None)
        if dup is not None:
            files = sorted({str(r["_file"]) for r in rows if r["episode_index"] == dup})
            raise HapticlogError(
                f"{root}: episode {dup} has more than one metadata row ({', '.join(files)}); {RESTORE}"
            )
        missing = next((i for i in range(total) if i not in counts), None)
        if missing is not None:
            raise HapticlogError(
                f"{root}: meta/info.json commits {total} episodes, but meta/episodes has no row for episode "
                f"{missing}: restore the meta/episodes file that held it from a backup (nothing was changed)"
            )
        bad = next(i for i in indices if i not in range(total))
        raise HapticlogError(f"{root}: meta/episodes has a row for episode {bad!r}; {RESTORE}")
    start = 0
    for r in rows:
        n = r["length"]
        if not (_is_count(n) and n > 0) or (r["dataset_from_index"], r["dataset_to_index"]) != (start, start + n):
            raise HapticlogError(
                f"{r['_file']}: episode {r['episode_index']} ({n!r} frames) spans frames "
                f"{r['dataset_from_index']}..{r['dataset_to_index']}, but the episodes before it end at "
                f"frame {start}; {RESTORE}"
            )
        start += n
    if start != frames:
        raise HapticlogError(
            f"{root}: meta/info.json counts {frames} frames, but its {total} episodes hold {start}; {RESTORE}"
        )
    on_disk = numbered_files(root / "data")
    by_file: dict[tuple[int, int], list[dict[str, Any]]] = {}
    for r in rows:
        by_file.setdefault((r["data/chunk_index"], r["data/file_index"]), []).append(r)
    data_files: dict[Path, list[dict[str, Any]]] = {}
    for (chunk, file), group in by_file.items():
        first, last = group[0]["episode_index"], group[-1]["episode_index"]
        data_path = on_disk.get((chunk, file))
        if data_path is None:
            raise HapticlogError(
                f"{root}/data/chunk-{chunk:03d}/file-{file:03d}.parquet (episodes {first}..{last}) is missing; {RESTORE}"
            )
        pf = _open_parquet(data_path, data_columns, lists_ok)
        n = sum(r["length"] for r in group)
        ranges = {
            "frames": (pf.metadata.num_rows, n),
            "episode_index": (_column_range(pf, "episode_index"), (first, last)),
            "index": (_column_range(pf, "index"), (group[0]["dataset_from_index"], group[-1]["dataset_to_index"] - 1)),
        }
        for what, (got, want) in ranges.items():
            if got is not None and got != want:
                raise HapticlogError(
                    f"{data_path} holds {what} {got}, but the episodes metadata puts {want} in it (episodes "
                    f"{first}..{last}); {RESTORE}"
                )
        data_files[data_path] = group
    last_committed = max([*committed_meta, *by_file], default=None)
    unreferenced = [*uncommitted_meta.items(), *((k, p) for k, p in on_disk.items() if k not in by_file)]
    past = [p for k, p in unreferenced if last_committed is None or k > last_committed]
    among = [p for k, p in unreferenced if p not in past]
    return Commit(data_files, list(committed_meta.values()), past, among)


def required_data_columns() -> dict[str, Any]:
    """{column: arrow type} every data file must have: LeRobot's schema for hapticlog's features."""
    return {field.name: field.type for field in hf_arrow_schema({**FEATURES, **DEFAULT_FEATURES})}


def verify_for_append(root: str | Path) -> Commit:
    """Everything an append relies on, checked without changing anything; one HapticlogError
    naming the first disagreement otherwise (info.json's rate, counters and features, episodes
    metadata, data files, tasks, sponge labels, unreferenced files among the committed ones)."""
    root = Path(root)
    info = read_json(root / "meta/info.json")
    check_info(root, info, {**FEATURES, **DEFAULT_FEATURES}, exact=True)
    commit = read_commit(root, info, required_data_columns())
    if commit.strays:
        raise HapticlogError(
            f"{commit.strays[0]} is not referenced by the committed episodes (meta/info.json, "
            f"meta/episodes) but is numbered among them; move it out of {root} (nothing was changed)"
        )
    if info["total_episodes"] or (root / "meta/tasks.parquet").exists():
        read_task_names(root)
    read_sponges(root, info)
    return commit


def read_task_names(root: Path) -> list[str]:
    path = root / DEFAULT_TASKS_PATH
    if not path.exists():
        raise HapticlogError(f"{path} is missing; {RESTORE}")
    try:
        tasks = load_tasks(root)
        indices = [int(i) for i in tasks.values()]
    except Exception as err:  # damaged parquet, no or non-integer task_index column
        raise HapticlogError(f"{path} is missing or damaged ({one_line(err)}); {RESTORE}") from None
    if sorted(indices) != list(range(len(indices))):
        raise HapticlogError(f"{path}: task indices {sorted(indices)} are not 0..{len(indices) - 1}; {RESTORE}")
    names = [""] * len(tasks)  # every slot is filled: the indices are 0..n-1
    for task, idx in zip(tasks, indices, strict=True):
        names[idx] = task
    if in_lerobot_alignment(root):
        # recorded by lerobot-record: every frame has the user's --dataset.single_task (kept as the
        # episode's task) and the reader labels the phases by frame number (lerobot_recorded.align_frames)
        return names
    unknown = [t for t in names if t not in PHASES]
    if unknown:
        # what `lerobot-edit-dataset --operation.type modify_tasks` leaves: it rewrites every frame's task
        # in place (ignoring --new_root), one task per episode, so the per-frame phases are gone
        raise HapticlogError(
            f"{root}: unknown task {unknown[0]!r}; hapticlog tasks are the per-frame phases {', '.join(PHASES)}, "
            "which `lerobot-edit-dataset --operation.type modify_tasks` overwrites in place (it cannot put "
            "per-frame tasks back, and `hapticlog dataset select` cannot read the result): restore the dataset "
            "from a backup or copy made before the edit"
        )
    return names

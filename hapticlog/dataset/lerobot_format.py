"""The few pieces of LeRobot's v3.0 dataset format the hapticlog writer needs, without lerobot.

Why not LeRobot's own: `import lerobot.datasets.<anything>` first runs lerobot/datasets/__init__.py,
which imports torch, torchvision and HF `datasets` (~9 s here), and `lerobot.utils` imports torch
too; recording, `import mcap` and `repair` use none of them. Each piece below names the LeRobot
function or constant it reproduces (lerobot 0.6), and tests/test_startup.py checks each one
against LeRobot's own output, so a LeRobot upgrade that changes the format fails a test.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import pyarrow as pa

# lerobot.datasets.dataset_metadata.CODEBASE_VERSION and lerobot.datasets.utils.DEFAULT_*.
CODEBASE_VERSION = "v3.0"
DEFAULT_CHUNK_SIZE = 1000
DEFAULT_DATA_FILE_SIZE_IN_MB = 100
DEFAULT_VIDEO_FILE_SIZE_IN_MB = 200
DEFAULT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"

# lerobot.utils.constants.DEFAULT_FEATURES: the bookkeeping columns of every frame.
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": (1,), "names": None},
    "frame_index": {"dtype": "int64", "shape": (1,), "names": None},
    "episode_index": {"dtype": "int64", "shape": (1,), "names": None},
    "index": {"dtype": "int64", "shape": (1,), "names": None},
    "task_index": {"dtype": "int64", "shape": (1,), "names": None},
}


@dataclasses.dataclass
class DatasetInfo:
    """meta/info.json, as lerobot.datasets.utils.DatasetInfo (same fields in the same order, so
    `to_dict()` writes the same JSON)."""

    codebase_version: str
    fps: int
    features: dict[str, dict[str, Any]]
    total_episodes: int = 0
    total_frames: int = 0
    total_tasks: int = 0
    chunks_size: int = DEFAULT_CHUNK_SIZE
    data_files_size_in_mb: int = DEFAULT_DATA_FILE_SIZE_IN_MB
    video_files_size_in_mb: int = DEFAULT_VIDEO_FILE_SIZE_IN_MB
    data_path: str = DEFAULT_DATA_PATH
    video_path: str | None = None
    robot_type: str | None = None
    splits: dict[str, str] = dataclasses.field(default_factory=dict)
    tools: list[dict[str, Any]] | None = None

    def __post_init__(self) -> None:
        for ft in self.features.values():
            if isinstance(ft.get("shape"), list):
                ft["shape"] = tuple(ft["shape"])

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for ft in d["features"].values():
            if isinstance(ft.get("shape"), tuple):
                ft["shape"] = list(ft["shape"])
        if d.get("tools") is None:
            d.pop("tools", None)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DatasetInfo:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def new_dataset_info(fps: int, features: dict[str, Any], robot_type: str | None) -> DatasetInfo:
    """The info of an empty dataset without videos: what LeRobotDatasetMetadata.create(...,
    use_videos=False) writes (its create_empty_dataset_info, with DEFAULT_FEATURES appended)."""
    import copy

    return DatasetInfo(
        codebase_version=CODEBASE_VERSION,
        fps=fps,
        features={**copy.deepcopy(features), **copy.deepcopy(DEFAULT_FEATURES)},
        robot_type=robot_type,
    )


def load_info(root: Path) -> DatasetInfo:
    """lerobot.datasets.io_utils.load_info."""
    with open(Path(root) / INFO_PATH, encoding="utf-8") as f:
        return DatasetInfo.from_dict(json.load(f))


def flatten_dict(d: dict[str, Any], parent_key: str = "", sep: str = "/") -> dict[str, Any]:
    """lerobot.utils.utils.flatten_dict: {"a": {"b": 1}} -> {"a/b": 1}."""
    items: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{parent_key}{sep}{k}" if parent_key else k
        if isinstance(v, dict):
            items.extend(flatten_dict(v, key, sep=sep).items())
        else:
            items.append((key, v))
    return dict(items)


def unflatten_dict(d: dict[str, Any], sep: str = "/") -> dict[str, Any]:
    """lerobot.utils.utils.unflatten_dict: {"a/b": 1} -> {"a": {"b": 1}}."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        *parents, last = key.split(sep)
        inner = out
        for part in parents:
            inner = inner.setdefault(part, {})
        inner[last] = value
    return out


def serialize_dict(stats: dict[str, Any]) -> dict[str, Any]:
    """lerobot.datasets.utils.serialize_dict for numpy stats: arrays to lists, numpy scalars to
    Python numbers (LeRobot also accepts torch tensors, which hapticlog never has)."""
    out = {}
    for key, value in flatten_dict(stats).items():
        if isinstance(value, np.ndarray):
            out[key] = value.tolist()
        elif isinstance(value, np.generic):
            out[key] = value.item()
        elif isinstance(value, (int, float)) or (isinstance(value, list) and isinstance(value[0], (int, float, list))):
            out[key] = value
        else:
            raise NotImplementedError(f"The value '{value}' of type '{type(value)}' is not supported.")
    return unflatten_dict(out)


def load_stats(root: Path) -> dict[str, dict[str, npt.NDArray[Any]]] | None:
    """lerobot.datasets.io_utils.load_stats: stats.json with every value a >=1-d numpy array."""
    path = Path(root) / STATS_PATH
    if not path.exists():
        return None
    with open(path, encoding="utf-8") as f:
        stats = json.load(f)
    return unflatten_dict({k: np.atleast_1d(np.array(v)) for k, v in flatten_dict(stats).items()})


def aggregate_stats(stats_list: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, npt.NDArray[Any]]]:
    """lerobot.datasets.compute_stats.aggregate_stats: min/max of the mins/maxes, count-weighted
    mean, pooled std (parallel variance), count-weighted quantiles, per feature."""
    keys = dict.fromkeys(key for stats in stats_list for key in stats)
    out = {}
    for key in keys:
        fts = [stats[key] for stats in stats_list if key in stats]
        means = np.stack([s["mean"] for s in fts])
        variances = np.stack([s["std"] ** 2 for s in fts])
        counts = np.stack([s["count"] for s in fts])
        total_count = counts.sum(axis=0)
        while counts.ndim < means.ndim:
            counts = np.expand_dims(counts, axis=-1)
        total_mean = (means * counts).sum(axis=0) / total_count
        total_variance = ((variances + (means - total_mean) ** 2) * counts).sum(axis=0) / total_count
        agg = {
            "min": np.min(np.stack([s["min"] for s in fts]), axis=0),
            "max": np.max(np.stack([s["max"] for s in fts]), axis=0),
            "mean": total_mean,
            "std": np.sqrt(total_variance),
            "count": total_count,
        }
        for q in (k for k in fts[0] if k.startswith("q") and k[1:].isdigit()):
            if all(q in s for s in fts):
                agg[q] = (np.stack([s[q] for s in fts]) * counts).sum(axis=0) / total_count
        out[key] = agg
    return out


# lerobot.datasets.compute_stats.DEFAULT_QUANTILES: the quantiles of every feature's stats.
STAT_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def episode_stats_fast(buffer: dict[str, npt.NDArray[Any]]) -> dict[str, dict[str, npt.NDArray[Any]]]:
    """Per-episode stats with the keys, shapes and dtypes of LeRobot's `compute_episode_stats`
    (min, max, mean, std, count, q01..q99 per feature dimension), in a few numpy calls.

    LeRobot reads quantiles off a 5000-bin histogram as the first value whose cumulative count
    reaches q*n; the exact `inverted_cdf` quantile is the same rule without the binning, so the two
    agree to within a histogram bin (tests/test_dataset.py checks it).
    """
    xs = {key: values.reshape(len(values), -1).astype(np.float64) for key, values in buffer.items()}
    # One quantile call for every feature's columns (numpy's per-call cost is most of it for 400
    # frames); inverted_cdf selects an element of each column, so the values are those of the
    # per-feature calls. The sums (mean, std) stay per feature, on the same arrays as before.
    q_all = None
    if len({len(x) for x in xs.values()}) == 1:  # else no common matrix (not one episode's frames)
        q_all = np.quantile(np.concatenate(list(xs.values()), axis=1), STAT_QUANTILES, axis=0, method="inverted_cdf")
    out, column = {}, 0
    for key, x in xs.items():
        if q_all is None:
            q = np.quantile(x, STAT_QUANTILES, axis=0, method="inverted_cdf")
        else:
            q = q_all[:, column : column + x.shape[1]]
        column += x.shape[1]
        out[key] = {
            "min": x.min(axis=0),
            "max": x.max(axis=0),
            "mean": x.mean(axis=0),
            "std": x.std(axis=0),
            "count": np.array([len(x)]),
            **{f"q{round(p * 100):02d}": q[i] for i, p in enumerate(STAT_QUANTILES)},
        }
    return out


def hf_arrow_schema(features: dict[str, Any]) -> pa.Schema:
    """The arrow schema of the frames, with the Hugging Face `datasets` metadata LeRobot's reader
    uses: `get_hf_features_from_features(features).arrow_schema` for 1-d numeric features."""
    import pyarrow as pa

    fields, hf = [], {}
    for key, ft in features.items():
        shape = tuple(ft["shape"])
        if ft["dtype"] in ("video", "image", "string") or len(shape) != 1:
            raise NotImplementedError(f"feature {key!r} ({ft['dtype']}, shape {shape}) is not a 1-d number")
        value = pa.from_numpy_dtype(np.dtype(ft["dtype"]))
        hf_value = {"dtype": ft["dtype"], "_type": "Value"}
        if shape == (1,):
            fields.append(pa.field(key, value))
            hf[key] = hf_value
        else:
            fields.append(pa.field(key, pa.list_(value, shape[0])))
            hf[key] = {"feature": hf_value, "length": shape[0], "_type": "List"}
    return pa.schema(fields, metadata={"huggingface": json.dumps({"info": {"features": hf}})})


def load_tasks(root: Path) -> dict[str, int]:
    """{task: task_index}: the rows of lerobot.datasets.io_utils.load_tasks, read with pyarrow."""
    import pyarrow.parquet as pq

    table = pq.read_table(Path(root) / DEFAULT_TASKS_PATH, page_checksum_verification=True).to_pydict()
    return {task: int(index) for task, index in zip(table["task"], table["task_index"], strict=True)}


def tasks_table(tasks: dict[str, int]) -> pa.Table:
    """The table lerobot.datasets.io_utils.write_tasks writes (a pandas DataFrame indexed by
    `task`, via DataFrame.to_parquet), built with pyarrow: the `pandas` metadata is what lets
    pd.read_parquet (LeRobot's load_tasks) restore the index."""
    import importlib.metadata

    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": importlib.metadata.version("pandas"),
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("task", pa.string())], metadata={"pandas": json.dumps(pandas_meta)}
    )
    return pa.Table.from_pydict({"task_index": list(tasks.values()), "task": list(tasks)}, schema=schema)

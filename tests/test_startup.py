"""Commands import only what they use: recording, viewing and MCAP import/export never load
lerobot.datasets, torch or torchvision (together ~9 s of start-up here). And the small LeRobot
format pieces hapticlog writes with instead (hapticlog.dataset.lerobot_format) equal LeRobot's own.

Speed itself is measured by scripts/bench_startup.py, not asserted here.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hapticlog.dataset import lerobot_format as lf

HEAVY = ("lerobot.datasets", "lerobot.robots", "torch", "torchvision", "datasets")

# Runs one command through the real entry function, in a fresh interpreter, then reports which
# heavy modules that command left in sys.modules.
_PROBE = textwrap.dedent(
    """
    import json, sys
    argv, heavy = json.loads(sys.argv[1])
    sys.argv = ["hapticlog", *argv]
    from hapticlog.cli import main
    try:
        main()
    except SystemExit as e:
        code = e.code
    print(json.dumps({"code": code, "loaded": [m for m in heavy if m in sys.modules]}))
    """
)


def _probe(argv: list[str]) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps([argv, HEAVY])], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    base = tmp_path_factory.mktemp("startup")
    return {
        "explore": base / "explore",
        "bag": base / "ep0.mcap",
        "imported": base / "imported",
        "rrd": base / "ep.rrd",
    }


# In order: each command uses what the one before made.
COMMANDS = {
    "record explore": lambda p: ["record", "explore", "--root", str(p["explore"]), "--episodes", "1"],
    "export mcap": lambda p: ["export", "mcap", str(p["explore"]), "--episode", "0", "--out", str(p["bag"])],
    "import mcap": lambda p: ["import", "mcap", str(p["bag"]), "--root", str(p["imported"]), "--sponge", "k2-f1"],
    "view": lambda p: ["view", str(p["imported"]), "--episode", "0", "--rrd", str(p["rrd"])],
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_command_leaves_heavy_modules_unimported(paths, name):
    result = _probe(COMMANDS[name](paths))
    assert result["code"] == 0
    assert result["loaded"] == [], f"`hapticlog {name}` imported {result['loaded']}"


def test_recorded_dataset_still_reads_in_lerobot(paths):
    # What the light writer made is LeRobot's format: LeRobot's own loader reads it back.
    from lerobot.datasets import LeRobotDataset

    if not (paths["imported"] / "meta/info.json").exists():
        pytest.skip("needs the commands above")
    ds = LeRobotDataset("hapticlog/imported", root=paths["imported"])
    assert ds.num_episodes == 1
    assert set(ds.meta.tasks.index) >= {"press", "lateral"}
    assert ds[0]["observation.force"].shape == (6,)


# -- hapticlog.dataset.lerobot_format against LeRobot's own functions --------------------------------


def test_constants_equal_lerobots():
    from lerobot.datasets import utils as lu
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.utils.constants import DEFAULT_FEATURES

    assert lf.CODEBASE_VERSION == CODEBASE_VERSION
    assert lf.DEFAULT_FEATURES == DEFAULT_FEATURES
    for name in (
        "DEFAULT_CHUNK_SIZE",
        "DEFAULT_DATA_FILE_SIZE_IN_MB",
        "DEFAULT_VIDEO_FILE_SIZE_IN_MB",
        "DEFAULT_DATA_PATH",
        "DEFAULT_EPISODES_PATH",
        "DEFAULT_TASKS_PATH",
        "INFO_PATH",
        "STATS_PATH",
    ):
        assert getattr(lf, name) == getattr(lu, name), name


def test_new_dataset_info_equals_lerobot_metadata_create(tmp_path):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    ROBOT_TYPE = "pybullet_iiwa"
    from hapticlog.episode import FEATURES, FPS

    LeRobotDatasetMetadata.create("x/y", FPS, FEATURES, robot_type=ROBOT_TYPE, root=tmp_path / "lr", use_videos=False)
    theirs = json.loads((tmp_path / "lr/meta/info.json").read_text())
    assert lf.new_dataset_info(FPS, FEATURES, ROBOT_TYPE).to_dict() == theirs
    assert list(lf.new_dataset_info(FPS, FEATURES, ROBOT_TYPE).to_dict()) == list(theirs)  # same key order


def test_load_info_and_stats_equal_lerobots(paths):
    from lerobot.datasets.io_utils import load_info, load_stats

    root = paths["explore"]
    if not (root / "meta/stats.json").exists():
        pytest.skip("needs the recorded dataset")
    assert lf.load_info(root).to_dict() == load_info(root).to_dict()
    ours, theirs = lf.load_stats(root), load_stats(root)
    assert ours.keys() == theirs.keys()
    for feature in theirs:
        assert ours[feature].keys() == theirs[feature].keys()
        for stat, value in theirs[feature].items():
            np.testing.assert_array_equal(ours[feature][stat], value)
            assert ours[feature][stat].dtype == value.dtype


def _episode_stats(seed: int, n: int) -> dict:
    from hapticlog.dataset.lerobot_format import episode_stats_fast

    rng = np.random.default_rng(seed)
    return episode_stats_fast(
        {"observation.force": rng.normal(size=(n, 6)).astype(np.float32), "index": np.arange(n, dtype=np.int64)}
    )


def test_aggregate_and_serialize_equal_lerobots():
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.utils import serialize_dict
    from lerobot.utils.utils import flatten_dict, unflatten_dict

    stats = [_episode_stats(i, n) for i, n in enumerate((400, 2400, 17))]
    ours, theirs = lf.aggregate_stats(stats), aggregate_stats(stats)
    assert ours.keys() == theirs.keys()
    for feature in theirs:
        assert ours[feature].keys() == theirs[feature].keys()
        for stat in theirs[feature]:
            np.testing.assert_array_equal(ours[feature][stat], theirs[feature][stat])
    assert lf.serialize_dict(theirs) == serialize_dict(theirs)
    assert lf.flatten_dict({"stats": theirs}).keys() == flatten_dict({"stats": theirs}).keys()
    flat = flatten_dict({"stats": theirs})
    assert lf.unflatten_dict(flat).keys() == unflatten_dict(flat).keys()


def test_arrow_schema_equals_hf_features_schema():
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    info = lf.new_dataset_info(100, __import__("hapticlog.episode", fromlist=["FEATURES"]).FEATURES, None)
    theirs = get_hf_features_from_features(info.features).arrow_schema
    assert lf.hf_arrow_schema(info.features).equals(theirs, check_metadata=True)


def test_tasks_table_reads_back_as_lerobot_write_tasks(tmp_path):
    import pandas as pd
    import pyarrow.parquet as pq
    from lerobot.datasets.io_utils import load_tasks, write_tasks

    tasks = {"press": 0, "lateral": 1, "wipe": 2}
    write_tasks(pd.DataFrame({"task_index": [0, 1, 2]}, index=pd.Index(list(tasks), name="task")), tmp_path / "lr")
    (tmp_path / "hl/meta").mkdir(parents=True)
    pq.write_table(lf.tasks_table(tasks), tmp_path / "hl" / lf.DEFAULT_TASKS_PATH)
    pd.testing.assert_frame_equal(load_tasks(tmp_path / "hl"), load_tasks(tmp_path / "lr"))
    assert lf.load_tasks(tmp_path / "lr") == tasks
    theirs = pq.read_table(tmp_path / "lr" / lf.DEFAULT_TASKS_PATH)
    assert lf.tasks_table(tasks).equals(theirs, check_metadata=True)

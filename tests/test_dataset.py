"""The batched, crash-safe dataset writer produces what LeRobot's stock path produces."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from hapticlog.dataset.lerobot_format import episode_stats_fast
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.repair import repair
from hapticlog.dataset.writer import HapticDatasetWriter, write_dataset
from hapticlog.episode import FEATURES, PHASES, Episode, exploration_phases
from hapticlog.errors import HapticlogError
from hapticlog.sponges import random_sponge


def _episodes(n: int, seed: int = 0, frames: int = 400) -> list[Episode]:
    rng = np.random.default_rng(seed)
    phases = exploration_phases() if frames == 400 else np.r_[exploration_phases(), np.full(frames - 400, 2)]
    return [
        Episode(rng.normal(size=(frames, 6)), rng.normal(size=(frames, 3)), rng.normal(size=(frames, 3)), phases)
        for _ in range(n)
    ]


@pytest.fixture(scope="module")
def stock_dataset(tmp_path_factory):
    """The same 3 episodes written through LeRobot's own add_frame/save_episode."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.labels import SPONGE_KEY, sponge_feature

    root = tmp_path_factory.mktemp("stock") / "ds"
    features = {**FEATURES, SPONGE_KEY: sponge_feature(None)}  # the label column ours carry (no kind: foreign)
    ds = LeRobotDataset.create("local/stock", fps=100, features=features, root=root, use_videos=False)
    for i, ep in enumerate(_episodes(3)):
        for t in range(len(ep)):
            ds.add_frame(
                {
                    "observation.force": ep.force[t],
                    "observation.state": ep.state[t],
                    "action": ep.action[t],
                    SPONGE_KEY: np.float32(random_sponge(0, i).values),
                    "task": PHASES[ep.phase[t]],
                }
            )
        ds.save_episode()
    ds.finalize()
    return root


def test_lerobot_reads_our_dataset_with_identical_values(tmp_path, stock_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.labels import SPONGE_KEY

    eps = _episodes(3)
    write_dataset(tmp_path / "ours", "exploration", eps, [random_sponge(0, i) for i in range(3)])
    ours = LeRobotDataset("hapticlog/ours", root=tmp_path / "ours")
    stock = LeRobotDataset("local/stock", root=stock_dataset)
    assert ours.num_episodes == stock.num_episodes == 3
    assert ours.num_frames == stock.num_frames == 1200
    for idx in (0, 399, 400, 1199):
        a, b = ours[idx], stock[idx]
        for key in (
            "observation.force",
            "observation.state",
            "action",
            SPONGE_KEY,
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
        ):
            np.testing.assert_array_equal(a[key].numpy(), b[key].numpy(), err_msg=key)
        assert a["task"] == b["task"]
    # Same per-episode metadata columns as LeRobot writes, and stats that agree with its own.
    ours_meta = pq.read_table(next((tmp_path / "ours/meta/episodes").glob("*/*.parquet")))
    stock_meta = pq.read_table(next((stock_dataset / "meta/episodes").glob("*/*.parquet")))
    assert sorted(ours_meta.column_names) == sorted(stock_meta.column_names)
    for key in ("observation.force", "action"):
        for stat in ("min", "max", "mean", "std"):
            np.testing.assert_allclose(ours.meta.stats[key][stat], stock.meta.stats[key][stat], rtol=1e-5, atol=1e-6)
        # Dataset-level quantiles are LeRobot's weighted mean of per-episode (histogram) estimates
        # on both sides: approximate by design, so compare them loosely (unit-variance data).
        for q in ("q10", "q50", "q90"):
            np.testing.assert_allclose(ours.meta.stats[key][q], stock.meta.stats[key][q], atol=0.05)


def test_fast_stats_match_lerobot_compute_episode_stats():
    from lerobot.datasets.compute_stats import compute_episode_stats

    ep = _episodes(1, seed=3)[0]
    buffer = {"observation.force": ep.force, "action": ep.action}
    ours = episode_stats_fast(buffer)
    theirs = compute_episode_stats(buffer, FEATURES)
    for key in buffer:
        assert set(ours[key]) == set(theirs[key])
        for stat, value in theirs[key].items():
            assert ours[key][stat].shape == value.shape, (key, stat)
            np.testing.assert_allclose(ours[key][stat], value, atol=0.01, rtol=1e-3, err_msg=f"{key}/{stat}")


def test_read_back_arrays_and_sponges(tmp_path):
    eps = _episodes(5, frames=2400)
    sponges = [random_sponge(1, i) for i in range(5)]
    write_dataset(tmp_path / "d", "demo", eps, sponges)
    ds = HapticDataset.open(tmp_path / "d", kind="demo")
    assert ds.num_episodes == 5
    np.testing.assert_array_equal(ds.episode(3).force, eps[3].force)
    np.testing.assert_array_equal(ds.episode(3).phase, eps[3].phase)
    assert ds.exploration_forces().shape == (5, 400, 6)
    np.testing.assert_array_equal(ds.wipe_motion()[2], eps[2].state[400:])
    assert ds.sponges == sponges
    with pytest.raises(HapticlogError, match="out of range"):
        ds.episode(5)
    with pytest.raises(HapticlogError, match="demo dataset, but an exploration"):
        HapticDataset.open(tmp_path / "d", kind="exploration")


def test_refuses_non_empty_root_and_touches_nothing(tmp_path):
    (tmp_path / "x").mkdir()
    keep = tmp_path / "x" / "notes.txt"
    keep.write_text("mine")
    with pytest.raises(HapticlogError, match="not empty"):
        HapticDatasetWriter.create(tmp_path / "x", "exploration")
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["notes.txt"]
    assert keep.read_text() == "mine"


def test_foreign_and_missing_datasets_get_clear_errors(tmp_path, stock_dataset):
    with pytest.raises(HapticlogError, match="does not exist"):
        HapticDataset.open(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(HapticlogError, match="not a LeRobot dataset"):
        HapticDataset.open(tmp_path / "empty")
    with pytest.raises(HapticlogError, match="not recorded by hapticlog"):
        HapticDataset.open(stock_dataset)


def test_dataset_without_wrench_feature_is_refused(tmp_path):
    write_dataset(tmp_path / "d", "exploration", _episodes(1), [random_sponge(0, 0)])
    info_path = tmp_path / "d/meta/info.json"
    info = json.loads(info_path.read_text())
    del info["features"]["observation.force"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(HapticlogError, match=r"no 'observation\.force' feature"):
        HapticDataset.open(tmp_path / "d")


def test_truncated_data_file_is_named(tmp_path):
    write_dataset(tmp_path / "d", "exploration", _episodes(2), [random_sponge(0, i) for i in range(2)])
    data = next((tmp_path / "d/data").glob("*/*.parquet"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(HapticlogError, match="damaged or truncated"):
        HapticDataset.open(tmp_path / "d")


def test_crash_mid_commit_loses_only_uncommitted_episodes(tmp_path):
    """Simulate a kill after a commit wrote its data and episode files but not info.json."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "d"
    eps = _episodes(6)
    with HapticDatasetWriter.create(root, "exploration", commit_every=3) as w:
        for i in range(3):
            w.add_episode(eps[i], random_sponge(0, i))
    # The crash: after the data and episodes files, before sponges.jsonl and info.json (a commit
    # whose files are all complete would be finished on reopening instead).
    snapshot = {
        p: p.read_bytes() for p in [root / "meta/info.json", root / "meta/stats.json", root / "meta/sponges.jsonl"]
    }
    with HapticDatasetWriter.open(root, "exploration", commit_every=3) as w:
        for i in range(3, 6):
            w.add_episode(eps[i], random_sponge(0, i))
    for path, content in snapshot.items():  # roll back the commit point: the crash
        path.write_bytes(content)
    assert len(list((root / "data").glob("*/*.parquet"))) == 2
    removed = repair(root).removed
    assert {p.name for p in removed} >= {"file-001.parquet"}
    ds = LeRobotDataset("hapticlog/d", root=root)
    assert ds.num_episodes == 3
    ours = HapticDataset.open(root)
    assert ours.num_episodes == 3 and len(ours.sponges) == 3
    # and appending resumes cleanly from there
    with HapticDatasetWriter.open(root, "exploration") as w:
        w.add_episode(eps[3], random_sponge(0, 3))
    assert LeRobotDataset("hapticlog/d", root=root).num_episodes == 4
    np.testing.assert_array_equal(HapticDataset.open(root).episode(3).force, eps[3].force)


def test_context_exit_on_error_keeps_finished_episodes(tmp_path):
    root = tmp_path / "d"
    eps = _episodes(4)
    with pytest.raises(KeyboardInterrupt), HapticDatasetWriter.create(root, "exploration", commit_every=100) as w:
        for i in range(4):
            w.add_episode(eps[i], random_sponge(0, i))
            if i == 2:
                raise KeyboardInterrupt
    assert HapticDataset.open(root).num_episodes == 3
    shutil.rmtree(root)


def test_commit_point_is_replaced_atomically_and_damage_is_named(tmp_path, monkeypatch):
    """On a filesystem that cannot swap folders (commits written in place): info.json is written to
    a temporary file and renamed, so a crash before the rename leaves the previous commit intact and
    reopening finishes the commit; a damaged info.json (written by something else) is one clear error.
    (Where folders can be swapped, tests/test_commit_faults.py stops the writer at every step.)"""
    import os

    import hapticlog.dataset.writer as writer_module

    monkeypatch.setattr(writer_module, "can_exchange", lambda folder: False)
    root = tmp_path / "d"
    eps = _episodes(4)
    with HapticDatasetWriter.create(root, "exploration", commit_every=2) as w:
        for i in range(2):
            w.add_episode(eps[i], random_sponge(0, i))
    real_replace = os.replace

    def crash_on_info(src, dst):
        if str(dst).endswith("info.json"):
            raise KeyboardInterrupt("killed just before the commit point")
        real_replace(src, dst)

    w = HapticDatasetWriter.open(root, "exploration", commit_every=10)
    w.add_episode(eps[2], random_sponge(0, 2))
    monkeypatch.setattr(os, "replace", crash_on_info)
    with pytest.raises(KeyboardInterrupt):
        w.commit()
    monkeypatch.setattr(os, "replace", real_replace)
    w._lock.release()  # a killed writer's flock goes with its process
    assert json.loads((root / "meta/info.json").read_text())["total_episodes"] == 2
    # every file but info.json was written: reopening finishes the commit rather than dropping it
    assert repair(root).recovered == range(2, 3)
    ds = HapticDataset.open(root)
    assert ds.num_episodes == 3 and len(ds.sponges) == 3
    (root / "meta/info.json").write_text('{"total_epi')
    with pytest.raises(HapticlogError, match=r"info\.json is missing or damaged"):
        HapticDataset.open(root)
    with pytest.raises(HapticlogError, match=r"info\.json is missing or damaged"):
        HapticDatasetWriter.open(root, "exploration")


@pytest.mark.parametrize(
    ("recording", "robot_type"),
    [
        ({"robot": "pybullet_iiwa"}, "pybullet_iiwa"),
        ({"robot": "franka_fr3", "table_height": 0.7}, "franka_fr3"),
        ({"source": "mcap", "wrench_topic": "/ft"}, "unknown"),  # an import source is not a robot (issue 25)
        (None, "unknown"),
    ],
)
def test_robot_type_is_the_recording_robot_or_import_source(tmp_path, recording, robot_type):
    eps = _episodes(1)
    root = write_dataset(tmp_path / "ds", "exploration", eps, [random_sponge(0, 0)], recording)
    assert json.loads((root / "meta/info.json").read_text())["robot_type"] == robot_type

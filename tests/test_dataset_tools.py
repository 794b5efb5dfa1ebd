"""Labels that travel: LeRobot's own dataset tools (delete_episodes, split_dataset, merge_datasets,
aggregate_datasets) on a hapticlog dataset, then hapticlog reading, training and viewing the result
with every episode's sponge label checked against the frames it came with; and `hapticlog dataset
merge|select|info`."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import HapticDatasetWriter, write_dataset
from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, PHASES, Episode, exploration_phases
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, Sponge

SPONGES = [GRID["k1-f1"], GRID["k2-f2"], GRID["k3-f3"], Sponge(321.5, 2.25, 0.7)]


def _demo(sponge: Sponge) -> Episode:
    """A demonstration whose first frame names its sponge: fz is the stiffness, x the friction,
    so a label that got separated from its frames is caught by comparing the two."""
    rng = np.random.default_rng(round(sponge.stiffness))
    force = rng.normal(size=(DEMO_FRAMES, 6))
    force[0, 2] = sponge.stiffness
    state = rng.uniform(0.0, 0.5, size=(DEMO_FRAMES, 3))
    state[0, 0] = sponge.lateral_friction
    phase = np.concatenate([exploration_phases(), np.full(DEMO_FRAMES - EXPLORATION_FRAMES, PHASES.index("wipe"))])
    return Episode(force, state, state + 0.001, phase)


def _check_labels(root, n: int | None = None) -> HapticDataset:
    """Every episode's label is the sponge its frames were recorded with."""
    ds = HapticDataset.open(root)
    assert ds.kind == "demo"
    if n is not None:
        assert ds.num_episodes == n
    for i, sponge in enumerate(ds.sponges):
        ep = ds.episode(i)
        assert np.float32(sponge.stiffness) == ep.force[0, 2], (root, i, sponge)
        assert np.float32(sponge.lateral_friction) == ep.state[0, 0], (root, i, sponge)
        truth = next(s for s in SPONGES if np.float32(s.stiffness) == ep.force[0, 2])
        assert sponge.name == truth.name
        np.testing.assert_allclose(sponge.values, truth.values, rtol=1e-7)
    return ds


def _lfd(demos, sponges: str) -> list[str]:
    return ["train", "lfd", "--demos", str(demos), "--train-sponges", sponges, "--no-pretrain"]


@pytest.fixture(scope="module")
def lerobot_tools():
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_tools import delete_episodes, merge_datasets, split_dataset

    def load(root):
        return LeRobotDataset("local/x", root=root)

    return load, delete_episodes, split_dataset, merge_datasets, aggregate_datasets


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("tools") / "demos"
    write_dataset(root, "demo", [_demo(s) for s in SPONGES], SPONGES, extra_meta={"robot": "pybullet_iiwa"})
    return root


def test_labels_survive_every_lerobot_tool(lerobot_tools, demos, tmp_path):
    load, delete_episodes, split_dataset, merge_datasets, aggregate_datasets = lerobot_tools
    src = load(demos)

    deleted = tmp_path / "deleted"
    delete_episodes(src, [0], output_dir=deleted, repo_id="local/deleted")
    assert not (deleted / "meta/sponges.jsonl").exists() and not (deleted / "meta/hapticlog.json").exists()
    ds = _check_labels(deleted, 3)
    assert [s.name for s in ds.sponges] == ["k2-f2", "k3-f3", None]

    parts = split_dataset(src, {"a": [0, 3], "b": [1, 2]}, output_dir=tmp_path / "split")
    a, b = (_check_labels(parts[k].root, 2) for k in ("a", "b"))
    assert [s.name for s in a.sponges] == ["k1-f1", None]
    assert [s.name for s in b.sponges] == ["k2-f2", "k3-f3"]

    merged = tmp_path / "merged"
    merge_datasets([parts["b"], parts["a"]], output_repo_id="local/merged", output_dir=merged)
    assert [s.name for s in _check_labels(merged, 4).sponges] == ["k2-f2", "k3-f3", "k1-f1", None]
    with pytest.raises(HapticlogError, match=r"variable-size list, as LeRobot's merge.*hapticlog dataset select"):
        HapticDatasetWriter.open(merged, "demo")  # read, yes; appended to: copied first

    aggregated = tmp_path / "aggregated"
    aggregate_datasets(["local/d", "local/s"], "local/agg", roots=[deleted, demos], aggr_root=aggregated)
    got = _check_labels(aggregated, 7)
    assert [s.name for s in got.sponges] == ["k2-f2", "k3-f3", None, "k1-f1", "k2-f2", "k3-f3", None]

    # and hapticlog trains on (the demonstrations of the asked sponge, found by label) and views each
    runner = CliRunner()
    for root, n in [(deleted, 1), (parts["b"].root, 1), (merged, 1), (aggregated, 2)]:
        result = runner.invoke(
            app, [*_lfd(root, "k3-f3"), "--epochs", "1", "--out", str(tmp_path / "ckpt" / root.name)]
        )
        assert result.exit_code == 0 and f"on {n} demonstrations (k3-f3)" in result.output, (root, result.output)
        rrd = tmp_path / f"{root.name}.rrd"
        result = runner.invoke(app, ["view", str(root), "--episode", "0", "--rrd", str(rrd)])
        assert result.exit_code == 0 and rrd.stat().st_size > 10_000, (root, result.output)


def test_a_stale_label_file_next_to_an_edited_dataset_is_refused(lerobot_tools, demos, tmp_path):
    """The issue's case: delete episode 0 with LeRobot, copy hapticlog's meta files back by hand:
    the first line (k1-f1) no longer belongs to episode 0 (k2-f2), and that is said, not trained on."""
    load, delete_episodes, *_ = lerobot_tools
    deleted = tmp_path / "deleted"
    delete_episodes(load(demos), [0], output_dir=deleted, repo_id="local/deleted")
    for name in ("sponges.jsonl", "hapticlog.json"):
        shutil.copy(demos / "meta" / name, deleted / "meta" / name)
    with pytest.raises(HapticlogError, match=r"line 1 labels episode 0 k1-f1 .* is k2-f2 .* delete meta/sponges.jsonl"):
        HapticDataset.open(deleted)
    result = CliRunner().invoke(
        app,
        [*_lfd(deleted, "k1-f1"), "--out", "x"],
    )
    assert isinstance(result.exception, HapticlogError)
    (deleted / "meta/sponges.jsonl").unlink()
    assert [s.name for s in _check_labels(deleted, 3).sponges] == ["k2-f2", "k3-f3", None]


def test_hapticlog_trains_views_and_appends_to_a_lerobot_edited_dataset(lerobot_tools, demos, tmp_path):
    load, delete_episodes, *_ = lerobot_tools
    deleted = tmp_path / "deleted"
    delete_episodes(load(demos), [0], output_dir=deleted, repo_id="local/deleted")
    runner = CliRunner()
    out = tmp_path / "ckpt"
    result = runner.invoke(
        app,
        [*_lfd(deleted, "k2-f2"), "--epochs", "1", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert "on 1 demonstrations (k2-f2)" in result.output
    result = runner.invoke(
        app,
        [*_lfd(deleted, "k1-f1"), "--out", str(tmp_path / "c2")],
    )
    assert isinstance(result.exception, HapticlogError) and "no demonstration episode for sponge k1-f1" in str(
        result.exception
    )
    rrd = tmp_path / "ep.rrd"
    result = runner.invoke(app, ["view", str(deleted), "--episode", "1", "--rrd", str(rrd)])
    assert result.exit_code == 0, result.output
    assert rrd.stat().st_size > 10_000
    # appending: the labels of the episodes LeRobot rewrote are kept, the new one is added
    with HapticDatasetWriter.open(deleted, "demo") as w:
        w.add_episode(_demo(GRID["k1-f1"]), GRID["k1-f1"])
    ds = _check_labels(deleted, 4)
    assert [s.name for s in ds.sponges] == ["k2-f2", "k3-f3", None, "k1-f1"]
    lines = [json.loads(line) for line in (deleted / "meta/sponges.jsonl").read_text().splitlines()]
    assert [line["episode_index"] for line in lines] == [0, 1, 2, 3]
    load(deleted)  # and LeRobot still reads it as its own


def test_dataset_merge_select_and_info(lerobot_tools, demos, tmp_path):
    load, delete_episodes, *_ = lerobot_tools
    deleted = tmp_path / "deleted"  # a LeRobot-edited source, without hapticlog's meta files
    delete_episodes(load(demos), [1], output_dir=deleted, repo_id="local/deleted")
    runner = CliRunner()

    merged = tmp_path / "merged"
    result = runner.invoke(app, ["dataset", "merge", str(demos), str(deleted), "--out", str(merged)])
    assert result.exit_code == 0, result.output
    ds = _check_labels(merged, 7)
    assert [s.name for s in ds.sponges] == ["k1-f1", "k2-f2", "k3-f3", None, "k1-f1", "k3-f3", None]
    assert ds.sponge_records[5]["copied_from"] == [str(deleted), 1]
    assert json.loads((merged / "meta/hapticlog.json").read_text())["recording"]["merged_from"] == [
        str(demos),
        str(deleted),
    ]
    assert load(merged).num_episodes == 7  # LeRobot reads it as its own

    picked = tmp_path / "picked"
    result = runner.invoke(
        app, ["dataset", "select", str(merged), "--out", str(picked), "--sponges", "k1-f1,k3-f3", "--episodes", "0-5"]
    )
    assert result.exit_code == 0, result.output
    ds = _check_labels(picked, 4)
    assert [s.name for s in ds.sponges] == ["k1-f1", "k3-f3", "k1-f1", "k3-f3"]
    np.testing.assert_array_equal(ds.episode(3).force, HapticDataset.open(merged).episode(5).force)

    result = runner.invoke(app, ["dataset", "info", str(deleted)])
    assert result.exit_code == 0, result.output
    assert "a demo dataset" in result.output and "episodes: 3; frames: 7200" in result.output
    assert "k1-f1 x1" in result.output and "custom x1" in result.output and "(in the data)" in result.output

    # refused in one line, nothing written: another kind, an existing --out, a bad index
    explore = write_dataset(
        tmp_path / "explore", "exploration", [_demo(GRID["k1-f1"]).slice(0, EXPLORATION_FRAMES)], [GRID["k1-f1"]]
    )
    for args, message in [
        (["merge", str(demos), str(explore), "--out", str(tmp_path / "n1")], "only datasets of one kind"),
        (["merge", str(demos), str(deleted), "--out", str(picked)], "already exists and is not empty"),
        (["select", str(demos), "--out", str(tmp_path / "n2"), "--episodes", "2-9"], "has episodes 0..3"),
        (["select", str(demos), "--out", str(tmp_path / "n3"), "--sponges", "k4-f1"], "no episode on sponge k4-f1"),
    ]:
        result = runner.invoke(app, ["dataset", *args])
        assert isinstance(result.exception, HapticlogError) and message in str(result.exception), (args, result)
    assert not any((tmp_path / n).exists() for n in ("n1", "n2", "n3"))
    assert HapticDataset.open(picked).num_episodes == 4


def test_loading_our_dataset_prints_no_traceback_and_lerobot_info_works(demos):
    """torchcodec (LeRobot's default video decoder, imported on every LeRobotDataset load) needs
    FFmpeg's shared libraries, which ./hl installs: without them each load printed a ~90-line
    traceback and lerobot-info crashed."""
    import subprocess
    import sys

    # one fresh interpreter for both (LeRobot's import is the slow part): the load, then what the
    # lerobot-info console script runs
    code = (
        "from lerobot.datasets import LeRobotDataset; from lerobot.scripts.lerobot_info import main; "
        f"print(LeRobotDataset('local/x', root={str(demos)!r}).num_episodes); main()"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.splitlines()[0] == "4"
    assert "Traceback" not in proc.stderr and "torchcodec" not in proc.stderr, proc.stderr[-2000:]
    assert "- Torchcodec version: 0." in proc.stdout

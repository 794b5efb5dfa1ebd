"""The sponge label is the answer, so no LeRobot policy may take it as an input (issue #25, item 3).

LeRobot builds a policy's inputs from every feature whose key starts with `observation`
(lerobot.utils.feature_utils.dataset_to_policy_features, as lerobot-train does): hapticlog's writer
stores the label as `label.sponge`, which it skips, while hapticlog's reader and LeRobot's tools
keep it. Datasets written with the older `observation.sponge` still read, and appends keep their
one schema."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from test_dataset_tools import SPONGES, _check_labels, _demo
from test_lerobot_cli import lerobot
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset import writer as writer_module
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import HapticDatasetWriter, write_dataset
from hapticlog.sponges import GRID

# the keys as users and docs/datasets.md name them (hapticlog.dataset.labels.SPONGE_KEYS)
SPONGE_KEY, OLD_SPONGE_KEY = "label.sponge", "observation.sponge"


def _features(root) -> dict:
    return json.loads((root / "meta/info.json").read_text())["features"]


def _write(root, key: str, kind: str = "demo", n: int = 2) -> None:
    """A dataset of the first `n` SPONGES with the label under `key`: OLD_SPONGE_KEY is the layout
    hapticlog wrote before the rename (the writer's one label key, swapped back)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer_module, "SPONGE_KEY", key)
        write_dataset(root, kind, [_demo(s) for s in SPONGES[:n]], SPONGES[:n])
    assert key in _features(root) and not ({SPONGE_KEY, OLD_SPONGE_KEY} - {key}) & set(_features(root))


def test_no_lerobot_policy_takes_the_sponge_label_as_input(tmp_path):
    """A new dataset's features, through LeRobot's own dataset_to_policy_features, hold no sponge
    among a policy's inputs; LeRobotDataset reads the label, hapticlog's reader returns it, and
    lerobot-train's hook (prepare_for_lerobot_train) still finds the kind in its info."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_policy_haptic_lfd.configuration_haptic_lfd import HapticLfdConfig, HapticLfdError
    from lerobot_policy_haptic_lfd.lerobot_train_haptic_lfd import prepare_for_lerobot_train

    root = tmp_path / "demos"
    write_dataset(root, "demo", [_demo(s) for s in SPONGES], SPONGES)
    meta = LeRobotDatasetMetadata("local/demos", root=root)
    inputs = dataset_to_policy_features(meta.features)
    assert "observation.force" in inputs and "observation.state" in inputs  # the policy still sees the wrench
    assert not [key for key in inputs if "sponge" in key], inputs
    assert meta.features[SPONGE_KEY]["info"] == {"hapticlog_kind": "demo"}

    ds = LeRobotDataset("local/demos", root=root)
    for i, sponge in enumerate(SPONGES):
        frame = ds[int(ds.meta.episodes["dataset_from_index"][i])]
        np.testing.assert_array_equal(frame[SPONGE_KEY].numpy(), np.float32(sponge.values))
        assert OLD_SPONGE_KEY not in frame
    assert [s.name for s in _check_labels(root, 4).sponges] == ["k1-f1", "k2-f2", "k3-f3", None]

    replay = tmp_path / "replay"
    _write(replay, SPONGE_KEY, kind="replay", n=1)
    policy = SimpleNamespace(config=HapticLfdConfig(pretrained_encoder=str(tmp_path / "unused")))
    with pytest.raises(HapticLfdError, match="is a policy run"):
        prepare_for_lerobot_train(policy, LeRobotDatasetMetadata("local/replay", root=replay))


@pytest.mark.parametrize("key", [SPONGE_KEY, OLD_SPONGE_KEY])
def test_a_dataset_keeps_its_label_key_when_appended_to(tmp_path, key):
    """A dataset has one schema: an append to one written with `observation.sponge` (before the
    rename) keeps that key, one to a new dataset keeps `label.sponge`; both read, by hapticlog and
    by LeRobot, with every label in place."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "ds"
    _write(root, key)
    assert [s.name for s in _check_labels(root, 2).sponges] == ["k1-f1", "k2-f2"]
    with HapticDatasetWriter.open(root, "demo") as w:
        w.add_episode(_demo(GRID["k3-f3"]), GRID["k3-f3"])
    features = _features(root)
    assert key in features and not ({SPONGE_KEY, OLD_SPONGE_KEY} - {key}) & set(features)
    assert features[key]["info"] == {"hapticlog_kind": "demo"}
    assert [s.name for s in _check_labels(root, 3).sponges] == ["k1-f1", "k2-f2", "k3-f3"]
    ds = LeRobotDataset("local/ds", root=root)
    np.testing.assert_array_equal(ds[ds.num_frames - 1][key].numpy(), np.float32(GRID["k3-f3"].values))
    # the way out of the older layout (docs/datasets.md): a copy by hapticlog's writer has label.sponge
    result = CliRunner().invoke(
        app, ["dataset", "select", str(root), "--out", str(tmp_path / "copy"), "--episodes", "0-2"]
    )
    assert result.exit_code == 0, result.output
    assert SPONGE_KEY in _features(tmp_path / "copy") and OLD_SPONGE_KEY not in _features(tmp_path / "copy")
    assert [s.name for s in _check_labels(tmp_path / "copy", 3).sponges] == ["k1-f1", "k2-f2", "k3-f3"]


def test_lerobot_edit_dataset_keeps_the_label(tmp_path):
    """`lerobot-edit-dataset` run as a user runs it: deleting an episode keeps `label.sponge` and its
    kind, drops hapticlog's meta files, and hapticlog still reads each remaining episode's sponge."""
    root, out = tmp_path / "demos", tmp_path / "deleted"
    write_dataset(root, "demo", [_demo(s) for s in SPONGES], SPONGES)
    lerobot(
        "edit-dataset",
        "--repo_id=local/demos",
        f"--root={root}",
        "--new_repo_id=local/deleted",
        f"--new_root={out}",
        "--operation.type=delete_episodes",
        "--operation.episode_indices=[0]",
        tmp=tmp_path,
    )
    assert not (out / "meta/sponges.jsonl").exists() and not (out / "meta/hapticlog.json").exists()
    assert _features(out)[SPONGE_KEY]["info"] == {"hapticlog_kind": "demo"}
    assert OLD_SPONGE_KEY not in _features(out)
    ds = _check_labels(out, 3)
    assert [s.name for s in ds.sponges] == ["k2-f2", "k3-f3", None]
    assert HapticDataset.open(out, "demo").num_episodes == 3

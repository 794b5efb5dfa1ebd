"""New-user findings on datasets and bags (issue 12's survival of other tools), each reproduced
with real parts (a PyBullet recording, MCAP files, LeRobot's own modify_tasks) and failing before
its fix: an `export --no-phase` bag's own metadata splits it; merge/select keep the recording
details the append checks compare; select cannot write inside its source; an imported bag's
torque is about the sensor origin, as every recorded dataset's; a dataset whose tasks LeRobot
rewrote says how to recover; one-sponge options do not suggest 'all'."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import write_dataset
from hapticlog.errors import HapticlogError
from hapticlog.record.recorder import record_demos, record_exploration
from hapticlog.sponges import GRID, parse_sponges

runner = CliRunner()


def _refused(args: list[str]) -> str:
    """The one-line refusal of a hapticlog command."""
    result = runner.invoke(app, args)
    assert isinstance(result.exception, HapticlogError), (args, result.output, result.exception)
    return str(result.exception)


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.output


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One real simulated demonstration (PyBullet, seed 0): recording details seed, robot, table height."""
    root = tmp_path_factory.mktemp("demo") / "d"
    record_demos(root, [GRID["k1-f1"]], seed=0)
    return root


# -- 6: `export mcap --no-phase` then `import mcap` keeps the episode ---------------------------


def test_a_bag_without_phase_topic_is_split_by_its_hapticlog_metadata(demo, tmp_path):
    bag = tmp_path / "demo.mcap"
    _ok(["export", "mcap", str(demo), "--episode", "0", "--out", str(bag), "--no-phase"])
    out = _ok(["import", "mcap", str(bag), "--root", str(tmp_path / "back")])
    assert "as demo episode 0 (2400 frames)" in out
    back, ref = HapticDataset.open(tmp_path / "back"), HapticDataset.open(demo)
    assert back.kind == "demo"
    a, b = back.episode(0), ref.episode(0)
    for field in ("force", "state", "action", "phase"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert back.sponges[0] == ref.sponges[0]
    source = back.sponge_records[0]["source"]
    assert source["explore_start_frame"] == 0 and source["wipe_start_frame"] == 400
    assert source["explore_start_rule"].startswith("bag's hapticlog metadata (kind demo, 2400 frames)")
    # --ignore-phase-topic still means the contact rule, metadata or not
    _ok(["import", "mcap", str(bag), "--root", str(tmp_path / "c"), "--ignore-phase-topic", "--kind", "exploration"])
    rule = HapticDataset.open(tmp_path / "c").sponge_records[0]["source"]["explore_start_rule"]
    assert rule.startswith("first contact"), rule

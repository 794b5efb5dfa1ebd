"""What a command prints and what it leaves behind (issue 22 item 7): no PyBullet banner before the
one line, messages that say what was found or how to write a value, and a refusal after a dataset
was opened leaves its folder exactly as it was (no lock file). Real datasets, the real entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_refusals import refused as _refused
from typer.testing import CliRunner

from hapticlog.cli import app

runner = CliRunner()
HL = Path(sys.executable).with_name("hapticlog")


def _snapshot(root: Path) -> dict:
    """Every file and folder under root, with its bytes: what 'as it was' means."""
    return {p.relative_to(root): p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from hapticlog.record.demos import record_demos
    from hapticlog.record.recorder import record_exploration
    from hapticlog.sponges import GRID

    t = tmp_path_factory.mktemp("out")
    record_exploration(t / "ex", 3, seed=0)
    record_demos(t / "demo", [GRID["k1-f1"], GRID["k2-f2"]], seed=0)
    return t


# -- the PyBullet banner --------------------------------------------------------------------------


@pytest.mark.parametrize("refused", [False, True])
def test_simulator_commands_print_no_pybullet_banner(tmp_path, refused):
    """The banner came from the C extension at import (stdout, flushed at exit when it is a pipe)."""
    args = ["record", "explore", "--root", str(tmp_path / "ex"), "-n", "1"]
    if refused:  # refused after the simulator was imported: the one line must be the only line
        args = [
            "record",
            "demo",
            "--root",
            str(tmp_path / "d"),
            "--sponges",
            "k1-f1",
            "--demonstrator-option",
            "centre=0.95,0",
        ]
    proc = subprocess.run([str(HL), *args], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert "pybullet build time" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    if refused:
        assert proc.returncode == 2 and proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    else:
        assert proc.returncode == 0 and proc.stdout.strip().splitlines()[-1].startswith("recorded: 1 episodes")


# -- what was found at --root ---------------------------------------------------------------------


def test_record_demo_resume_on_a_dataset_lerobot_edited(data, tmp_path):
    """LeRobot's delete_episodes drops meta/hapticlog.json; --resume said 'no dataset at DIR'. Such a
    dataset is appended to like any other (docs/datasets.md), so --resume continues it."""
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_tools import delete_episodes

    from hapticlog.dataset.reader import HapticDataset

    edited = tmp_path / "edited"
    delete_episodes(LeRobotDataset("local/demo", root=data / "demo"), [1], output_dir=edited, repo_id="local/edited")
    assert not (edited / "meta/hapticlog.json").exists()
    result = runner.invoke(app, ["record", "demo", "--root", str(edited), "--sponges", "k1-f1,k2-f2", "--resume"])
    assert result.exit_code == 0, (result.output, result.exception)
    assert "skipped, already recorded: k1-f1" in result.output
    assert [s.name for s in HapticDataset.open(edited).sponges] == ["k1-f1", "k2-f2"]
    # what --resume finds is said as it is
    _refused(["record", "demo", "--root", tmp_path / "none", "--resume"], "no dataset at", "does not exist")
    _refused(["record", "demo", "--root", data / "ex", "--resume"], "is an exploration dataset, not a demo dataset")
    (tmp_path / "plain/meta").mkdir(parents=True)
    _refused(
        ["record", "demo", "--root", tmp_path / "plain", "--resume"], "is not a LeRobot dataset (no meta/info.json)"
    )


# -- a pair of numbers ----------------------------------------------------------------------------


def test_a_pair_of_numbers_is_written_plainly(tmp_path):
    from hapticlog.dataset.reader import HapticDataset

    root = tmp_path / "d"
    args = ["record", "demo", "--root", str(root), "--sponges", "k2-f1", "--demonstrator-option"]
    result = runner.invoke(app, [*args, "centre=0.6,0.05"])
    assert result.exit_code == 0, (result.output, result.exception)
    assert HapticDataset.open(root).sponge_records[0]["demonstrator"]["centre"] == [0.6, 0.05]
    for bad in ("centre=0.6", "centre=0.6,0.05,0.1", "centre=left,right"):
        _refused(
            [*args[:-3], "--root", tmp_path / "x", "--sponges", "k2-f1", "--demonstrator-option", bad],
            f"--demonstrator-option {bad}: expected 2 numbers separated by commas, e.g. centre=0.55,0.0 (or null)",
        )
    assert not (tmp_path / "x").exists()


# -- refusals leave the dataset folder as it was --------------------------------------------------


REFUSED_AFTER_OPENING = {
    "more episodes than --episodes": (
        lambda d: ["record", "explore", "--root", d / "ex", "-n", 1, "--resume"],
        "already holds 3 episodes, more than --episodes 1",
    ),
    "a sponge already demonstrated": (
        lambda d: ["record", "demo", "--root", d / "demo", "--sponges", "k1-f1"],
        "already holds a demonstration of k1-f1",
    ),
    "another seed": (
        lambda d: ["record", "demo", "--root", d / "demo", "--sponges", "k3-f3", "--seed", 5],
        "was recorded with --seed 0, not 5",
    ),
    "another demonstrator": (
        lambda d: [
            "record",
            "demo",
            "--root",
            d / "demo",
            "--sponges",
            "k3-f3",
            "--demonstrator-option",
            "radius=0.04",
        ],
        "--demonstrator-option radius=0.05, not 0.04",
    ),
}


def _without_lock(root: Path) -> Path:
    """The dataset as a copy or LeRobot's tools would hand it over (and as hapticlog now leaves every
    dataset): without meta/.hapticlog.lock, which earlier versions left after every writer."""
    (root / "meta/.hapticlog.lock").unlink(missing_ok=True)
    return root


@pytest.mark.parametrize("case", list(REFUSED_AFTER_OPENING))
def test_a_refusal_after_opening_a_dataset_leaves_no_lock_file(data, case):
    args, needle = REFUSED_AFTER_OPENING[case]
    root = _without_lock(args(data)[3])
    before = _snapshot(root)
    _refused(args(data), needle)
    assert _snapshot(root) == before, "the folder is as it was (meta/.hapticlog.lock left behind?)"


def test_a_damaged_dataset_refused_on_append_is_left_as_it_was(data, tmp_path):
    import shutil

    root = tmp_path / "demo"
    shutil.copytree(data / "demo", root)
    info = json.loads((root / "meta/info.json").read_text())
    info["fps"] = 30
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    before = _snapshot(_without_lock(root))
    _refused(["record", "demo", "--root", root, "--sponges", "k3-f3"], "fps")
    assert _snapshot(root) == before


def test_a_finished_recording_leaves_no_lock_file(data, tmp_path):
    for root in (data / "ex", data / "demo"):
        assert not (root / "meta/.hapticlog.lock").exists()

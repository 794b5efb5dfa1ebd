"""`hapticlog record explore`: real PyBullet episodes into real LeRobot datasets."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.episode import LIFT_FRAMES
from hapticlog.record.recorder import record_exploration

runner = CliRunner()


@pytest.fixture(scope="module")
def explore20(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "x"
    result = runner.invoke(app, ["record", "explore", "--root", str(root), "--episodes", "20", "--seed", "0"])
    assert result.exit_code == 0, result.output
    assert "recorded: 20 episodes" in result.output
    return root


def test_cli_dataset_loads_in_lerobot_with_paper_shapes(explore20):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("hapticlog/x", root=explore20)
    assert ds.num_episodes == 20
    assert ds.fps == 100
    assert ds.num_frames == 20 * 400
    lengths = [ds.meta.episodes[i]["length"] for i in range(20)]
    assert lengths == [400] * 20
    frame = ds[399]
    assert frame["observation.force"].shape == (6,)
    assert frame["task"] == "lateral" and ds[0]["task"] == "press"
    assert ds.meta.features["observation.force"]["names"] == ["fx", "fy", "fz", "tx", "ty", "tz"]


def test_pressing_force_rises_with_stiffness(explore20):
    ds = HapticDataset.open(explore20, kind="exploration")
    forces = ds.exploration_forces()
    assert np.isfinite(forces).all()
    fz_end_of_press = forces[:, 199, 2]
    stiffness = [s.stiffness for s in ds.sponges]
    rho = spearmanr(stiffness, fz_end_of_press).statistic
    assert rho > 0.9, (rho, list(zip(stiffness, fz_end_of_press, strict=True)))
    sponges = [json.loads(line) for line in (explore20 / "meta/sponges.jsonl").read_text().splitlines()]
    assert [s["episode_index"] for s in sponges] == list(range(20))
    assert {"stiffness", "lateral_friction", "spinning_friction"} <= set(sponges[0])


def test_parallel_workers_and_serial_give_identical_data(tmp_path, explore20):
    summary = record_exploration(tmp_path / "par", 6, 0, workers=2)
    assert summary.total == 6
    par = HapticDataset.open(tmp_path / "par")
    ser = HapticDataset.open(explore20)
    for i in range(6):
        np.testing.assert_array_equal(par.episode(i).force, ser.episode(i).force)
        np.testing.assert_array_equal(par.episode(i).state, ser.episode(i).state)
    assert par.sponges == ser.sponges[:6]


def test_bad_arguments_and_roots_get_one_clear_error(tmp_path, explore20):
    result = runner.invoke(app, ["record", "explore", "--root", str(tmp_path / "a"), "--episodes", "0"])
    assert result.exit_code == 2 and "--episodes" in result.output
    result = runner.invoke(app, ["record", "explore", "--root", str(explore20), "--episodes", "5"])
    assert result.exit_code != 0
    assert "already holds a hapticlog dataset" in str(result.exception)
    result = runner.invoke(
        app, ["record", "explore", "--root", str(explore20), "--episodes", "25", "--seed", "1", "--resume"]
    )
    assert "recorded with --seed 0" in str(result.exception)


def test_sigterm_midway_then_resume_equals_unbroken_run(tmp_path, explore20):
    """Kill a run half-way with SIGTERM; the finished episodes survive and --resume completes
    the same sponges as the unbroken 20-episode run."""
    root = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "hapticlog.cli",
        "record",
        "explore",
        "--root",
        str(root),
        "--episodes",
        "20",
        "--seed",
        "0",
        "--commit-every",
        "2",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env={**os.environ, "COLUMNS": "100"})
    info = root / "meta/info.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if info.exists() and json.loads(info.read_text())["total_episodes"] >= 6:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    partial = HapticDataset.open(root)
    assert 6 <= partial.num_episodes < 20, "the kill should land mid-run"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert LeRobotDataset("hapticlog/killed", root=root).num_episodes == partial.num_episodes

    summary = record_exploration(root, 20, 0, resume=True, commit_every=5)
    assert summary.recorded == 20 - partial.num_episodes
    resumed, unbroken = HapticDataset.open(root), HapticDataset.open(explore20)
    assert resumed.num_episodes == 20
    np.testing.assert_array_equal(resumed.exploration_forces(), unbroken.exploration_forces())
    assert resumed.sponges == unbroken.sponges
    assert LeRobotDataset("hapticlog/killed", root=root).num_frames == 8000


def test_record_demo_episodes_and_append(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "demos"
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k1-f1,k4-f3", "--seed", "0"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k1-f2"])
    assert result.exit_code == 0, result.output
    ds = LeRobotDataset("hapticlog/demos", root=root)
    # each episode as recorded: the exploration, the lift (transit: the arm's whole command history), the wipe
    assert ds.num_episodes == 3 and ds.num_frames == 3 * (2400 + LIFT_FRAMES)
    frames = (0, 399, 400, 399 + LIFT_FRAMES, 400 + LIFT_FRAMES, 2399 + LIFT_FRAMES)
    assert [ds[i]["task"] for i in frames] == ["press", "lateral", "transit", "transit", "wipe", "wipe"]
    demos = HapticDataset.open(root, kind="demo")
    assert list(demos.episode_lengths()) == [2400] * 3  # read back as the protocol's frames
    info = runner.invoke(app, ["dataset", "info", str(root)])
    assert f"frames: 7200 (2400..2400 per episode), and {3 * LIFT_FRAMES} transit frames recorded" in info.output
    assert [s.name for s in demos.sponges] == ["k1-f1", "k4-f3", "k1-f2"]
    assert demos.episodes_of_sponge("k1-f2") == [2]
    wipe_fz = demos.episode(0).force[700:, 2].mean(), demos.episode(1).force[700:, 2].mean()
    assert wipe_fz[0] > wipe_fz[1] > 0, "a soft smooth sponge is pressed harder than a stiff rough one"
    # the appended episode has its own variability seed (from --seed and its index)
    seeds = [r["demonstrator"]["seed"] for r in demos.sponge_records]
    assert len(set(seeds)) == 3
    # a sponge the dataset already holds is refused (tests/test_input_validation.py: --resume)
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k1-f1"])
    assert result.exit_code != 0 and "already holds a demonstration of k1-f1" in str(result.exception)
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k9-f9"])
    assert result.exit_code != 0 and "unknown sponge 'k9-f9'" in str(result.exception)


def test_lerobot_dataset_viz_saves_an_rrd(explore20, tmp_path):
    """LeRobot's own viewer script accepts the dataset (the issue's acceptance check)."""
    import shutil

    viz = shutil.which("lerobot-dataset-viz") or str(Path(sys.executable).with_name("lerobot-dataset-viz"))
    result = subprocess.run(
        [
            viz,
            "--repo-id",
            "hapticlog/x",
            "--root",
            str(explore20),
            "--episode-index",
            "0",
            "--save",
            "1",
            "--output-dir",
            str(tmp_path),
            "--num-workers",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    rrds = list(tmp_path.glob("*.rrd"))
    assert len(rrds) == 1 and rrds[0].stat().st_size > 10_000


def test_robot_types_resolve_through_lerobot_registry():
    from hapticlog.errors import HapticlogError
    from hapticlog.robots.factory import make_robot_from_spec

    with pytest.raises(HapticlogError, match=r"unknown robot type 'nope'.*so101_follower"):
        make_robot_from_spec("nope")
    # LeRobot's own robot types are found (this one then lacks its servo SDK here, said plainly)
    with pytest.raises(HapticlogError, match="robot 'so101_follower' needs a driver package"):
        make_robot_from_spec("so101_follower", {"port": "/dev/null"})
    with pytest.raises(HapticlogError, match="robot 'sim' has no option 'wheels'"):
        make_robot_from_spec("sim", {"wheels": 4})
    assert type(make_robot_from_spec("sim")).__name__ == "PyBulletIiwa"


def test_resume_refuses_a_dataset_recorded_with_other_physics(tmp_path):
    from hapticlog.errors import HapticlogError

    root = tmp_path / "x"
    record_exploration(root, 2, 0)
    meta_path = root / "meta/hapticlog.json"
    meta = json.loads(meta_path.read_text())
    meta["recording"]["physics_hz"] = 240
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(HapticlogError, match="physics_hz=240"):
        record_exploration(root, 3, 0, resume=True)
    assert HapticDataset.open(root).num_episodes == 2

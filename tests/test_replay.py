"""Replay and safety, in simulation (real PyBullet, no mocks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.episode import (
    APPROACH_FRAMES,
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    LIFT_FRAMES,
    WIPE_FRAMES,
    protocol_phases,
)
from hapticlog.errors import HapticlogError
from hapticlog.record.demos import record_demos
from hapticlog.replay.player import find_reference, replay_dataset, replay_metrics, replay_motion
from hapticlog.replay.safety import SafetyError, SafetyLimits, check_trajectory
from hapticlog.sponges import GRID

runner = CliRunner()


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos") / "d"
    record_demos(root, [GRID["k2-f2"]], seed=0)
    return root


def _pos(robot) -> np.ndarray:
    o = robot.get_observation()
    return np.array([o["x"], o["y"], o["z"]])


def _line(a, b, frames: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, frames)[:, None]
    return np.asarray(a) + u * (np.asarray(b) - np.asarray(a))


def test_out_of_box_trajectory_refused_before_the_arm_moves(robot):
    robot.reset_to_home()
    limits = SafetyLimits.for_table(robot.table_height)
    home = _pos(robot)
    motion = _line(home, home + np.array([0.40, 0.0, 0.0]), 2000)  # 4 mm/s, slow, but ends at x = 0.95 > 0.90
    with pytest.raises(
        SafetyError, match=r"leaves the workspace box at frame \d+: x = 0\.90\d+ m is above the maximum 0\.9000"
    ):
        replay_motion(robot, motion, limits)
    np.testing.assert_array_equal(_pos(robot), home)


def test_too_fast_trajectory_refused(robot):
    robot.reset_to_home()
    limits = SafetyLimits.for_table(robot.table_height)
    home = _pos(robot)
    motion = _line(home + np.array([0, 0, 0.01]), home + np.array([0.10, 0.0, 0.01]), 30)  # 10 cm in 0.3 s = 0.34 m/s
    with pytest.raises(SafetyError, match=r"too fast at frame 1: 0\.34\d m/s exceeds the 0\.250 m/s limit"):
        replay_motion(robot, motion, limits)
    np.testing.assert_array_equal(_pos(robot), home)


def test_check_trajectory_names_acceleration_and_start_jump():
    limits = SafetyLimits.for_table(0.2)
    still = np.tile([0.6, 0.0, 0.25], (50, 1))
    check_trajectory(still, limits, start_xyz=still[0])  # fine
    kinked = still.copy()
    kinked[25:, 0] += np.arange(25) * 0.002  # 0 -> 0.2 m/s in one frame: 20 m/s^2
    with pytest.raises(SafetyError, match=r"accelerates too hard at frame 2[56]"):
        check_trajectory(kinked, limits)
    with pytest.raises(SafetyError, match=r"frame 0 .* is 10\.0 mm from the current position"):
        check_trajectory(still, limits, start_xyz=still[0] + [0, 0, 0.01])
    below = still.copy()
    below[10, 2] = 0.15
    with pytest.raises(SafetyError, match=r"frame 10: z = 0\.1500 m is below the minimum 0\.1600"):
        check_trajectory(below, limits)


def test_too_deep_press_on_stiff_sponge_stops_holds_and_lifts(robot):
    robot.set_sponge(GRID["k4-f1"])
    robot.reset_to_home()
    limits = SafetyLimits.for_table(robot.table_height)
    th = robot.table_height
    home = _pos(robot)
    deep = np.array([home[0], home[1], th - 0.03])  # a wipe 3 cm below the table top
    press = _line(home, deep, 300)  # 3.3 cm in 3 s
    t = np.arange(WIPE_FRAMES - len(press)) / 100.0
    circle = deep + 0.03 * np.stack([np.cos(2 * math.pi * t / 5) - 1, np.sin(2 * math.pi * t / 5), 0 * t], axis=1)
    motion = np.concatenate([press, circle])
    check_trajectory(motion, limits)  # the plan itself is legal: inside the box, slow
    result = replay_motion(robot, motion, limits)
    stop = result.stop
    assert stop is not None and stop.phase == "playback"
    assert 0 < stop.frame < len(press), stop  # stopped while pressing in, not at the end
    assert np.linalg.norm(stop.force[:3]) > limits.max_force and stop.force[2] > 40, stop  # mostly normal
    assert len(result.episode) == stop.frame + 1 and not result.completed
    # Every measured position stayed inside the box.
    assert result.measured_all.shape[0] > len(result.episode)
    lo, hi = np.array(limits.box_min), np.array(limits.box_max)
    assert np.all(result.measured_all >= lo) and np.all(result.measured_all <= hi)
    # Hold: it did not keep going down after the stop; then lift: ends well above where it stopped.
    after = result.measured_all[len(result.approach) + len(result.episode) :]
    z_stop = result.episode.state[-1, 2]
    assert after[: limits.hold_frames, 2].min() > z_stop - 0.002
    assert after[-1, 2] > z_stop + 0.04
    assert np.allclose(after[-1, :2], result.episode.state[-1, :2], atol=0.002)  # vertical lift
    assert robot.get_observation()["fz"] < 0.5  # clear of the table


def test_replaying_a_demo_reproduces_its_force_profile(robot, demos):
    run = replay_dataset(robot, demos, 0)
    assert run.result.completed and run.result.stop is None
    assert len(run.episode.protocol()) == DEMO_FRAMES
    # as recorded: exploration, lift, approach (held to APPROACH_FRAMES), wipe, retreat
    assert (
        len(run.result.approach) == APPROACH_FRAMES and len(run.episode) > DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES
    )
    phases = protocol_phases(np.arange(len(run.episode)), LIFT_FRAMES + APPROACH_FRAMES)  # retreat: transit to the end
    np.testing.assert_array_equal(run.episode.phase, phases)
    _, ref = find_reference(demos, GRID["k2-f2"])
    m = replay_metrics(run.result.episode, ref)
    # Measured (see docs/replay.md): motion ~2.4 mm, fz ~0.18 N, force vector ~0.41 N.
    assert m["frames_compared"] == WIPE_FRAMES
    assert m["motion_rmse_m"] < 0.004
    assert m["normal_force_rmse_n"] < 0.4
    assert m["force_rmse_n"] < 0.8
    # Control: the same motion on a much stiffer, rougher sponge gives a clearly different profile.
    motion = ref.state[EXPLORATION_FRAMES:DEMO_FRAMES]
    robot.set_sponge(GRID["k4-f3"])
    robot.reset_to_home()
    other = replay_motion(
        robot, motion, SafetyLimits.for_table(robot.table_height, max_force=200, max_normal_force=200)
    )
    m_other = replay_metrics(other.episode, ref)
    assert m_other["normal_force_rmse_n"] > 3 * m["normal_force_rmse_n"]


def test_cli_replay_dataset_records_a_lerobot_episode(demos, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset

    out = tmp_path / "r"
    args = ["replay", "--dataset", str(demos), "--episode", "0", "--reference", str(demos), "--record-root", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "normal-force RMSE" in result.output and "motion RMSE" in result.output
    assert "summary: completed" in result.output
    fz_rmse = float(result.output.split("normal-force RMSE")[1].split()[0])
    assert 0.0 < fz_rmse < 0.4
    ds = LeRobotDataset("hapticlog/r", root=out)
    ours = HapticDataset.open(out, "replay")
    recorded = ours.recorded_episode(0)  # the approach and retreat too: the whole command history
    assert ds.num_episodes == 1 and ds.num_frames == len(recorded) > DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES
    assert list(ours.episode_lengths()) == [DEMO_FRAMES]
    assert ours.sponges[0].name == "k2-f2"
    rec = ours.sponge_records[0]
    assert rec["source"]["episode"] == 0 and rec["completed"] is True
    assert abs(rec["metrics"]["normal_force_rmse_n"] - fz_rmse) < 1e-3


def test_cli_needs_exactly_one_source(demos):
    result = runner.invoke(app, ["replay"])
    assert isinstance(result.exception, HapticlogError) and "exactly one of --policy" in str(result.exception)
    result = runner.invoke(app, ["replay", "--dataset", str(demos), "--policy", str(demos), "--sponge", "k2-f2"])
    assert isinstance(result.exception, HapticlogError) and "exactly one of --policy" in str(result.exception)


def test_cli_replay_policy(demos, tmp_path):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.train.api import train_lfd

    ds = HapticDataset.open(demos)
    # Fitted to this one demonstration (the paper's 10000 epochs), so the generated motion is a
    # close, safe copy of it; with 2000 epochs it still carries 15 mm spikes the speed check refuses.
    ckpt = train_lfd(None, ds.exploration_forces(), ds.wipe_motion(), tmp_path / "p", progress=False)
    out = tmp_path / "r"
    args = ["replay", "--policy", str(ckpt), "--sponge", "k2-f2", "--reference", str(demos), "--record-root", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "normal-force RMSE" in result.output
    assert HapticDataset.open(out, "replay").num_episodes == 1

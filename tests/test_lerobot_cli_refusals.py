"""lerobot-record with hapticlog's operators refuses what they cannot record when it parses its
command line, before any folder exists, in one line naming the flag to change; and a run refused
while recording leaves no folder behind (issue #25: LeRobot's usual --dataset.fps=30 recorded
37 s before hapticlog refused the dataset; a run without --robot.start=contact left an empty folder
the corrected command then failed on). Each runs the real lerobot-record as a user types it."""

from __future__ import annotations

import json
import time

from test_lerobot_cli import SPONGE, lerobot
from test_lerobot_record import _one_line

# a complete demonstrator command, as docs/lerobot.md gives it; each test changes one thing
DEMO = {
    "--robot.type": "pybullet_iiwa",
    "--robot.sponge": SPONGE,
    "--robot.start": "contact",
    "--teleop.type": "hapticlog_demonstrator",
    "--dataset.repo_id": "local/demos",
    "--dataset.fps": "100",
    "--dataset.num_episodes": "1",
    "--dataset.episode_time_s": "60",
    "--dataset.reset_time_s": "0",
    "--dataset.single_task": "wipe",
    "--dataset.push_to_hub": "false",
    "--dataset.video": "false",
    "--play_sounds": "false",
}
PARSE_S = 120  # well inside the time a recording takes (24 s of episode after start-up); start-up is slow here


def _record(tmp_path, root, drop=(), **change):
    flags = {**DEMO, "--dataset.root": str(root), **{f"--{k.replace('__', '.')}": v for k, v in change.items()}}
    args = [f"{k}={v}" for k, v in flags.items() if k not in drop]
    start = time.monotonic()
    proc = lerobot("record", *args, tmp=tmp_path, check=False)
    return proc, time.monotonic() - start


def _refused_at_parse(proc, seconds, root, says):
    _one_line(proc, says)
    assert "Recording episode" not in proc.stderr, proc.stderr[-2000:]  # not one frame recorded
    assert not root.exists()
    assert seconds < PARSE_S


def test_lerobots_usual_rate_is_refused_before_recording(tmp_path):
    root = tmp_path / "demos"
    proc, seconds = _record(tmp_path, root, dataset__fps="30")
    _refused_at_parse(proc, seconds, root, "--dataset.fps=30: hapticlog's operators record at 100 Hz")
    assert "use --dataset.fps=100" in proc.stderr


def test_a_start_away_from_contact_is_refused_and_leaves_no_folder(tmp_path):
    root = tmp_path / "demos"
    proc, seconds = _record(tmp_path, root, drop=("--robot.start",))
    _refused_at_parse(proc, seconds, root, "--robot.start=home")
    assert "pass --robot.start=contact" in proc.stderr


def test_a_timer_shorter_than_the_episode_is_refused_before_recording(tmp_path):
    # 2441 frames at 100 Hz are 24.4 s on any machine: 20 s ends every episode before its protocol does
    root = tmp_path / "demos"
    proc, seconds = _record(tmp_path, root, dataset__episode_time_s="20")
    _refused_at_parse(proc, seconds, root, "--dataset.episode_time_s=20: the hapticlog_demonstrator episode is 2441")
    assert "measured now" in proc.stderr and "use --dataset.episode_time_s=" in proc.stderr


def test_an_empty_task_is_refused_before_recording(tmp_path):
    root = tmp_path / "demos"
    proc, seconds = _record(tmp_path, root, drop=("--dataset.single_task",))
    _refused_at_parse(proc, seconds, root, "--dataset.single_task is empty")


def test_lerobots_defaults_are_named_together_in_one_line(tmp_path):
    """A LeRobot user's command (LeRobot's defaults: 30 Hz, 50 episodes, no task, the arm at home)
    learns every flag to change at once."""
    root = tmp_path / "demos"
    proc, seconds = _record(
        tmp_path,
        root,
        drop=("--robot.start", "--dataset.fps", "--dataset.num_episodes", "--dataset.single_task"),
    )
    _refused_at_parse(proc, seconds, root, "--robot.start=contact")
    line = next(line for line in proc.stderr.splitlines() if line.startswith("hapticlog: error:"))
    for fix in ("--dataset.fps=100", "--dataset.num_episodes=1", "--dataset.single_task="):
        assert fix in line, line


def test_an_arm_the_operator_cannot_hold_is_refused_before_recording(tmp_path):
    root = tmp_path / "demos"
    proc, seconds = _record(
        tmp_path, root, drop=("--robot.sponge", "--robot.start"), robot__type="franka_fr3", robot__table_height="0.1"
    )
    _refused_at_parse(proc, seconds, root, "--robot.type=franka_fr3")
    assert "use --robot.type=pybullet_iiwa or --robot.type=lab_iiwa" in proc.stderr


def test_an_existing_folder_is_refused_naming_resume(tmp_path):
    root = tmp_path / "demos"
    root.mkdir()  # e.g. what an earlier refused run left
    proc, seconds = _record(tmp_path, root)
    _one_line(proc, "already exists, so add this episode to it with --resume=true")
    assert "FileExistsError" not in proc.stderr and "Recording episode" not in proc.stderr
    assert list(root.iterdir()) == [] and seconds < PARSE_S


def test_a_refusal_while_recording_leaves_no_folder(tmp_path):
    """A policy folder the verified loader refuses is read at frame 400, after lerobot-record made the
    dataset: the refusal is one line and the folder, holding no episode, is gone, so the corrected
    command can use the same --dataset.root."""
    policy = tmp_path / "not_a_policy"
    policy.mkdir()
    (policy / "config.json").write_text(json.dumps({"type": "act"}))
    root = tmp_path / "rollout"
    proc, _ = _record(
        tmp_path,
        root,
        teleop__type="hapticlog_policy",
        teleop__policy=str(policy),
        dataset__repo_id="local/rollout",
    )
    _one_line(proc, str(policy))
    assert "Recording episode" in proc.stderr  # refused while recording, not at parse time
    assert not root.exists()

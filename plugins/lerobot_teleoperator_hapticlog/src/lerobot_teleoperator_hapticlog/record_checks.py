"""What lerobot-record's configuration must say when one of hapticlog's operators records, checked
when the command line is parsed, before any dataset folder is made or the arm connected; and a
refused run leaves no folder behind.

Where. lerobot-record's `main()` imports the plugins (register_third_party_plugins) and then calls
`record()`, whose `parser.wrap` parses the whole command line into a `RecordConfig` with draccus:
RecordConfig's `__post_init__` is the first code that sees the robot, the teleoperator and the
dataset options together, and it runs before `record()` builds anything. The robot's and the
teleoperator's own config classes run at parse time too but see only their own fields, and the
rate, task, episode count and timer are dataset fields. So `install_record_checks()` wraps
RecordConfig's `__post_init__` (after LeRobot's own) and `check_record_config` refuses, in one
line naming the flags to change, what a hapticlog operator cannot record. Only runs whose
`--teleop.type` is one of hapticlog's operators are checked; every other run is LeRobot's.

* `--robot.type` pybullet_iiwa or lab_iiwa, `--robot.start=contact`: the operators hold the one
  simulated arm of this process (hapticlog.robots.pybullet_iiwa.connected_arm) and begin with the
  exploration, which starts in contact; otherwise the first action is refused, after the folder
  is made.
* `--dataset.fps=100`: the protocol's frames are 10 ms (hapticlog.episode.FPS); hapticlog refuses
  a dataset of any other rate, and at 30 Hz the 2441 frames would need 81 s.
* `--dataset.num_episodes=1`: lerobot-record (0.6.1) calls the same teleoperator for every episode
  with no per-episode hook (lerobot/scripts/lerobot_record.py, record(): `teleop.connect()` once,
  then `record_loop` per episode), and the robot keeps the one `--robot.sponge` and is not brought
  back to the contact start: a second episode would hold the arm still where the first ended. The
  next sponge is `--resume=true`.
* `--dataset.single_task` given: it is kept as the episode's task, any text (hapticlog's reader
  labels a lerobot-record recording's phases by frame number, hapticlog.dataset.lerobot_recorded);
  an empty one would leave the episode with no task.
* `--teleop.policy` an existing folder (the verified loader reads it at frame 400).
* `--dataset.root`: a new folder, or an existing one with `--resume=true` (LeRobot's own
  FileExistsError / missing-dataset errors come later, as tracebacks).
* `--dataset.episode_time_s` long enough for the operator's whole episode on this machine now: the
  operator ends its episode itself (episode_end), so the timer is only an upper bound, but one that
  ends it first leaves an incomplete episode that hapticlog refuses. lerobot-record's loop paces
  each frame to 1/fps and runs slower when the machine is loaded, so the rate it reaches is
  measured here (`measure_loop_rate`, about a second, only once every other check passed) and the
  timer must cover the episode's frames at that rate with LOOP_MARGIN to spare.

The kind. The operator is known here, not in the dataset LeRobot writes, so the kind is written
into `label.sponge`'s `info` as hapticlog's one kind mark, `hapticlog_kind`
(hapticlog.dataset.labels.KIND_INFO_KEY, the mark hapticlog's own writer puts there, so LeRobot's
merge accepts a recording beside a `hapticlog record demo` dataset): a policy run is read as a
`replay` dataset, a demonstration as a `demo` one. lerobot-record builds the
features with `combine_feature_dicts`, which keeps only dtype, names and shape of a vector, so
the name lerobot_record calls is wrapped to add it to the result (as episode_end wraps
init_keyboard_listener).

Nothing left behind. A refusal that comes while recording (a policy the verified loader or the
safety plan refuses at frame 400) reaches lerobot-record after `LeRobotDataset.create` made the
folder; LeRobot finalizes it with no episode, and the corrected command would then fail with
FileExistsError. `record` (the name lerobot-record's `main()` calls) is wrapped so that, for a run
of one of hapticlog's operators that ends in an exception, a folder this run made (it did not exist
when the command line was checked, and this is not a `--resume=true` run) that holds no saved
episode is removed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hapticlog.dataset.labels import KIND_INFO_KEY, SPONGE_KEY
from hapticlog.dataset.lerobot_recorded import ROBOT_TYPES
from hapticlog.episode import (
    APPROACH_FRAMES,
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    FPS,
    LIFT_FRAMES,
    POSITION_NAMES,
    RETREAT_FRAMES,
)
from hapticlog.errors import HapticlogError

from .episode_end import record_modules

if TYPE_CHECKING:
    from lerobot.robots.config import RobotConfig
    from lerobot.scripts.lerobot_record import RecordConfig
    from lerobot.teleoperators.config import TeleoperatorConfig


_KINDS = {"hapticlog_demonstrator": "demo", "hapticlog_policy": "replay"}
_KIND: list[str] = []  # the kind of this lerobot-record run, once its configuration is checked
_RUN: list[tuple[RecordConfig, bool]] = []  # (RecordConfig, whether its dataset folder existed when checked)

# The record loop does more per frame than the measurement (LeRobot's processors and add_frame, the
# operator's own computing, the policy's inference at frame 400) and the load can change while it
# runs: measured here under load, lerobot-record reached 78 Hz where measure_loop_rate said 88 Hz.
LOOP_MARGIN = 1.2
POLICY_ALLOWANCE_S = 5.0  # hapticlog_policy loads, generates and checks its motion at frame 400
MEASURE_S = 1.0


def episode_frames(teleop: TeleoperatorConfig) -> int:
    """lerobot-record frames of one operator episode (episode_end), every commanded position a frame:
    the protocol's 2400, the one more LeRobot's alignment needs, and the transits (hapticlog.episode):
    the demonstrator's lift (2441), the policy's lift, approach and retreat (2741); from the wipe for
    a demonstrator with `--teleop.explore=false` (2001: no exploration, no lift)."""
    if teleop.type == "hapticlog_policy":
        return DEMO_FRAMES + 1 + LIFT_FRAMES + APPROACH_FRAMES + RETREAT_FRAMES
    if not getattr(teleop, "explore", True):
        return DEMO_FRAMES + 1 - EXPLORATION_FRAMES
    return DEMO_FRAMES + 1 + LIFT_FRAMES


def dataset_root(cfg: RecordConfig) -> Path | None:
    """The folder lerobot-record writes (LeRobotDataset.create / resume), or None while it is not
    known yet (no --dataset.root: $HF_LEROBOT_HOME/repo_id, which record() stamps with the time)."""
    from lerobot.utils.constants import HF_LEROBOT_HOME

    if cfg.dataset.root is not None:
        return Path(cfg.dataset.root)
    if cfg.resume or cfg.dataset.no_stamp:
        return Path(HF_LEROBOT_HOME).joinpath(cfg.dataset.repo_id)
    return None


def _option_problems(cfg: RecordConfig) -> list[str]:
    teleop, robot, dataset = cfg.teleop, cfg.robot, cfg.dataset
    op = f"--teleop.type={teleop.type}"
    if robot.type not in ROBOT_TYPES:
        # nothing else about the robot can be checked: its options are another robot's
        return [
            f"--robot.type={robot.type}: {op} holds the simulated arm it feels, so use --robot.type=pybullet_iiwa "
            "or --robot.type=lab_iiwa"
        ]
    problems: list[str] = []
    if robot.start != "contact":
        problems.append(
            f"--robot.start={robot.start}: {op} begins with the exploration, which starts in contact, so "
            "pass --robot.start=contact"
        )
    if dataset.fps != FPS:
        problems.append(
            f"--dataset.fps={dataset.fps}: hapticlog's operators record at {FPS} Hz (the protocol's frames are "
            f"10 ms), so use --dataset.fps={FPS}"
        )
    if dataset.num_episodes != 1:
        problems.append(
            f"--dataset.num_episodes={dataset.num_episodes}: {op} records one episode per run (lerobot-record "
            "does not reset the arm or the operator between episodes), so pass --dataset.num_episodes=1 and add "
            "the next episode with --resume=true"
        )
    if not dataset.single_task.strip():
        problems.append(
            "--dataset.single_task is empty, so pass the episode's task, e.g. --dataset.single_task=wipe (any text "
            "is kept as the episode's task, and hapticlog labels the phases by frame number)"
        )
    if teleop.type == "hapticlog_policy":
        if not teleop.policy:
            problems.append("--teleop.policy is empty, so pass --teleop.policy=DIR, a trained haptic_lfd checkpoint")
        elif not Path(teleop.policy).is_dir():
            problems.append(
                f"--teleop.policy={teleop.policy}: no such folder, so pass a trained haptic_lfd checkpoint folder"
            )
    root = dataset_root(cfg)
    if root is not None and not cfg.resume and root.exists():
        problems.append(
            f"--dataset.root={root} already exists, so add this episode to it with --resume=true, or name a new folder"
        )
    if root is not None and cfg.resume and not (root / "meta/info.json").exists():
        problems.append(f"--resume=true: {root} holds no dataset to add to, so drop --resume=true to make it")
    return problems


def measure_loop_rate(robot_cfg: RobotConfig, fps: int, seconds: float = MEASURE_S) -> float:
    """The rate, in frames per second, that a loop paced as lerobot-record's record_loop paces it
    (each frame's work, then precise_sleep for what is left of 1/fps) reaches on this machine now,
    with the work a frame of hapticlog's operator does on the arm (an observation and an action),
    on a throwaway copy of the configured arm (no GUI, left at home; disconnected again)."""
    from lerobot.utils.robot_utils import precise_sleep

    from hapticlog.robots.lab_iiwa import LabIiwa
    from hapticlog.robots.pybullet_iiwa import PyBulletIiwa

    arm_class = LabIiwa if robot_cfg.type == "lab_iiwa" else PyBulletIiwa
    arm = arm_class(dataclasses.replace(robot_cfg, gui=False, start="home"))
    arm.connect()
    try:
        obs = arm.get_observation()
        hold = {k: obs[k] for k in POSITION_NAMES}
        frames, period = max(1, round(seconds * fps)), 1.0 / fps
        start = time.perf_counter()
        for _ in range(frames):
            tick = time.perf_counter()
            arm.get_observation()
            arm.send_action(hold)
            precise_sleep(max(period - (time.perf_counter() - tick), 0.0))
        return frames / (time.perf_counter() - start)
    finally:
        arm.disconnect()


def timer_problem(cfg: RecordConfig, rate: float) -> str | None:
    frames = episode_frames(cfg.teleop)
    allowance = POLICY_ALLOWANCE_S if cfg.teleop.type == "hapticlog_policy" else 0.0
    needed = frames / rate * LOOP_MARGIN + allowance
    if cfg.dataset.episode_time_s >= needed:
        return None
    return (
        f"--dataset.episode_time_s={cfg.dataset.episode_time_s}: the {cfg.teleop.type} episode is {frames} "
        f"frames, {needed:.0f} s at this machine's loop rate (measured now: {rate:.0f} of {cfg.dataset.fps} Hz, "
        f"with {LOOP_MARGIN - 1:.0%} to spare), and a timer that ends it first leaves it incomplete, so use "
        f"--dataset.episode_time_s={10 * math.ceil(needed / 10)} (the operator ends the episode itself, so a "
        "longer timer costs nothing)"
    )


def check_record_config(cfg: RecordConfig) -> None:
    kind = _KINDS.get(str(getattr(cfg.teleop, "type", "")))
    if kind is None:
        return
    problems = _option_problems(cfg)
    if not problems:  # the timer at the rate asked: only then is the measurement worth its second
        problem = timer_problem(cfg, measure_loop_rate(cfg.robot, cfg.dataset.fps))
        problems = [problem] if problem else []
    if problems:
        raise HapticlogError("; ".join(problems))
    root = dataset_root(cfg)
    _KIND[:] = [kind]
    _RUN[:] = [(cfg, root is not None and root.exists())]


def remove_unsaved_dataset() -> None:
    """After a checked run failed: remove the dataset folder it made if no episode was saved in it."""
    if not _RUN:
        return
    cfg, existed = _RUN[0]
    root = dataset_root(cfg)  # record() has stamped repo_id by now, if it made the folder
    if existed or cfg.resume or root is None or not root.is_dir():
        return
    try:
        import json

        saved = json.loads((root / "meta/info.json").read_text()).get("total_episodes", 0)
    except (OSError, ValueError, AttributeError):
        saved = 0  # made, but not even its info.json written
    if not saved:
        shutil.rmtree(root, ignore_errors=True)


def _marking(original: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    @functools.wraps(original)
    def combine_feature_dicts(*dicts: dict[str, Any]) -> dict[str, Any]:
        out = original(*dicts)
        if _KIND and SPONGE_KEY in out:
            out[SPONGE_KEY]["info"] = {KIND_INFO_KEY: _KIND[0]}
        return out

    combine_feature_dicts._hapticlog_kind = True  # type: ignore[attr-defined]
    return combine_feature_dicts


def _cleaning[**P, R](original: Callable[P, R]) -> Callable[P, R]:
    @functools.wraps(original)
    def record(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return original(*args, **kwargs)
        except BaseException:
            remove_unsaved_dataset()
            raise

    record._hapticlog_cleanup = True  # type: ignore[attr-defined]
    return record


def install_record_checks() -> None:
    """Idempotent: run check_record_config after RecordConfig's own __post_init__, mark the kind in
    the features lerobot-record combines, and remove the folder of a failed run that saved nothing."""
    from hapticlog.lerobot_version import check_lerobot_version, require

    for module in record_modules():
        check_lerobot_version()
        for name in ("combine_feature_dicts", "record", "RecordConfig"):
            require(module, name)
        if not getattr(module.combine_feature_dicts, "_hapticlog_kind", False):
            module.combine_feature_dicts = _marking(module.combine_feature_dicts)  # type: ignore[attr-defined]  # set on LeRobot's module
        if not getattr(module.record, "_hapticlog_cleanup", False):
            module.record = _cleaning(module.record)  # type: ignore[attr-defined]  # set on LeRobot's module
        config = module.RecordConfig
        original = config.__post_init__
        if getattr(original, "_hapticlog_checks", False):
            continue

        @functools.wraps(original)
        def post_init(self: RecordConfig, _original: Callable[[RecordConfig], None] = original) -> None:
            _original(self)
            check_record_config(self)

        post_init._hapticlog_checks = True  # type: ignore[attr-defined]
        config.__post_init__ = post_init

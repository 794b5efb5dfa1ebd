"""Stage 4 of the study: every motion explored-then-played open loop on its test sponge in the
simulator, in a pool of worker processes (one simulated arm each), behind the replay safety checks."""

from __future__ import annotations

import multiprocessing
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hapticlog.sponges import Sponge
from hapticlog.study.config import STUDY_LIMITS
from hapticlog.study.previous.records import Case, Playback

if TYPE_CHECKING:
    from hapticlog.robots.sim.arm import SimArm

# -- stage 4: playback (worker processes) ------------------------------------------------------

_robot: SimArm | None = None  # this worker's arm, made by _init_playback_worker
# one playback: the motion's key, its sponge (Sponge.to_json, so it pickles small) and the motion (T, 3) m
PlaybackTask = tuple[Case, dict[str, Any], npt.NDArray[np.float64]]


def _init_playback_worker() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _robot
    from hapticlog.robots.factory import make_sim_robot

    _robot = make_sim_robot()


def _playback(task: PlaybackTask) -> Playback:
    """Explore the sponge, then play `motion` open loop; the measured wipe frames."""
    from hapticlog.record.exploration import explore
    from hapticlog.replay.player import default_limits, replay_motion
    from hapticlog.replay.safety import SafetyError
    from hapticlog.study.config import STUDY_LIFT_FRAMES

    robot = _robot
    if robot is None:
        raise RuntimeError("_playback runs only in a worker set up by _init_playback_worker")
    key, sponge_json, motion = task
    sponge = Sponge.from_json(sponge_json)
    robot.set_sponge(sponge)
    explore(robot, lift_frames=STUDY_LIFT_FRAMES)
    limits = default_limits(robot, **STUDY_LIMITS)
    try:
        result = replay_motion(robot, motion, limits)
    except SafetyError as err:
        return Playback(key, completed=False, refused=str(err))
    ep = result.episode
    return Playback(
        key, completed=result.completed, force=ep.force, state=ep.state, peak_normal_force=result.peak_normal_force
    )


def play_all(tasks: list[PlaybackTask], workers: int) -> dict[Case, Playback]:
    if workers <= 1:
        _init_playback_worker()
        return {r.key: r for r in map(_playback, tasks)}
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(workers, initializer=_init_playback_worker) as pool:
        return {r.key: r for r in pool.imap_unordered(_playback, tasks, chunksize=2)}

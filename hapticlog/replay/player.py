"""Open-loop playback of a wiping motion (a policy's, or a recorded demonstration's) on a robot,
with safety checks before and during the motion, and force-profile metrics against a reference
demonstration (the paper's Table II). See docs/replay.md.

Open loop: every commanded position comes from the trajectory; the measured wrench and position
are recorded, never fed back (except to the force monitor, which can only stop the motion).

Public API:
    check_limits(robot, limits), check_motion(robot, motion, limits): refuse before anything moves
    replay_motion(robot, motion, limits, pace=False, on_frame=None) -> ReplayResult
    replay_policy(robot, policy_dir, sponge, limits=None, pace=False, ...) -> ReplayRun
    replay_dataset(robot, dataset_dir, episode, limits=None, pace=False, ...) -> ReplayRun
    find_reference(reference_dir, sponge) -> (index, Episode)
    replay_metrics(wipe, reference) -> dict
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from hapticlog.episode import (
    APPROACH_FRAMES,
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    PHASES,
    TRANSIT,
    WIPE_FRAMES,
    WRENCH_NAMES,
    Episode,
    frames_episode,
    xyz,
    xyz_action,
)
from hapticlog.errors import HapticlogError
from hapticlog.replay.metrics import EpisodeMetrics, episode_metrics
from hapticlog.replay.safety import (
    ForceMonitor,
    ForceStop,
    SafetyError,
    SafetyLimits,
    approach_path,
    bridged,
    check_trajectory,
    hard_limits_of,
    hold_and_lift,
    hold_and_lift_targets,
    step_limit_of,
)
from hapticlog.robots.factory import is_simulated
from hapticlog.robots.pacing import JitterReport, PacedRobot
from hapticlog.robots.protocol import ArmRobot, ForceReflexRobot, SimulatedRobot, is_a
from hapticlog.sponges import Sponge

_WIPE = PHASES.index("wipe")
F64 = npt.NDArray[np.float64]
# after each played frame: (frame index, commanded position (3,), the observation measured then)
FrameCallback = Callable[[int, F64, dict[str, Any]], None]


@dataclasses.dataclass
class ReplayResult:
    episode: Episode  # the played frames (phase wipe): action = commanded, state/force = measured
    # every frame commanded, as recorded: the approach (phase transit), the played frames (wipe), then
    # the hold and lift after a force stop or the retreat (transit), so its actions are the whole history
    recorded: Episode
    planned_frames: int  # len(motion)
    approach: F64  # (N, 3) commanded approach from the start position to motion[0]
    start: F64  # (3,) measured position before anything moved
    stop: ForceStop | None  # the force stop, if the monitor stopped the playback
    measured_all: F64  # (M, 3) every measured position: approach, playback, hold/lift, retreat
    jitter: JitterReport | None
    peak_normal_force: float
    peak_force: float

    @property
    def completed(self) -> bool:
        return self.stop is None and len(self.episode) == self.planned_frames


@dataclasses.dataclass
class ReplayRun:
    """A replay of a policy or a dataset episode: the recorded episode and what it came from."""

    result: ReplayResult
    episode: Episode  # recorded: exploration and its lift (if run), then result.recorded
    sponge: Sponge
    motion: F64  # (2000, 3) the commanded wipe motion
    exploration: Episode | None  # the 400 exploration frames, if run
    source: dict[str, str | int]  # {"policy": dir} or {"dataset": dir, "episode": index}


def check_limits(robot: object, limits: SafetyLimits) -> None:
    """The limits themselves, before anything else: none above the robot's hard limits, and the
    box on the robot's own table height (when it declares one). Needs no connection."""
    limits.check_within(hard_limits_of(robot))
    th = getattr(robot, "table_height", None)
    limits.check_table_height(th if isinstance(th, float | int) else None)


def check_motion(robot: object, motion: npt.ArrayLike, limits: SafetyLimits) -> F64:
    """`check_limits`, then the motion on its own (box, speed, acceleration), without reading the
    arm: what can be refused before anything moves, exploration included. Returns it (T, 3)."""
    check_limits(robot, limits)
    motion = np.asarray(motion, dtype=float)
    if motion.ndim != 2 or motion.shape[1] != 3 or len(motion) == 0:
        raise SafetyError(f"motion must have shape (T, 3), got {motion.shape}")
    check_trajectory(motion, limits)  # errors in trajectory frame numbers
    return motion


def plan_motion(
    robot: ArmRobot,
    motion: npt.ArrayLike,
    limits: SafetyLimits,
    start: npt.ArrayLike | None = None,
    *,
    approach_frames: int | None = None,
) -> tuple[F64, F64]:
    """Check the motion (`check_motion`), read the current position (no motion) unless `start` is
    given (where the arm will be: a dry run of an arm that goes home first), plan the approach to
    motion[0] and check the whole plan (approach + motion, from the start) against the limits.
    With `approach_frames` an approach that needs fewer frames first holds the start for the rest
    (hapticlog.episode.APPROACH_FRAMES: the length lerobot-record's policy operator records).
    Returns (start, approach); raises SafetyError."""
    motion = check_motion(robot, motion, limits)
    start = xyz(robot.get_observation()) if start is None else np.asarray(start, dtype=float)
    if not limits.in_box(start):
        raise SafetyError(
            f"the arm is at {np.round(start, 4).tolist()}, outside the workspace box "
            f"{np.round(limits.box_min, 4).tolist()} .. {np.round(limits.box_max, 4).tolist()}; move it into the box first"
        )
    approach = approach_path(start, motion[0], limits)
    if approach_frames is not None and len(approach) < approach_frames:
        approach = np.concatenate([np.repeat(start[None], approach_frames - len(approach), axis=0), approach])
    check_trajectory(np.concatenate([approach, motion]), limits, start_xyz=start)
    return start, approach


def replay_motion(
    robot: ArmRobot,
    motion: npt.ArrayLike,
    limits: SafetyLimits,
    pace: bool = False,
    *,
    on_frame: FrameCallback | None = None,
    retreat: bool = True,
    approach_frames: int | None = None,
) -> ReplayResult:
    """Check, approach, then play `motion` (T, 3) open loop at 100 Hz, stopping on excess force.

    Nothing is sent to the robot before the whole plan passed `check_trajectory`. The approach is a
    minimum-jerk line from the measured position to motion[0] at half the speed/acceleration limits,
    held first to `approach_frames` if given (`plan_motion`). Each playback frame: send motion[i],
    then measure. On a force over the limit (approach or playback) the playback ends: hold, lift
    clear (`hold_and_lift`). After a complete playback the arm rises vertically by
    `limits.lift_height` (`retreat`). The approach, hold, lift and retreat are frames of
    `ReplayResult.recorded` (phase transit), the played ones of both it and `episode`.
    `on_frame(i, commanded, observation)` is called after every playback frame (live view).
    """
    motion = np.asarray(motion, dtype=float)
    start, approach = plan_motion(robot, motion, limits, approach_frames=approach_frames)
    if is_a(robot, ForceReflexRobot):
        cast(ForceReflexRobot, getattr(robot, "wrapped", robot)).set_force_reflex(limits.max_force)
    arm = PacedRobot(robot) if pace and not isinstance(robot, PacedRobot) else robot
    monitor = ForceMonitor(limits)
    measured_all: list[F64] = []
    stop = None

    before: list[tuple[F64, dict[str, Any]]] = []  # the approach's frames: (commanded, measured)
    after: list[tuple[F64, dict[str, Any]]] = []  # the hold and lift, or the retreat

    def send(target: F64, frames: list[tuple[F64, dict[str, Any]]] | None = None) -> dict[str, Any]:
        arm.send_action(xyz_action(target))
        obs = arm.get_observation()
        measured_all.append(xyz(obs))
        if frames is not None:
            frames.append((target, obs))
        return obs

    for j, target in enumerate(approach):
        stop = monitor.check(send(target, before), j, "approach")
        if stop is not None:
            break
    force: list[list[float]] = []
    state: list[F64] = []
    action: list[F64] = []
    if stop is None:
        try:
            for i, target in enumerate(motion):
                obs = send(target)
                action.append(target)
                state.append(xyz(obs))
                force.append([obs[k] for k in WRENCH_NAMES])
                if on_frame is not None:
                    on_frame(i, target, obs)
                stop = monitor.check(obs, i, "playback")
                if stop is not None:
                    break
        except KeyboardInterrupt:
            # Ctrl-C in contact: release the sponge (hold, lift clear, as a force stop does), then stop
            hold_and_lift(arm, limits)
            raise
    if stop is not None or retreat:
        # after a force stop: hold, lift clear; after a complete playback: the retreat, a rise only
        lift_limits = limits if stop is not None else dataclasses.replace(limits, hold_frames=0)
        targets = hold_and_lift_targets(xyz(arm.get_observation()), lift_limits)
        last = action[-1] if action else before[-1][0]  # the target sent last (the approach has >= 1 frame)
        for target in bridged(last, targets, step_limit_of(robot)):  # within the arm's step limit
            send(target, after)
    played = Episode(np.array(force), np.array(state), np.array(action), np.full(len(force), _WIPE)) if force else None
    parts = (frames_episode(before, TRANSIT), played, frames_episode(after, TRANSIT) if after else None)
    recorded = Episode.concat([part for part in parts if part is not None])
    if played is None:  # stopped during the approach: one frame so the result still holds an Episode
        obs = arm.get_observation()
        played = Episode(np.array([[obs[k] for k in WRENCH_NAMES]]), xyz(obs)[None], start[None], np.array([_WIPE]))
    episode = played
    jitter = arm.pacer.report() if isinstance(arm, PacedRobot) else None
    return ReplayResult(
        episode=episode,
        recorded=recorded,
        planned_frames=len(motion),
        approach=approach,
        start=start,
        stop=stop,
        measured_all=np.asarray(measured_all, dtype=float).reshape(-1, 3),
        jitter=jitter,
        peak_normal_force=monitor.peak_normal,
        peak_force=monitor.peak_force,
    )


# -- references and metrics ------------------------------------------------------------------


def same_sponge(a: Sponge, b: Sponge) -> bool:
    if a.name is not None or b.name is not None:
        return a.name == b.name
    return all(
        np.isclose(x, y, rtol=1e-6, atol=1e-9)
        for x, y in (
            (a.stiffness, b.stiffness),
            (a.lateral_friction, b.lateral_friction),
            (a.spinning_friction, b.spinning_friction),
        )
    )


def find_reference(reference_dir: str | Path, sponge: Sponge) -> tuple[int, Episode]:
    """The first demonstration in `reference_dir` of the same sponge (same name; for an unnamed
    custom sponge, equal values)."""
    from hapticlog.dataset.reader import HapticDataset

    ds = HapticDataset.open(reference_dir, "demo")
    for i, s in enumerate(ds.sponges):
        if same_sponge(s, sponge) and ds.episode_lengths()[i] >= DEMO_FRAMES:
            return i, ds.episode(i)
    label = sponge.name or f"k={sponge.stiffness:g}:mu={sponge.lateral_friction:g}:spin={sponge.spinning_friction:g}"
    have = sorted({s.name or "custom" for s in ds.sponges})
    raise HapticlogError(f"{reference_dir} has no demonstration of sponge {label} (it has: {', '.join(have)})")


def replay_metrics(wipe: Episode, reference: Episode) -> EpisodeMetrics:
    """`hapticlog.replay.metrics.episode_metrics` of a played wipe (frames from playback start) against
    the reference demonstration's wipe (its frames 400-2399), the paper's Table II comparison."""
    ref = reference.slice(EXPLORATION_FRAMES, DEMO_FRAMES) if len(reference) >= DEMO_FRAMES else reference
    return episode_metrics(wipe, ref)


# -- the two sources -------------------------------------------------------------------------


def dataset_motion(dataset_dir: str | Path, episode: int) -> tuple[F64, Sponge, Episode]:
    """(2000, 3) measured wipe motion of a demonstration episode, its sponge, and the episode."""
    from hapticlog.dataset.reader import HapticDataset

    ds = HapticDataset.open(dataset_dir)
    ep = ds.episode(episode)
    if len(ep) < DEMO_FRAMES:
        raise HapticlogError(
            f"{dataset_dir} episode {episode} has {len(ep)} frames; a demonstration with {DEMO_FRAMES} "
            f"(exploration + {WIPE_FRAMES} wipe frames) is needed"
        )
    return ep.state[EXPLORATION_FRAMES:DEMO_FRAMES].astype(np.float64), ds.sponges[episode], ep


def policy_motion(policy_dir: str | Path, forces: npt.ArrayLike) -> F64:
    try:
        from hapticlog.train.inference import generate_motion
    except ImportError as err:
        raise HapticlogError(f"policy inference is not available ({err})") from None
    motion: F64 = np.asarray(generate_motion(policy_dir, np.asarray(forces, dtype=np.float32)[None]), dtype=float)
    if motion.shape[1:] != (WIPE_FRAMES, 3):
        raise HapticlogError(f"the policy generated a motion of shape {motion.shape[1:]}, expected ({WIPE_FRAMES}, 3)")
    first: F64 = motion[0]
    return first


def _explore(arm: ArmRobot, sponge: Sponge | None) -> Episode:
    """The exploration and its lift (phase transit), recorded."""
    from hapticlog.record.exploration import explore

    if sponge is not None and is_simulated(arm):
        cast(SimulatedRobot, arm).set_sponge(sponge)  # is_simulated looks through a PacedRobot
    return explore(arm, record_lift=True)


def replay_dataset(
    robot: ArmRobot,
    dataset_dir: str | Path,
    episode: int,
    limits: SafetyLimits | None = None,
    pace: bool = False,
    *,
    on_frame: FrameCallback | None = None,
) -> ReplayRun:
    """Play back a demonstration's measured wipe motion (frames 400-2399) on the same sponge.

    The motion (from the file) and the limits are checked before anything moves. On the simulator
    the dataset's sponge is set and the standard exploration run first, so the arm starts the wipe from the same contact state (lifted above the explored spot) as the demo;
    the recorded episode is then exploration, lift and `ReplayResult.recorded` (approach, playback,
    retreat), whose protocol frames are a demonstration's. On a real arm the
    mounted sponge is the user's business and only the wipe is played (no exploration)."""
    limits = limits or default_limits(robot)
    motion, sponge, _ = dataset_motion(dataset_dir, episode)
    check_motion(robot, motion, limits)  # the file's motion is refused before the exploration moves the arm
    explored = _explore(PacedRobot(robot) if pace else robot, sponge) if is_simulated(robot) else None
    # replay_motion paces the playback with a pacer of its own: its jitter report is the playback's
    result = replay_motion(robot, motion, limits, pace, on_frame=on_frame, approach_frames=APPROACH_FRAMES)
    parts = [explored, result.recorded] if explored is not None else [result.recorded]
    return ReplayRun(
        result,
        Episode.concat(parts),
        sponge,
        motion,
        explored.slice(0, EXPLORATION_FRAMES) if explored is not None else None,
        {"dataset": str(Path(dataset_dir).resolve()), "episode": int(episode)},
    )


def replay_policy(
    robot: ArmRobot,
    policy_dir: str | Path,
    sponge: Sponge,
    limits: SafetyLimits | None = None,
    pace: bool = False,
    *,
    on_frame: FrameCallback | None = None,
) -> ReplayRun:
    """Explore (sim: on `sponge`), generate the wipe motion from the exploration wrench, play it.
    The limits are checked before the exploration, the generated motion before it is played.
    The recorded episode is the 400 exploration frames, the lift, then `ReplayResult.recorded` (the
    approach, the played frames, the retreat): its protocol frames are a demonstration's."""
    limits = limits or default_limits(robot)
    check_limits(robot, limits)  # the motion depends on the exploration; the limits do not
    explored = _explore(PacedRobot(robot) if pace else robot, sponge)
    exploration = explored.slice(0, EXPLORATION_FRAMES)
    motion = policy_motion(policy_dir, exploration.force)
    # a fresh pacer for the playback, so the inference time is not counted as a late period
    result = replay_motion(robot, motion, limits, pace, on_frame=on_frame, approach_frames=APPROACH_FRAMES)
    return ReplayRun(
        result,
        Episode.concat([explored, result.recorded]),
        sponge,
        motion,
        exploration,
        {"policy": str(Path(policy_dir).resolve())},
    )


def default_limits(robot: object, **overrides: Any) -> SafetyLimits:
    """The table-derived defaults, using the robot's table height when it knows it, inside the
    robot's own workspace box when it has one."""
    th = getattr(robot, "table_height", None)
    return within_robot_box(SafetyLimits.for_table(th if isinstance(th, float | int) else None, **overrides), robot)


def within_robot_box(limits: SafetyLimits, robot: object) -> SafetyLimits:
    """`limits` with its box cut to the robot's own `workspace_box` (a real arm's driver box, which
    refuses every target outside it), so the plan checked before moving is the one the driver takes."""
    box = getattr(robot, "workspace_box", None)
    if box is None:
        return limits
    lo = np.maximum(limits.box_min, box[0])
    hi = np.minimum(limits.box_max, box[1])
    if np.any(lo >= hi):
        raise SafetyError(
            f"the replay's workspace box {list(limits.box_min)} .. {list(limits.box_max)} m and the robot's own "
            f"{list(box[0])} .. {list(box[1])} m do not overlap"
        )
    return dataclasses.replace(limits, box_min=tuple(lo.tolist()), box_max=tuple(hi.tolist()))

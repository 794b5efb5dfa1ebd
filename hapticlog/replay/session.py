"""One replay as a library call (what `hapticlog replay` runs): the request checked before anything
connects, the arm connected, then either the plan checked without moving (a dry run) or the motion
played, with a typed report; `record` appends a played replay to a replay dataset. The CLI
(hapticlog/cli/replay.py) parses options into a ReplayRequest and prints what comes back.

    request = ReplayRequest(dataset=Path("demos"), episode=0, reference=Path("demos"))
    with ReplaySession(request) as session:
        report = session.plan() if session.dry else session.play()
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hapticlog.episode import APPROACH_FRAMES, Episode
from hapticlog.errors import HapticlogError
from hapticlog.limits import ABOVE_TABLE, BELOW_TABLE, SafetyLimits
from hapticlog.replay import player as rp
from hapticlog.replay.metrics import EpisodeMetrics, TrackingError, tracking_error
from hapticlog.sponges import Sponge

_default = SafetyLimits.default
F64 = npt.NDArray[np.float64]
EXACTLY_ONE = "give exactly one of --policy DIR (with --sponge) or --dataset DIR (with --episode)"
POLICY_NEEDS_SPONGE = "--policy needs --sponge NAME (a grid name like k2-f2, or k=..:mu=..)"


@dataclasses.dataclass(frozen=True)
class ReplayRequest:
    """What to play (a policy on a sponge, or a dataset episode), on which robot, within which limits."""

    policy: Path | None = None
    sponge: str | None = None  # with policy: a grid name or k=..:mu=..[:spin=..]
    dataset: Path | None = None
    episode: int = 0
    robot: str = "sim"
    robot_options: tuple[str, ...] = ()  # key=value fields of the robot config
    reference: Path | None = None  # demonstrations: compare with the first of the same sponge
    record_root: Path | None = None  # append the replay to this replay dataset (`record`)
    realtime: bool = False  # pace the simulator at 100 Hz (a real robot always is)
    dry_run: bool = False
    execute: bool = False  # real robots: really move
    max_speed: float = _default("max_speed")
    max_acceleration: float = _default("max_acceleration")
    max_force: float = _default("max_force")
    max_start_jump: float = _default("max_start_jump")
    table_height: float | None = None  # default: the robot's own, else 0.20
    below_table: float = BELOW_TABLE
    above_table: float = ABOVE_TABLE

    def check(self) -> None:
        """Refuse a request that names the wrong things together, before anything else happens."""
        if (self.policy is None) == (self.dataset is None):
            raise HapticlogError(EXACTLY_ONE)
        if self.policy is not None and self.sponge is None:
            raise HapticlogError(POLICY_NEEDS_SPONGE)
        if self.dataset is not None and self.sponge is not None:
            raise HapticlogError("--sponge goes with --policy; a --dataset episode brings its own sponge")
        if self.record_root is not None:  # the writer refuses it too, but only after the arm has played
            from hapticlog.dataset.files import refuse_inside_dataset

            refuse_inside_dataset(self.record_root, "the replay dataset --record-root")

    @property
    def source(self) -> str:
        return f"policy {self.policy}" if self.policy is not None else f"{self.dataset} episode {self.episode}"


@dataclasses.dataclass(frozen=True)
class DryRunPlan:
    """A plan that passed every check, and what it would do; nothing moved."""

    what: str
    home_from: F64 | None  # an arm that goes home first: from here ...
    home: F64 | None  # ... to here, then plays from there
    start: F64
    approach_frames: int
    motion_frames: int
    extent: tuple[F64, F64]  # the motion's (min xyz, max xyz), m
    peak_speed: float  # m/s over start, approach and motion
    peak_acceleration: float  # m/s^2
    limits: SafetyLimits
    simulated: bool


@dataclasses.dataclass(frozen=True)
class ReplayReport:
    """A played replay: the run, how well the arm tracked its commands, and (with a reference) the
    motion and force-profile errors against the reference demonstration."""

    request: ReplayRequest
    run: rp.ReplayRun
    tracking: TrackingError  # of the played frames
    metrics: EpisodeMetrics | None  # replay_metrics against the reference, if one was given
    reference_episode: int | None
    reference_demo: Episode | None
    limits: SafetyLimits
    table_height: float | None  # the request's, else the robot's own (None: the default table)
    robot_name: str

    @property
    def sponge_label(self) -> str:
        s = self.run.sponge
        return s.name or f"k={s.stiffness:g}:mu={s.lateral_friction:g}"

    @property
    def stopped(self) -> bool:
        return self.run.result.stop is not None


class ReplaySession:
    """The request checked, the robot made and the limits and (for a dataset) the whole motion checked
    on construction, all before connecting; connected for the `with` block."""

    def __init__(self, request: ReplayRequest) -> None:
        from hapticlog.robots.factory import make_robot_from_spec
        from hapticlog.robots.options import parse_options
        from hapticlog.sponges import parse_one_sponge

        request.check()
        self.request = request
        chosen = parse_one_sponge(request.sponge) if request.sponge is not None else None
        execute = request.execute and not request.dry_run
        self.arm = make_robot_from_spec(request.robot, parse_options(list(request.robot_options)), execute=execute)
        th = request.table_height if request.table_height is not None else getattr(self.arm, "table_height", None)
        self.table_height: float | None = th
        limits = SafetyLimits.for_table(
            th,
            below=request.below_table,
            above=request.above_table,
            max_speed=request.max_speed,
            max_acceleration=request.max_acceleration,
            max_force=request.max_force,
            max_normal_force=request.max_force,
            max_start_jump=request.max_start_jump,
        )
        self.limits = rp.within_robot_box(limits, self.arm)  # a real arm's driver refuses targets outside its box
        rp.check_limits(self.arm, self.limits)
        if request.dataset is not None:
            motion, chosen, _ = rp.dataset_motion(request.dataset, request.episode)
            rp.check_motion(self.arm, motion, self.limits)
        if chosen is None:  # check() refuses this first
            raise HapticlogError(POLICY_NEEDS_SPONGE)
        self.sponge: Sponge = chosen
        self.ref = rp.find_reference(request.reference, chosen) if request.reference is not None else None
        self.simulated = False
        self.dry = True

    def __enter__(self) -> ReplaySession:
        from hapticlog.robots.factory import is_simulated

        self.arm.connect()
        self.simulated = is_simulated(self.arm)
        self.dry = self.request.dry_run or (not self.simulated and not self.request.execute)
        return self

    def __exit__(self, *exc: object) -> None:
        self.arm.disconnect()

    def plan(self) -> DryRunPlan:
        """The motion planned and checked as `play` would (a policy's generated from the reference
        demonstration's recorded exploration, since exploring moves the arm); nothing moves."""
        from hapticlog.episode import EXPLORATION_FRAMES

        request = self.request
        if request.dataset is not None:
            motion, _, _ = rp.dataset_motion(request.dataset, request.episode)
            what = f"{request.dataset} episode {request.episode}"
        else:
            if self.ref is None or request.policy is None:
                raise HapticlogError(
                    "a dry run of --policy cannot explore (that moves the arm); give --reference DEMOS so the "
                    "motion is generated from that demo's recorded exploration"
                )
            motion = rp.policy_motion(request.policy, self.ref[1].force[:EXPLORATION_FRAMES])
            what = f"policy {request.policy} (from the reference demo's exploration)"
        home = getattr(self.arm, "start_on_execute", None)  # an arm that goes home before it plays
        here = np.array([self.arm.get_observation()[k] for k in "xyz"]) if home is not None else None
        start, approach = rp.plan_motion(self.arm, motion, self.limits, start=home, approach_frames=APPROACH_FRAMES)
        plan = np.concatenate([start[None], approach, motion])
        return DryRunPlan(
            what=what,
            home_from=here,
            home=None if home is None else np.asarray(home),
            start=start,
            approach_frames=len(approach),
            motion_frames=len(motion),
            extent=(motion.min(axis=0), motion.max(axis=0)),
            peak_speed=float((np.linalg.norm(np.diff(plan, axis=0), axis=1) * 100).max()),
            peak_acceleration=float((np.linalg.norm(np.diff(plan, n=2, axis=0), axis=1) * 1e4).max()),
            limits=self.limits,
            simulated=self.simulated,
        )

    def play(self, on_frame: rp.FrameCallback | None = None) -> ReplayReport:
        """Play the motion open loop behind the safety checks (a policy's: explore, encode, decode
        first); `on_frame(i, commanded, observation)` after each played frame."""
        request = self.request
        pace = request.realtime or not self.simulated
        if request.dataset is not None:
            run = rp.replay_dataset(self.arm, request.dataset, request.episode, self.limits, pace, on_frame=on_frame)
        elif request.policy is not None:
            run = rp.replay_policy(self.arm, request.policy, self.sponge, self.limits, pace, on_frame=on_frame)
        else:  # check() refuses this first
            raise HapticlogError(EXACTLY_ONE)
        ref = self.ref
        return ReplayReport(
            request=request,
            run=run,
            tracking=tracking_error(run.result.episode),
            metrics=rp.replay_metrics(run.result.episode, ref[1]) if ref is not None else None,
            reference_episode=ref[0] if ref is not None else None,
            reference_demo=ref[1] if ref is not None else None,
            limits=self.limits,
            table_height=self.table_height,
            robot_name=getattr(self.arm, "name", request.robot),
        )


def record(report: ReplayReport, root: Path) -> int:
    """Append the played replay to the replay dataset at `root` (made on first use), with what it was
    played from, its limits, tracking error and metrics; the episode's index."""
    from hapticlog.dataset.writer import HapticDatasetWriter

    res, reference = report.run.result, report.request.reference
    extra = {
        "source": report.run.source,
        "metrics": report.metrics,
        "reference": {"dataset": str(reference.resolve()), "episode": report.reference_episode}
        if reference is not None and report.reference_episode is not None
        else None,
        "completed": res.completed,
        "tracking_error": report.tracking,
        "force_stop": res.stop.to_json() if res.stop is not None else None,
        "limits": report.limits.to_json(),
        "pacing": res.jitter.to_json() if res.jitter is not None else None,
    }
    recording = {"robot": report.robot_name, "table_height": report.limits.table_height}
    with HapticDatasetWriter.open_or_create(root, "replay", recording=recording, commit_every=1) as writer:
        index = writer.num_episodes
        writer.add_episode(report.run.episode, report.run.sponge, extra)
    return index

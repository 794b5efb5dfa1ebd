"""`hapticlog replay`: play a policy's or a demonstration's wiping motion open loop, safely, and
compare its force profile with a reference demonstration (see docs/replay.md)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from hapticlog.limits import ABOVE_TABLE, BELOW_TABLE, SafetyLimits

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt
    import rerun as rr

    from hapticlog.replay.metrics import EpisodeMetrics
    from hapticlog.replay.player import FrameCallback
    from hapticlog.replay.session import DryRunPlan, ReplayReport

_SAFETY = "Safety limits"
_default = SafetyLimits.default


def _fmt_metrics(m: EpisodeMetrics) -> list[str]:
    return [
        f"motion RMSE        {m['motion_rmse_m'] * 1000:8.2f} mm   (measured xyz vs reference demo, {m['frames_compared']} frames)",
        f"normal-force RMSE  {m['normal_force_rmse_n']:8.3f} N    (fz)",
        f"force RMSE         {m['force_rmse_n']:8.3f} N    (|f - f_ref|, fx fy fz)",
        f"wrench RMSE        {m['wrench_rmse']:8.3f} N|N·m (all six channels)",
    ]


def replay(
    policy: Annotated[Path | None, typer.Option("--policy", help="Policy checkpoint folder (with --sponge).")] = None,
    sponge: Annotated[
        str | None, typer.Option("--sponge", help="With --policy: grid name (k2-f2) or k=..:mu=..[:spin=..].")
    ] = None,
    dataset: Annotated[
        Path | None, typer.Option("--dataset", help="Demonstration dataset to play back (with --episode).")
    ] = None,
    episode: Annotated[
        int, typer.Option("--episode", "-e", min=0, help="With --dataset: the episode to play back.")
    ] = 0,
    robot: Annotated[str, typer.Option("--robot", help="'sim' or a LeRobot robot config type.")] = "sim",
    robot_option: Annotated[
        list[str], typer.Option("--robot-option", help="key=value field of the robot config (repeatable).")
    ] = [],  # noqa: B006
    reference: Annotated[
        Path | None, typer.Option("--reference", help="Demo dataset: compare with its first demo of the same sponge.")
    ] = None,
    record_root: Annotated[
        Path | None, typer.Option("--record-root", help="Append the replay as an episode of this replay dataset.")
    ] = None,
    realtime: Annotated[
        bool, typer.Option("--realtime", help="Pace the simulator at 100 Hz (a real robot always is).")
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Check and print the plan without moving (default on real robots).")
    ] = False,
    execute: Annotated[bool, typer.Option("--execute", help="Real robots: really move (otherwise a dry run).")] = False,
    max_speed: Annotated[
        float,
        typer.Option("--max-speed", help="m/s, commanded (at most the robot's hard limit).", rich_help_panel=_SAFETY),
    ] = _default("max_speed"),
    max_acceleration: Annotated[
        float,
        typer.Option(
            "--max-acceleration", help="m/s^2, commanded (at most the robot's hard limit).", rich_help_panel=_SAFETY
        ),
    ] = _default("max_acceleration"),
    max_force: Annotated[
        float,
        typer.Option(
            "--max-force",
            help="N, |f| and |fz| during playback (at most the sensor's rating).",
            rich_help_panel=_SAFETY,
        ),
    ] = _default("max_force"),
    max_start_jump: Annotated[
        float,
        typer.Option("--max-start-jump", help="m, current position to the first command.", rich_help_panel=_SAFETY),
    ] = _default("max_start_jump"),
    table_height: Annotated[
        float | None,
        typer.Option(
            "--table-height",
            help="m; must equal the robot's own if it has one (sim); default that, or 0.20.",
            rich_help_panel=_SAFETY,
        ),
    ] = None,
    below_table: Annotated[
        float, typer.Option("--below-table", help="m the box reaches below the table top.", rich_help_panel=_SAFETY)
    ] = BELOW_TABLE,
    above_table: Annotated[
        float, typer.Option("--above-table", help="m the box reaches above the table top.", rich_help_panel=_SAFETY)
    ] = ABOVE_TABLE,
    rerun: Annotated[bool, typer.Option("--rerun", help="Live view of the replay in a spawned Rerun viewer.")] = False,
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Save the Rerun recording to this .rrd file.", dir_okay=False)
    ] = None,
) -> None:
    """Play a wiping motion back open loop, with safety limits and force RMSE.

    The motion is a policy's (explore the sponge, generate, play) or a recorded demonstration's;
    with --reference, motion and force-profile RMSE against a demonstration of the same sponge."""
    from hapticlog.replay.session import ReplayRequest, ReplaySession, record

    request = ReplayRequest(
        policy=policy,
        sponge=sponge,
        dataset=dataset,
        episode=episode,
        robot=robot,
        robot_options=tuple(robot_option),
        reference=reference,
        record_root=record_root,
        realtime=realtime,
        dry_run=dry_run,
        execute=execute,
        max_speed=max_speed,
        max_acceleration=max_acceleration,
        max_force=max_force,
        max_start_jump=max_start_jump,
        table_height=table_height,
        below_table=below_table,
        above_table=above_table,
    )
    request.check()
    if rrd is not None or rerun:
        from hapticlog.viz.stream import check_rrd_path, check_viewer_can_spawn, finish

        if rrd is not None:
            check_rrd_path(rrd)  # before the arm moves
        if rerun:
            check_viewer_can_spawn()

    from hapticlog.record.recorder import sigterm_as_interrupt

    # Everything that can be refused without moving is refused before connecting: the limits (robot's
    # hard limits, its table height) and, for --dataset, the whole motion read from the file.
    with ReplaySession(request) as session:
        if session.dry:
            _print_plan(session.plan())
            return
        rec = _recording(rerun, rrd)
        on_frame = _live_logger(rec) if rec is not None else None
        try:
            with sigterm_as_interrupt():
                report = session.play(on_frame=on_frame)
            if rec is not None:
                _log_result(rec, report)
        finally:
            if rec is not None:
                from hapticlog.viz.stream import finish

                finish(rec)

    res = report.run.result
    typer.echo(
        f"replayed {request.source} on sponge {report.sponge_label}: {len(res.episode)}/{res.planned_frames} frames "
        f"(approach {len(res.approach)} frames), peak |fz| {res.peak_normal_force:.1f} N"
    )
    if res.stop is not None:
        typer.echo(str(res.stop))
    tracking = report.tracking
    typer.echo(
        f"tracking error (measured vs commanded, same frame): mean {tracking['mean_m'] * 1000:.2f} mm, "
        f"p99 {tracking['p99_m'] * 1000:.2f} mm, max {tracking['max_m'] * 1000:.2f} mm"
    )
    if res.jitter is not None:
        typer.echo(f"pacing: {res.jitter}")
    metrics = report.metrics
    if metrics is not None:
        typer.echo(f"vs {reference} episode {report.reference_episode} (same sponge):")
        for line in _fmt_metrics(metrics):
            typer.echo("  " + line)
    if record_root is not None:
        index = record(report, record_root)
        typer.echo(f"recorded as episode {index} of {record_root} ({len(report.run.episode)} frames)")
    summary = "stopped on force" if report.stopped else "completed"
    if metrics is not None:
        typer.echo(
            f"summary: {summary}; motion RMSE {metrics['motion_rmse_m'] * 1000:.2f} mm, normal-force RMSE "
            f"{metrics['normal_force_rmse_n']:.3f} N, wrench RMSE {metrics['wrench_rmse']:.3f}"
        )
    else:
        typer.echo(f"summary: {summary} (no --reference, no metrics)")
    if report.stopped:
        raise typer.Exit(3)


def _print_plan(plan: DryRunPlan) -> None:
    import numpy as np

    if plan.home is not None and plan.home_from is not None:
        typer.echo(
            f"dry run: with --execute the arm first goes home: from {np.round(plan.home_from, 4).tolist()} to "
            f"{np.round(plan.home, 4).tolist()} m (a planned motion, face down), then plays from there"
        )
    lo, hi = plan.extent
    limits = plan.limits
    typer.echo(f"dry run: {plan.what}: plan passes the safety checks; nothing was moved")
    typer.echo(
        f"  start {np.round(plan.start, 4).tolist()} m, approach {plan.approach_frames} frames, "
        f"motion {plan.motion_frames} frames"
    )
    typer.echo(
        f"  motion extent x [{lo[0]:.4f}, {hi[0]:.4f}] y [{lo[1]:.4f}, {hi[1]:.4f}] z [{lo[2]:.4f}, {hi[2]:.4f}] m"
    )
    typer.echo(
        f"  peak speed {plan.peak_speed:.3f} m/s (limit {limits.max_speed}), peak acceleration "
        f"{plan.peak_acceleration:.2f} m/s^2 (limit {limits.max_acceleration}), force limit {limits.max_force} N"
    )
    if not plan.simulated:
        typer.echo("  pass --execute to move the robot")


def _recording(live: bool, rrd: Path | None) -> rr.RecordingStream | None:
    if not live and rrd is None:
        return None
    from hapticlog.viz.blueprints import comparison_blueprint
    from hapticlog.viz.stream import make_recording

    return make_recording("hapticlog_replay", rrd_path=rrd, spawn=live, blueprint=comparison_blueprint())


def _live_logger(rec: rr.RecordingStream) -> FrameCallback:
    import rerun as rr

    from hapticlog.episode import xyz
    from hapticlog.viz.stream import set_frame

    def log(i: int, commanded: npt.NDArray[np.float64], obs: dict[str, Any]) -> None:
        set_frame(rec, i)  # playback frame i is the replayed episode's frame i (log_comparison's)
        rec.log("live/normal_force", rr.Scalars(obs["fz"]))
        rec.log("live/commanded", rr.Points3D([commanded], radii=0.004))
        rec.log("live/measured", rr.Points3D([xyz(obs)], radii=0.005))

    return log


def _log_result(rec: rr.RecordingStream, report: ReplayReport) -> None:
    from hapticlog.viz.comparison import log_comparison
    from hapticlog.viz.episode_log import log_episode
    from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

    run, reference = report.run, report.request.reference
    th = float(report.table_height) if report.table_height is not None else DEFAULT_TABLE_HEIGHT
    if report.reference_demo is not None and report.reference_episode is not None and reference is not None:
        from hapticlog.dataset.reader import HapticDataset

        ref_sponge = HapticDataset.open(reference, "demo").sponges[report.reference_episode]
        log_comparison(
            rec,
            run.episode,
            report.reference_demo,
            "comparison",
            sponge=run.sponge,
            reference_sponge=ref_sponge,
            table_height=th,
        )
    else:
        log_episode(rec, run.episode, run.sponge, prefix="comparison", table_height=th)

"""`hapticlog replay`: play a policy's or a demonstration's wiping motion open loop, safely, and
compare its force profile with a reference demonstration (see docs/replay.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hapticlog.errors import HapticlogError
from hapticlog.limits import ABOVE_TABLE, BELOW_TABLE, SafetyLimits

_SAFETY = "Safety limits"
_default = SafetyLimits.default


def _fmt_metrics(m: dict) -> list[str]:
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
    if (policy is None) == (dataset is None):
        raise HapticlogError("give exactly one of --policy DIR (with --sponge) or --dataset DIR (with --episode)")
    if policy is not None and sponge is None:
        raise HapticlogError("--policy needs --sponge NAME (a grid name like k2-f2, or k=..:mu=..)")
    if dataset is not None and sponge is not None:
        raise HapticlogError("--sponge goes with --policy; a --dataset episode brings its own sponge")
    if record_root is not None:  # the writer refuses it too, but only after the arm has played
        from hapticlog.dataset.files import refuse_inside_dataset

        refuse_inside_dataset(record_root, "the replay dataset --record-root")
    if rrd is not None or rerun:
        from hapticlog.viz.stream import check_rrd_path, check_viewer_can_spawn, finish

        if rrd is not None:
            check_rrd_path(rrd)  # before the arm moves
        if rerun:
            check_viewer_can_spawn()

    from hapticlog.record.recorder import sigterm_as_interrupt
    from hapticlog.replay import player as rp
    from hapticlog.replay.metrics import tracking_error
    from hapticlog.robots.factory import is_simulated, make_robot_from_spec
    from hapticlog.robots.options import parse_options
    from hapticlog.sponges import parse_one_sponge

    chosen = parse_one_sponge(sponge) if sponge is not None else None

    arm = make_robot_from_spec(robot, parse_options(robot_option), execute=execute and not dry_run)
    # Everything that can be refused without moving is refused before connecting: the limits (robot's
    # hard limits, its table height) and, for --dataset, the whole motion read from the file.
    th = table_height if table_height is not None else getattr(arm, "table_height", None)
    limits = SafetyLimits.for_table(
        th,
        below=below_table,
        above=above_table,
        max_speed=max_speed,
        max_acceleration=max_acceleration,
        max_force=max_force,
        max_normal_force=max_force,
        max_start_jump=max_start_jump,
    )
    limits = rp.within_robot_box(limits, arm)  # a real arm's driver refuses targets outside its own box
    rp.check_limits(arm, limits)
    if dataset is not None:
        motion, chosen, _ = rp.dataset_motion(dataset, episode)
        rp.check_motion(arm, motion, limits)
    assert chosen is not None  # --policy came with --sponge (checked above); an episode brings its own
    ref = rp.find_reference(reference, chosen) if reference is not None else None
    arm.connect()
    try:
        simulated = is_simulated(arm)
        dry = dry_run or (not simulated and not execute)
        pace = realtime or not simulated
        if dry:
            _dry_run(arm, rp, limits, policy, dataset, episode, ref, simulated)
            return
        rec = _recording(rerun, rrd)
        on_frame = _live_logger(rec) if rec is not None else None
        try:
            with sigterm_as_interrupt():
                if dataset is not None:
                    run = rp.replay_dataset(arm, dataset, episode, limits, pace, on_frame=on_frame)
                else:
                    assert policy is not None  # exactly one of --policy and --dataset (checked above)
                    run = rp.replay_policy(arm, policy, chosen, limits, pace, on_frame=on_frame)
            metrics = rp.replay_metrics(run.result.episode, ref[1]) if ref is not None else None
            if rec is not None:
                _log_result(rec, run, ref, reference, th)
        finally:
            if rec is not None:
                from hapticlog.viz.stream import check_rrd_path, check_viewer_can_spawn, finish

                finish(rec)
    finally:
        arm.disconnect()

    res = run.result
    source = f"policy {policy}" if policy is not None else f"{dataset} episode {episode}"
    label = chosen.name or f"k={chosen.stiffness:g}:mu={chosen.lateral_friction:g}"
    typer.echo(
        f"replayed {source} on sponge {label}: {len(res.episode)}/{res.planned_frames} frames "
        f"(approach {len(res.approach)} frames), peak |fz| {res.peak_normal_force:.1f} N"
    )
    if res.stop is not None:
        typer.echo(str(res.stop))
    tracking = tracking_error(res.episode)
    typer.echo(
        f"tracking error (measured vs commanded, same frame): mean {tracking['mean_m'] * 1000:.2f} mm, "
        f"p99 {tracking['p99_m'] * 1000:.2f} mm, max {tracking['max_m'] * 1000:.2f} mm"
    )
    if res.jitter is not None:
        typer.echo(f"pacing: {res.jitter}")
    if metrics is not None and ref is not None:
        typer.echo(f"vs {reference} episode {ref[0]} (same sponge):")
        for line in _fmt_metrics(metrics):
            typer.echo("  " + line)
    if record_root is not None:
        from hapticlog.dataset.writer import HapticDatasetWriter

        extra = {
            "source": run.source,
            "metrics": metrics,
            "reference": {"dataset": str(reference.resolve()), "episode": ref[0]}
            if ref is not None and reference is not None
            else None,
            "completed": res.completed,
            "tracking_error": tracking,
            "force_stop": res.stop.to_json() if res.stop is not None else None,
            "limits": limits.to_json(),
            "pacing": res.jitter.to_json() if res.jitter is not None else None,
        }
        recording = {"robot": getattr(arm, "name", robot), "table_height": limits.table_height}
        with HapticDatasetWriter.open_or_create(record_root, "replay", recording=recording, commit_every=1) as writer:
            index = writer.num_episodes
            writer.add_episode(run.episode, run.sponge, extra)
        typer.echo(f"recorded as episode {index} of {record_root} ({len(run.episode)} frames)")
    summary = "stopped on force" if res.stop is not None else "completed"
    if metrics is not None:
        typer.echo(
            f"summary: {summary}; motion RMSE {metrics['motion_rmse_m'] * 1000:.2f} mm, normal-force RMSE "
            f"{metrics['normal_force_rmse_n']:.3f} N, wrench RMSE {metrics['wrench_rmse']:.3f}"
        )
    else:
        typer.echo(f"summary: {summary} (no --reference, no metrics)")
    if res.stop is not None:
        raise typer.Exit(3)


def _dry_run(arm, rp, limits, policy, dataset, episode, ref, simulated: bool) -> None:
    import numpy as np

    from hapticlog.episode import EXPLORATION_FRAMES

    if dataset is not None:
        motion, _, _ = rp.dataset_motion(dataset, episode)
        what = f"{dataset} episode {episode}"
    else:
        if ref is None:
            raise HapticlogError(
                "a dry run of --policy cannot explore (that moves the arm); give --reference DEMOS so the "
                "motion is generated from that demo's recorded exploration"
            )
        motion = rp.policy_motion(policy, ref[1].force[:EXPLORATION_FRAMES])
        what = f"policy {policy} (from the reference demo's exploration)"
    home = getattr(arm, "start_on_execute", None)  # an arm that goes home before it plays
    if home is not None:
        here = np.array([arm.get_observation()[k] for k in "xyz"])
        typer.echo(
            f"dry run: with --execute the arm first goes home: from {np.round(here, 4).tolist()} to "
            f"{np.round(home, 4).tolist()} m (a planned motion, face down), then plays from there"
        )
    start, approach = rp.plan_motion(arm, motion, limits, start=home)
    plan = np.concatenate([start[None], approach, motion])
    speed = np.linalg.norm(np.diff(plan, axis=0), axis=1) * 100
    acc = np.linalg.norm(np.diff(plan, n=2, axis=0), axis=1) * 1e4
    lo, hi = motion.min(axis=0), motion.max(axis=0)
    typer.echo(f"dry run: {what}: plan passes the safety checks; nothing was moved")
    typer.echo(f"  start {np.round(start, 4).tolist()} m, approach {len(approach)} frames, motion {len(motion)} frames")
    typer.echo(
        f"  motion extent x [{lo[0]:.4f}, {hi[0]:.4f}] y [{lo[1]:.4f}, {hi[1]:.4f}] z [{lo[2]:.4f}, {hi[2]:.4f}] m"
    )
    typer.echo(
        f"  peak speed {speed.max():.3f} m/s (limit {limits.max_speed}), peak acceleration {acc.max():.2f} m/s^2 "
        f"(limit {limits.max_acceleration}), force limit {limits.max_force} N"
    )
    if not simulated:
        typer.echo("  pass --execute to move the robot")


def _recording(live: bool, rrd: Path | None):
    if not live and rrd is None:
        return None
    from hapticlog.viz.blueprints import comparison_blueprint
    from hapticlog.viz.stream import make_recording

    return make_recording("hapticlog_replay", rrd_path=rrd, spawn=live, blueprint=comparison_blueprint())


def _live_logger(rec):
    import rerun as rr

    from hapticlog.episode import xyz
    from hapticlog.viz.stream import set_frame

    def log(i: int, commanded, obs: dict) -> None:
        set_frame(rec, i)  # playback frame i is the replayed episode's frame i (log_comparison's)
        rec.log("live/normal_force", rr.Scalars(obs["fz"]))
        rec.log("live/commanded", rr.Points3D([commanded], radii=0.004))
        rec.log("live/measured", rr.Points3D([xyz(obs)], radii=0.005))

    return log


def _log_result(rec, run, ref, reference: Path | None, table_height) -> None:
    from hapticlog.viz.comparison import log_comparison
    from hapticlog.viz.episode_log import log_episode
    from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

    th = float(table_height) if table_height is not None else DEFAULT_TABLE_HEIGHT
    if ref is not None and reference is not None:
        from hapticlog.dataset.reader import HapticDataset

        ref_sponge = HapticDataset.open(reference, "demo").sponges[ref[0]]
        log_comparison(
            rec, run.episode, ref[1], "comparison", sponge=run.sponge, reference_sponge=ref_sponge, table_height=th
        )
    else:
        log_episode(rec, run.episode, run.sponge, prefix="comparison", table_height=th)

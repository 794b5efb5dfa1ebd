"""`hapticlog record explore|demo`: record LeRobot datasets in simulation (or from a robot)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import typer

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from hapticlog.episode import Episode
    from hapticlog.sponges import Sponge

Progress = Callable[[int, int], None]  # (episodes done, total)
EpisodeSink = Callable[[int, "Episode", object], None]  # (index, episode, its sponge): the recorders' on_episode

app = typer.Typer(help="Record exploration or demonstration datasets.", no_args_is_help=True)

RootOpt = Annotated[Path, typer.Option("--root", help="Dataset directory (LeRobot v3.0).")]
RerunOpt = Annotated[bool, typer.Option("--rerun", help="Stream the recording live to a spawned Rerun viewer.")]
RrdOpt = Annotated[
    Path | None, typer.Option("--rrd", help="Also save the Rerun recording to this .rrd file.", dir_okay=False)
]


@contextlib.contextmanager
def progress_bar(description: str, total: int) -> Iterator[Progress]:
    """A rich progress bar with episodes/s and ETA; yields update(done, total).

    The bar appears at the first update, i.e. once set-up (imports, dataset creation, worker
    start-up) is over, so its rate and ETA describe recording alone.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    )
    task = None

    def update(completed: int, total_: int) -> None:
        nonlocal task
        if task is None:
            progress.start()
            task = progress.add_task(description, total=total_, completed=completed - 1, rate="")
        progress.update(task, completed=completed, total=total_)
        speed = progress.tasks[0].speed
        progress.update(task, rate=f"{speed:.1f} ep/s" if speed else "")

    try:
        yield update
    finally:
        progress.stop()


@contextlib.contextmanager
def rerun_sink(application: str, live: bool, rrd: Path | None) -> Iterator[EpisodeSink | None]:
    """Yield a function logging (index, episode, sponge) to Rerun, or None if neither flag is set."""
    if not live and rrd is None:
        yield None
        return
    from hapticlog.viz.episode_log import log_episode
    from hapticlog.viz.stream import finish, make_recording

    rec = make_recording(application, rrd_path=rrd, spawn=live)

    def log(index: int, episode: Episode, sponge: object) -> None:
        # the recorders pass the episode's Sponge (they type it as object)
        log_episode(rec, episode, cast("Sponge", sponge), prefix=f"episodes/{index:04d}")

    try:
        yield log
    finally:
        finish(rec)


@app.command("explore")
def explore(
    root: RootOpt,
    episodes: Annotated[
        int,
        typer.Option("--episodes", "-n", min=1, help="Total episodes M the dataset should hold (at most 10_000_000)."),
    ] = 1000,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Sponge sequence seed: episode i depends only on (seed, i).")
    ] = 0,
    workers: Annotated[
        int, typer.Option("--workers", "-w", min=1, help="Simulation processes (at most the CPU count).")
    ] = 1,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an interrupted dataset up to --episodes.")] = False,
    gui: Annotated[bool, typer.Option("--gui", help="Show PyBullet's window (forces one worker).")] = False,
    rerun: RerunOpt = False,
    rrd: RrdOpt = None,
    commit_every: Annotated[
        int,
        typer.Option(
            "--commit-every", min=1, help="Episodes per commit: the most a hard kill (SIGKILL, power loss) can lose."
        ),
    ] = 50,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            envvar="HAPTICLOG_RAY",
            show_envvar=True,
            help="Simulate on this Ray cluster (head host:port, or 'auto' for the one this machine runs); "
            "episodes are committed here in order, the same dataset as a local run (docs/scale.md).",
        ),
    ] = None,
    block: Annotated[
        int | None, typer.Option("--block", min=1, help="With --ray: episodes per Ray task (default 8).")
    ] = None,
) -> None:
    """Record M exploration episodes (press + lateral, 400 frames at 100 Hz) on random sponges."""
    if gui:  # before the dataset exists: without a display PyBullet's window blocks, deaf to SIGTERM
        from hapticlog.robots.sim.scene import check_gui

        check_gui()
    from hapticlog.record.recorder import record_exploration

    with rerun_sink("hapticlog_explore", rerun, rrd) as log, progress_bar("explore", episodes) as update:
        summary = record_exploration(
            root,
            episodes,
            seed,
            workers=workers,
            resume=resume,
            gui=gui,
            commit_every=commit_every,
            on_episode=log,
            progress=update,
            ray=ray or None,  # an empty HAPTICLOG_RAY means local, like an unset one
            block=block,
        )
    typer.echo(summary.line())
    if summary.interrupted:
        raise typer.Exit(130)


@app.command("demo")
def demo(
    root: RootOpt,
    sponges: Annotated[
        str, typer.Option("--sponges", help="'all', grid names (k1-f1,k4-f3) or k=300:mu=1.5[:spin=0.4].")
    ] = "all",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the demonstrator's human-like variability.")] = 0,
    robot: Annotated[str, typer.Option("--robot", help="'sim' or a LeRobot robot config type.")] = "sim",
    robot_option: Annotated[
        list[str], typer.Option("--robot-option", help="key=value field of the robot config (repeatable).")
    ] = [],  # noqa: B006
    demonstrator_option: Annotated[
        list[str],
        typer.Option(
            "--demonstrator-option", help="key=value field of DemonstratorConfig, e.g. radius=0.06 (repeatable)."
        ),
    ] = [],  # noqa: B006
    realtime: Annotated[
        bool, typer.Option("--realtime", help="Pace the simulator at 100 Hz (a real robot always is).")
    ] = False,
    resume: Annotated[
        bool,
        typer.Option("--resume", help="Skip the sponges the dataset already holds and record the rest (after Ctrl-C)."),
    ] = False,
    execute: Annotated[
        bool,
        typer.Option("--execute", help="Real arms with a dry-run switch (franka_fr3): really move and guide them."),
    ] = False,
    rerun: RerunOpt = False,
    rrd: RrdOpt = None,
) -> None:
    """Record, per sponge, an exploration then a 20 s kinaesthetic wiping demonstration (2400 frames)."""
    from hapticlog.record.demos import record_demos
    from hapticlog.robots.factory import make_robot_from_spec
    from hapticlog.robots.options import parse_options
    from hapticlog.sponges import parse_sponges

    chosen = parse_sponges(sponges)
    demonstrator = parse_options(demonstrator_option, "--demonstrator-option")
    arm = make_robot_from_spec(robot, parse_options(robot_option), execute=execute)
    if getattr(getattr(arm, "config", None), "execute", True) is False:
        raise HapticlogError(
            f"robot {robot!r} is in dry run: the exploration moves the arm and the demonstration drives its "
            "guiding mode; pass --execute"
        )
    with rerun_sink("hapticlog_demo", rerun, rrd) as log:
        summary = record_demos(
            root,
            chosen,
            seed,
            robot=arm,
            demonstrator=demonstrator,
            realtime=realtime,
            resume=resume,
            on_episode=log,
            prompt=lambda msg: typer.prompt(msg, default="", show_default=False),
        )
    typer.echo(summary.line())
    if summary.interrupted:
        raise typer.Exit(130)

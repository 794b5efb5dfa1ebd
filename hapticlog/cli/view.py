"""`hapticlog view DIR --episode N [--rrd FILE]`: one episode of a hapticlog dataset in Rerun."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def view(
    root: Annotated[Path, typer.Argument(help="hapticlog dataset directory (exploration, demo or replay).")],
    episode: Annotated[int, typer.Option("--episode", "-e", min=0, help="Episode index, from 0.")] = 0,
    rrd: Annotated[
        Path | None,
        typer.Option("--rrd", help="Write a Rerun .rrd file here instead of spawning a viewer.", dir_okay=False),
    ] = None,
) -> None:
    """Show one episode in Rerun: wrench channels with phases, 3D paths, the sponge.

    For demonstrations also the table and the normal force. Without --rrd a viewer is spawned."""
    from hapticlog.viz.blueprints import default_blueprint
    from hapticlog.viz.episode_log import is_demonstration, log_episode
    from hapticlog.viz.stream import check_rrd_path, check_viewer_can_spawn, finish, make_recording
    from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

    if rrd is None:
        check_viewer_can_spawn()  # one line now, not a gRPC traceback 20 s later
    else:
        check_rrd_path(rrd)  # before the dataset is even read
    from hapticlog.dataset.reader import HapticDataset

    ds = HapticDataset.open(root)
    ep = ds.recorded_episode(episode)  # every frame, transit too; refuses an out-of-range index, naming the valid range
    sponge = ds.sponges[episode]
    recording = ds.meta.get("recording") or {}
    table_height = float(recording.get("table_height", DEFAULT_TABLE_HEIGHT))

    blueprint = default_blueprint("episode", demo=is_demonstration(ep))
    rec = make_recording("hapticlog", rrd_path=rrd, spawn=rrd is None, blueprint=blueprint)
    rec.send_recording_name(f"{Path(root).name} episode {episode} ({ds.kind})")
    log_episode(rec, ep, sponge, prefix="episode", table_height=table_height)
    finish(rec)
    if rrd is not None:
        typer.echo(f"wrote {rrd} ({ds.kind} episode {episode}, {len(ep)} frames)")

"""Logging hapticlog episodes to Rerun, whole columns at a time.

Every per-frame quantity goes out in one `send_columns` call on two timelines, named and valued as
LeRobot's viewer (lerobot-dataset-viz) logs them: `frame_index` (sequence, the frame's index in the
episode) and `timestamp` (the dataset's timestamp, frame / FPS seconds; hapticlog.viz.stream), so a
2400-frame demonstration logs in milliseconds; styling (series names, colours, the table, the paths) is logged
once, statically. Nothing here loops over samples.

Entity layout of `log_episode(rec, ep, sponge, prefix="episode")`:

    episode                      ViewCoordinates (world, z up)               static
    episode/wrench/{fx..tz}      Scalars column + SeriesLines               T rows
    episode/phase                Scalars column (phase index, step line)    T rows
    episode/phase_state          StateChange at each phase start            one row per phase run
    episode/phase_boundaries     Scalars = fz at each boundary (markers)    one row per boundary
    episode/phases               TextDocument: phase runs, frames, seconds  static
    episode/ee_path              LineStrips3D of the measured path          static
    episode/ee                   Points3D column, current measured position T rows
    episode/commanded_path       LineStrips3D of the commanded path         static
    episode/commanded            Points3D column, current commanded pos.    T rows
    episode/sponge               TextDocument + AnyValues                   static (if a sponge)
  demonstrations only (a `wipe` frame present):
    episode/table                Boxes3D, top face at `table_height`        static
    episode/wipe_path            LineStrips3D of the measured wipe run(s)   static
    episode/normal_force         Scalars column of fz                       T rows
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import rerun as rr

from hapticlog.episode import FPS, PHASES, WRENCH_NAMES, Episode
from hapticlog.sponges import Sponge
from hapticlog.viz.stream import indexes_at, time_indexes
from hapticlog.workspace import (
    DEFAULT_TABLE_HEIGHT,
    TABLE_CENTRE_XY,
    TABLE_HALF_EXTENTS,
)

# The table is drawn from hapticlog.workspace. Every logging function takes `table_height`; the
# drawn footprint grows to cover any path that leaves it.
TABLE_THICKNESS = 0.02  # m, only for drawing
TABLE_MARGIN = 0.05  # m of table kept around a path that leaves the footprint

WRENCH_UNITS = {"fx": "N", "fy": "N", "fz": "N", "tx": "N·m", "ty": "N·m", "tz": "N·m"}
WRENCH_COLORS = {
    "fx": (230, 60, 60),
    "fy": (60, 170, 60),
    "fz": (50, 100, 230),
    "tx": (240, 150, 40),
    "ty": (150, 80, 200),
    "tz": (30, 170, 170),
}
MEASURED_COLOR = (40, 120, 230)
COMMANDED_COLOR = (160, 160, 160)
WIPE_COLOR = (90, 190, 90)
TABLE_COLOR = (150, 110, 70, 160)
REFERENCE_DIM = 0.45  # reference curves are the channel colour blended this far towards grey
PATH_RADIUS = 0.0015
POINT_RADIUS = 0.006


def phase_runs(phase: npt.NDArray[np.integer[Any]]) -> list[tuple[int, int, int]]:
    """Contiguous runs of one phase as (phase index, start frame, stop frame), stop exclusive."""
    phase = np.asarray(phase)
    if len(phase) == 0:
        return []
    starts = np.concatenate([[0], np.flatnonzero(np.diff(phase)) + 1])
    stops = np.concatenate([starts[1:], [len(phase)]])
    return [(int(phase[s]), int(s), int(e)) for s, e in zip(starts, stops, strict=True)]


def is_demonstration(episode: Episode) -> bool:
    return bool((episode.phase == PHASES.index("wipe")).any())


def blend_color(color: tuple[int, ...], towards: tuple[int, int, int], amount: float) -> tuple[int, int, int]:
    r, g, b = (round(c * (1 - amount) + t * amount) for c, t in zip(color[:3], towards, strict=True))
    return r, g, b


def log_series(
    rec: rr.RecordingStream,
    path: str,
    values: npt.ArrayLike,
    indexes: list[rr.TimeColumn],
    *,
    name: str,
    color: tuple[int, ...],
    width: float = 1.5,
    step: bool = False,
) -> None:
    style = rr.SeriesLines(
        names=name,
        colors=[color],
        widths=width,
        interpolation_mode="StepAfter" if step else None,
    )
    rec.log(path, style, static=True)
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))


def log_moving_point(
    rec: rr.RecordingStream,
    path: str,
    positions: npt.NDArray[np.floating[Any]],
    indexes: list[rr.TimeColumn],
    color: tuple[int, ...],
) -> None:
    rec.log(path, rr.Points3D.from_fields(radii=POINT_RADIUS, colors=[color]), static=True)
    rec.send_columns(path, indexes=indexes, columns=rr.Points3D.columns(positions=positions))


def log_strip(
    rec: rr.RecordingStream, path: str, strips: list[npt.NDArray[np.floating[Any]]], color: tuple[int, ...], label: str
) -> None:
    rec.log(
        path,
        rr.LineStrips3D(strips, radii=PATH_RADIUS, colors=[color] * len(strips), labels=[label] * len(strips)),
        static=True,
    )


def table_box(xy: npt.NDArray[np.floating[Any]]) -> tuple[npt.NDArray[np.floating[Any]], npt.NDArray[np.floating[Any]]]:
    """(centre xy, half extents xy) of the drawn table: the simulated footprint, grown to keep
    TABLE_MARGIN around every point of `xy` (N, 2)."""
    centre, half = np.array(TABLE_CENTRE_XY), np.array(TABLE_HALF_EXTENTS)
    lo = np.minimum(centre - half, xy.min(axis=0) - TABLE_MARGIN)
    hi = np.maximum(centre + half, xy.max(axis=0) + TABLE_MARGIN)
    return (lo + hi) / 2, (hi - lo) / 2


def log_table(rec: rr.RecordingStream, path: str, xy: npt.NDArray[np.floating[Any]], table_height: float) -> None:
    center, half = table_box(xy)
    rec.log(
        path,
        rr.Boxes3D(
            centers=[[center[0], center[1], table_height - TABLE_THICKNESS / 2]],
            half_sizes=[[half[0], half[1], TABLE_THICKNESS / 2]],
            colors=[TABLE_COLOR],
            fill_mode="Solid",
            labels=[f"table (top at z = {table_height:g} m)"],
        ),
        static=True,
    )


def sponge_markdown(sponge: Sponge) -> str:
    title = f"Sponge `{sponge.name}`" if sponge.name else "Sponge"
    return (
        f"### {title}\n\n"
        "| property | value |\n|---|---|\n"
        f"| contact stiffness | {sponge.stiffness:g} N/m |\n"
        f"| lateral friction | {sponge.lateral_friction:g} |\n"
        f"| spinning friction | {sponge.spinning_friction:g} |\n"
    )


def log_sponge(rec: rr.RecordingStream, path: str, sponge: Sponge) -> None:
    rec.log(path, rr.TextDocument(sponge_markdown(sponge), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(
        path,
        rr.AnyValues(
            stiffness=float(sponge.stiffness),
            lateral_friction=float(sponge.lateral_friction),
            spinning_friction=float(sponge.spinning_friction),
            name=sponge.name if sponge.name is not None else "",
        ),
        static=True,
    )


def phases_markdown(episode: Episode, start_frame: int = 0) -> str:
    lines = [
        "### Phases\n",
        "| phase | frames | seconds |",
        "|---|---|---|",
    ]
    for p, s, e in phase_runs(episode.phase):
        s, e = s + start_frame, e + start_frame
        lines.append(f"| {PHASES[p]} | {s}–{e - 1} | {s / FPS:.2f}–{e / FPS:.2f} |")
    return "\n".join(lines) + "\n"


def _log_phases(rec: rr.RecordingStream, prefix: str, episode: Episode, start_frame: int) -> None:
    n = len(episode)
    log_series(
        rec,
        f"{prefix}/phase",
        episode.phase,
        time_indexes(n, start_frame),
        name="phase (" + ", ".join(f"{i} {p}" for i, p in enumerate(PHASES)) + ")",
        color=(120, 120, 120),
        step=True,
    )
    runs = phase_runs(episode.phase)
    starts = np.array([s for _, s, _ in runs], dtype=np.int64)
    rec.send_columns(
        f"{prefix}/phase_state",
        indexes=indexes_at(starts + start_frame),
        columns=rr.StateChange.columns(state=[PHASES[p] for p, _, _ in runs]),
    )
    if len(starts) > 1:
        # Markers on the force curve where a new phase begins, so boundaries show on the plots.
        boundaries = starts[1:]
        path = f"{prefix}/phase_boundaries"
        rec.log(
            path,
            rr.SeriesPoints(names="phase boundary", markers="Diamond", marker_sizes=6.0, colors=[(0, 0, 0)]),
            static=True,
        )
        rec.send_columns(
            path,
            indexes=indexes_at(boundaries + start_frame),
            columns=rr.Scalars.columns(scalars=episode.force[boundaries, WRENCH_NAMES.index("fz")].astype(np.float64)),
        )
    rec.log(
        f"{prefix}/phases",
        rr.TextDocument(phases_markdown(episode, start_frame), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


def _wipe_strips(episode: Episode) -> list[npt.NDArray[np.floating[Any]]]:
    wipe = PHASES.index("wipe")
    return [episode.state[s:e] for p, s, e in phase_runs(episode.phase) if p == wipe]


def log_episode(
    rec: rr.RecordingStream,
    episode: Episode,
    sponge: Sponge | None = None,
    prefix: str = "episode",
    *,
    table_height: float = DEFAULT_TABLE_HEIGHT,
    start_frame: int = 0,
) -> None:
    """Log one episode under `prefix` (layout in the module docstring).

    `start_frame` shifts both timelines, e.g. to lay several episodes end to end.
    """
    prefix = prefix.strip("/")
    n = len(episode)
    indexes = time_indexes(n, start_frame)
    rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    for i, ch in enumerate(WRENCH_NAMES):
        log_series(
            rec,
            f"{prefix}/wrench/{ch}",
            episode.force[:, i],
            indexes,
            name=f"{ch} [{WRENCH_UNITS[ch]}]",
            color=WRENCH_COLORS[ch],
        )
    _log_phases(rec, prefix, episode, start_frame)

    log_strip(rec, f"{prefix}/ee_path", [episode.state], MEASURED_COLOR, "measured")
    log_moving_point(rec, f"{prefix}/ee", episode.state, indexes, MEASURED_COLOR)
    log_strip(rec, f"{prefix}/commanded_path", [episode.action], COMMANDED_COLOR, "commanded")
    log_moving_point(rec, f"{prefix}/commanded", episode.action, indexes, COMMANDED_COLOR)

    if sponge is not None:
        log_sponge(rec, f"{prefix}/sponge", sponge)

    if is_demonstration(episode):
        log_table(rec, f"{prefix}/table", np.concatenate([episode.state, episode.action])[:, :2], table_height)
        log_strip(rec, f"{prefix}/wipe_path", _wipe_strips(episode), WIPE_COLOR, "wipe")
        log_series(
            rec,
            f"{prefix}/normal_force",
            episode.force[:, WRENCH_NAMES.index("fz")],
            indexes,
            name="normal force fz [N]",
            color=WRENCH_COLORS["fz"],
            width=2.0,
        )

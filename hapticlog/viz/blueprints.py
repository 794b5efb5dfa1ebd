"""Rerun blueprints (the viewer's panel layout) for an episode and for a comparison.

Both open on the `timestamp` timeline (LeRobot's viewer's, hapticlog.viz.stream), which plays in
real time; fps = FPS is the rate the viewer plays a sequence timeline at (`frame_index`, if chosen)."""

from __future__ import annotations

import rerun.blueprint as rrb

from hapticlog.episode import FPS, WRENCH_NAMES
from hapticlog.viz.episode_log import WRENCH_UNITS
from hapticlog.viz.stream import TIMESTAMP_TIMELINE


def time_panel() -> rrb.TimePanel:
    return rrb.TimePanel(timeline=TIMESTAMP_TIMELINE, fps=FPS)


def default_blueprint(prefix: str = "episode", *, demo: bool = True) -> rrb.Blueprint:
    """Force / torque / (normal force) / phase plots on the left, 3D scene and notes on the right."""
    p = "/" + prefix.strip("/")
    plots = [
        rrb.TimeSeriesView(
            name="force [N]",
            origin=f"{p}/wrench",
            contents=["$origin/fx", "$origin/fy", "$origin/fz", f"{p}/phase_boundaries"],
        ),
        rrb.TimeSeriesView(
            name="torque [N·m]", origin=f"{p}/wrench", contents=["$origin/tx", "$origin/ty", "$origin/tz"]
        ),
    ]
    if demo:
        plots.append(
            rrb.TimeSeriesView(
                name="normal force fz [N]", origin=p, contents=["$origin/normal_force", "$origin/phase_boundaries"]
            )
        )
    plots.append(rrb.TimeSeriesView(name="phase", origin=f"{p}/phase"))
    shares = [3] * (len(plots) - 1) + [1]
    scene = [f"{p}/ee_path", f"{p}/ee", f"{p}/commanded_path", f"{p}/commanded"]
    if demo:
        scene += [f"{p}/table", f"{p}/wipe_path"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*plots, row_shares=shares),
            rrb.Vertical(
                rrb.Spatial3DView(name="end effector", origin=p, contents=scene),
                rrb.Tabs(
                    rrb.TextDocumentView(name="sponge", origin=f"{p}/sponge"),
                    rrb.TextDocumentView(name="phases", origin=f"{p}/phases"),
                ),
                row_shares=[3, 1],
            ),
            column_shares=[3, 2],
        ),
        time_panel(),
        collapse_panels=False,
    )


def comparison_blueprint(prefix: str = "comparison") -> rrb.Blueprint:
    """Generated over reference: fz, the other wrench channels, phases, and the 3D paths."""
    p = "/" + prefix.strip("/")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TimeSeriesView(name="normal force fz [N]", origin=f"{p}/normal_force"),
                rrb.Tabs(
                    *[
                        rrb.TimeSeriesView(name=f"{ch} [{WRENCH_UNITS[ch]}]", origin=f"{p}/wrench/{ch}")
                        for ch in WRENCH_NAMES
                    ]
                ),
                rrb.TimeSeriesView(name="phase", origin=f"{p}/phase"),
                row_shares=[3, 3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="paths",
                    origin=p,
                    contents=[f"{p}/ee_path/**", f"{p}/ee/**", f"{p}/commanded_path/**", f"{p}/table"],
                ),
                rrb.TextDocumentView(name="summary", origin=f"{p}/summary"),
                row_shares=[3, 1],
            ),
            column_shares=[3, 2],
        ),
        time_panel(),
    )

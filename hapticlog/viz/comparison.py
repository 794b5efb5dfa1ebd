"""A generated motion drawn over its reference demonstration, with the comparison metrics.

`log_comparison` draws a generated motion over a reference demonstration with the same shapes,
one child per role: `comparison/wrench/fz/reference`, `comparison/wrench/fz/generated`, ...
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import rerun as rr

from hapticlog.episode import WRENCH_NAMES, Episode
from hapticlog.replay.metrics import episode_metrics
from hapticlog.sponges import Sponge
from hapticlog.viz.episode_log import (
    REFERENCE_DIM,
    WRENCH_COLORS,
    WRENCH_UNITS,
    blend_color,
    log_moving_point,
    log_series,
    log_sponge,
    log_strip,
    log_table,
)
from hapticlog.viz.stream import time_indexes
from hapticlog.workspace import (
    DEFAULT_TABLE_HEIGHT,
)


def comparison_metrics(generated: Episode, reference: Episode) -> dict[str, float]:
    """RMS differences over the frames both episodes have (aligned from frame 0), as shown in the
    comparison view's summary (hapticlog.replay.metrics.episode_metrics)."""
    m = episode_metrics(generated, reference)
    return {
        "frames_compared": float(m["frames_compared"]),
        "fz_rmse": m["normal_force_rmse_n"],
        "path_rmse": m["motion_rmse_m"],
    }


def log_comparison(
    rec: rr.RecordingStream,
    generated: Episode,
    reference: Episode,
    prefix: str = "comparison",
    *,
    sponge: Sponge | None = None,
    reference_sponge: Sponge | None = None,
    table_height: float = DEFAULT_TABLE_HEIGHT,
) -> dict[str, float]:
    """Draw a generated motion over a reference demonstration, on shared plots and one 3D scene.

    Each plotted quantity gets one child per role, so a time series view on the parent shows both
    curves: `{prefix}/wrench/{ch}/{reference,generated}`, `{prefix}/normal_force/{role}`,
    `{prefix}/phase/{role}`; in 3D `{prefix}/ee_path/{role}` (static), `{prefix}/ee/{role}`
    (per frame), `{prefix}/commanded_path/{role}`, plus `{prefix}/table` and
    `{prefix}/summary` (the RMS differences, also returned). Episodes may differ in length;
    both start at frame 0.
    """
    prefix = prefix.strip("/")
    rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    fz = WRENCH_NAMES.index("fz")
    for role, ep, sp in (("reference", reference, reference_sponge), ("generated", generated, sponge)):
        indexes = time_indexes(len(ep))
        dim = role == "reference"
        for i, ch in enumerate(WRENCH_NAMES):
            color = blend_color(WRENCH_COLORS[ch], (128, 128, 128), REFERENCE_DIM) if dim else WRENCH_COLORS[ch]
            log_series(
                rec,
                f"{prefix}/wrench/{ch}/{role}",
                ep.force[:, i],
                indexes,
                name=f"{ch} {role} [{WRENCH_UNITS[ch]}]",
                color=color,
                width=1.0 if dim else 1.5,
            )
        nf_color = blend_color(WRENCH_COLORS["fz"], (128, 128, 128), REFERENCE_DIM) if dim else (230, 90, 30)
        log_series(
            rec,
            f"{prefix}/normal_force/{role}",
            ep.force[:, fz],
            indexes,
            name=f"normal force fz {role} [N]",
            color=nf_color,
            width=1.5 if dim else 2.0,
        )
        log_series(
            rec,
            f"{prefix}/phase/{role}",
            ep.phase,
            indexes,
            name=f"phase {role}",
            color=(170, 170, 170) if dim else (60, 60, 60),
            step=True,
        )
        path_color = (150, 150, 150) if dim else (230, 90, 30)
        log_strip(rec, f"{prefix}/ee_path/{role}", [ep.state], path_color, role)
        log_moving_point(rec, f"{prefix}/ee/{role}", ep.state, indexes, path_color)
        log_strip(
            rec,
            f"{prefix}/commanded_path/{role}",
            [ep.action],
            blend_color(path_color, (255, 255, 255), 0.5),
            f"{role} commanded",
        )
        if sp is not None:
            log_sponge(rec, f"{prefix}/sponge/{role}", sp)

    both = np.concatenate([reference.state, generated.state])[:, :2]
    log_table(rec, f"{prefix}/table", both, table_height)
    metrics = comparison_metrics(generated, reference)
    rec.log(
        f"{prefix}/summary",
        rr.TextDocument(
            "### Generated vs reference\n\n"
            f"- frames: generated {len(generated)}, reference {len(reference)}, "
            f"compared {int(metrics['frames_compared'])}\n"
            f"- fz RMS difference: {metrics['fz_rmse']:.3f} N\n"
            f"- end-effector path RMS distance: {metrics['path_rmse'] * 1000:.1f} mm\n",
            media_type=rr.MediaType.MARKDOWN,
        ),
        static=True,
    )
    rec.log(f"{prefix}/summary", rr.AnyValues(drop_untyped_nones=True, **metrics), static=True)
    return metrics


def write_force_profiles(
    rrd_path: str | Path, profiles: dict[str, npt.NDArray[np.floating[Any]]], colors: dict[str, tuple[int, int, int]]
) -> None:
    """One .rrd of normal-force profiles, `profiles["split/model/sponge"]` each an (n,) fz series at
    100 Hz, drawn as `profiles/<split>/<sponge>/<model>` (the study's replicate-0 profiles)."""
    from hapticlog.viz.stream import finish, make_recording

    rec = make_recording("hapticlog_demo", rrd_path=rrd_path)
    for key, fz in sorted(profiles.items()):
        split, model, sponge = key.split("/")
        color = colors.get(model, (150, 150, 150))
        log_series(rec, f"profiles/{split}/{sponge}/{model}", fz, time_indexes(len(fz)), name=model, color=color)
    finish(rec)

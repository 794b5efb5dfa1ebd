"""Rerun recording streams for hapticlog: a stream to a viewer or an .rrd file (`make_recording`,
checked first: `check_rrd_path`, `check_viewer_can_spawn`), flushed by `finish`, and the
`frame_index` and `timestamp` timelines every logged column uses (LeRobot's viewer's, below)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from hapticlog.dataset.files import refuse_inside_dataset
from hapticlog.episode import FPS
from hapticlog.errors import HapticlogError
from hapticlog.robots.display import require_display

# The timelines of LeRobot's own viewer (lerobot-dataset-viz, lerobot/scripts/lerobot_dataset_viz.py:
# `rr.set_time("frame_index", sequence=...)`, `rr.set_time("timestamp", timestamp=...)`), with the
# values it gives the same frame of the same episode, so a hapticlog recording and LeRobot's of one
# episode line up frame for frame. hapticlog's former timelines added nothing but a second,
# unaligned set, so neither is logged: `frame` had frame_index's numbers, and `time` (a duration)
# the same instants as timestamp, only shown as elapsed seconds where a timestamp shows a 1970 date,
# which the viewer's settings also show in seconds (Timestamp format: Seconds since Unix epoch).
FRAME_INDEX_TIMELINE = "frame_index"  # sequence: the frame's index in its episode
TIMESTAMP_TIMELINE = "timestamp"  # timestamp kind, seconds since the epoch = the frame's dataset timestamp


def make_recording(
    application_id: str,
    rrd_path: str | Path | None = None,
    spawn: bool = False,
    *,
    blueprint: rrb.BlueprintLike | None = None,
    recording_id: str | None = None,
    spawn_port: int = 9876,
) -> rr.RecordingStream:
    """A recording stream that writes `rrd_path`, streams to a freshly spawned viewer, or both.

    Call `finish(rec)` (or `rec.disconnect()`) when done so the .rrd gets its footer and the data
    is flushed. With neither a path nor `spawn`, there would be nowhere for the data to go, so
    that is refused.
    """
    if rrd_path is None and not spawn:
        raise ValueError("make_recording needs an rrd_path, spawn=True, or both")
    if rrd_path is not None:
        check_rrd_path(rrd_path)
    if spawn:
        check_viewer_can_spawn()
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if spawn:
        rr.spawn(port=spawn_port, connect=False, recording=rec, executable_path=_viewer_executable())
    try:
        if rrd_path is not None and spawn:
            rec.set_sinks(
                rr.FileSink(str(rrd_path)),
                rr.GrpcSink(f"rerun+http://127.0.0.1:{spawn_port}/proxy"),
                default_blueprint=blueprint,
            )
        elif rrd_path is not None:
            rec.save(rrd_path, default_blueprint=blueprint)
    except RuntimeError as err:  # the SDK's file sink: "Failed to write: No space left on device (os error 28)"
        raise HapticlogError(f"cannot write the Rerun recording {rrd_path}: {_os_words(err)}") from None
    if rrd_path is None:
        rec.connect_grpc(f"rerun+http://127.0.0.1:{spawn_port}/proxy", default_blueprint=blueprint)
    return rec


# The first four bytes of every .rrd file: rerun's re_log_encoding `RRD_FOURCC` (RRF2) and its
# `OLD_RRD_FOURCC` (RRF0, RRF1). An existing file starting otherwise is not ours to overwrite.
RRD_FOURCCS = (b"RRF2", b"RRF1", b"RRF0")


def _os_words(err: BaseException) -> str:
    """The system's words for the OS error inside a Rerun SDK message (`... (os error 28)`), or the message."""
    import os
    import re

    found = re.search(r"os error (\d+)", str(err))
    return os.strerror(int(found.group(1))) if found else " ".join(str(err).split())


def check_rrd_path(path: str | Path) -> None:
    """Refuse, before any work is done, an .rrd path that cannot or must not be written: its
    directory is missing, it lies inside a dataset folder (one with meta/info.json), or it is an
    existing directory or non-empty file that is not a Rerun recording."""
    target = Path(path).resolve()  # a symlink is judged by what it points at
    parent = target.parent
    if not parent.exists():
        raise HapticlogError(f"cannot write {path}: the directory {Path(path).parent} does not exist")
    refuse_inside_dataset(path, "the Rerun recording")
    if target.is_dir():
        raise HapticlogError(f"cannot write the Rerun recording {path}: it is a directory")
    if target.exists() and target.stat().st_size > 0:
        with open(target, "rb") as f:
            head = f.read(4)
        if head not in RRD_FOURCCS:
            raise HapticlogError(f"refusing to overwrite {path}: it exists and is not a Rerun recording (.rrd)")


def check_viewer_can_spawn() -> None:
    """Refuse `--rerun` / a spawned viewer without a display, at once: the viewer would exit and the
    SDK wait ~20 s for it before a gRPC traceback."""
    require_display(
        "spawning the Rerun viewer",
        "write the recording with --rrd FILE and open it where there is a screen (rerun FILE)",
    )


def _viewer_executable() -> str | None:
    """The `rerun` viewer next to this interpreter when PATH has none (`.venv/bin/hapticlog` run
    without activating the venv); None lets rerun search PATH itself."""
    if shutil.which("rerun"):
        return None
    candidate = Path(sys.executable).parent / "rerun"
    return str(candidate) if candidate.exists() else None


def finish(rec: rr.RecordingStream) -> None:
    """Flush everything and close the sinks (writes the .rrd footer)."""
    rec.flush()
    rec.disconnect()


def timestamp_ns(frames: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """The `timestamp` of frames, in ns, as LeRobot's viewer logs it: the dataset's timestamp column
    (float32 frame / FPS: hapticlog.dataset.writer, as LeRobot's own writer) given to rerun as float
    seconds, which rerun turns into round(1e9 s) ns (rerun.time.to_nanos_since_epoch). So frame k
    is at k / FPS s to float32's rounding (under 1 us for the first 32 s), not exactly at k * 10 ms:
    exact values would miss LeRobot's by up to that on most frames, and a time cursor on LeRobot's
    frame k would then show hapticlog's frame k - 1 wherever float32 rounded k / FPS down."""
    seconds = (np.asarray(frames, dtype=np.int64) / FPS).astype(np.float32).astype(np.float64)
    return np.round(1e9 * seconds).astype(np.int64)


def time_indexes(n: int, start_frame: int = 0) -> list[rr.TimeColumn]:
    """The `frame_index` and `timestamp` index columns for `n` consecutive frames from `start_frame`."""
    frames = np.arange(start_frame, start_frame + n, dtype=np.int64)
    return indexes_at(frames)


def indexes_at(frames: npt.ArrayLike) -> list[rr.TimeColumn]:
    frames = np.asarray(frames, dtype=np.int64)
    return [
        rr.TimeColumn(FRAME_INDEX_TIMELINE, sequence=frames),
        rr.TimeColumn(TIMESTAMP_TIMELINE, timestamp=timestamp_ns(frames).astype("datetime64[ns]")),
    ]


def set_frame(rec: rr.RecordingStream, frame: int) -> None:
    """Put the following `rec.log` calls at one frame, on the same timelines and values as the columns."""
    rec.set_time(FRAME_INDEX_TIMELINE, sequence=int(frame))
    rec.set_time(TIMESTAMP_TIMELINE, timestamp=np.datetime64(int(timestamp_ns([frame])[0]), "ns"))

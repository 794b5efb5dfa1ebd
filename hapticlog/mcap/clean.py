"""Cleaning one topic's records into a `Stream`: stamps (or log times), sorted, repeats dropped and\nconflicting duplicates refused, frame_ids, clock steps back and implausible values refused; gaps checked.\n\n* Topics: a `geometry_msgs/msg/WrenchStamped` wrench topic, a `geometry_msgs/msg/PoseStamped`
  measured end-effector pose topic, optionally a `PoseStamped` commanded pose topic and the
  `std_msgs/msg/String` phase topic that `episode_to_bag` writes. CDR messages with `ros2msg`
  schemas, as `ros2 bag record` writes them. The pose's orientation only turns a sensor-frame
  wrench into world axes (hapticlog.mcap.frames); the datasets hold xyz.
* Time base: `header.stamp`. A stamp of 0 is a time like any other where a clock starting at 0
  puts it (simulation time: `use_sim_time`, a simulator's /clock from 0): the topic's messages
  stamped 0 all come, in the order recorded, before its first nonzero stamp, and that stamp is
  within MAX_GAP_LIMIT_S (4 s, the longest --max-gap) of 0. Any other zero stamp is an unstamped
  message and the topic is refused (no consistent time base). If every stamp of a topic is zero,
  the topic is unstamped and falls back to the bag's log time (a note says so).
  Messages are sorted by stamp (stable sort; a note counts those that were out of order); a
  message repeating an earlier one (same stamp, same values) is dropped, two with the same stamp
  and different values are refused.
* Names: each topic's frame_id must be a valid ROS 2 frame id (hapticlog.mcap.names); pose
  orientations must be unit quaternions.

Every bad input raises `HapticlogError` with one sentence naming the problem (docs/mcap.md).\n"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError
from hapticlog.mcap.decode import FlatMessage, stamp_ns
from hapticlog.mcap.messages import MAX_GAP_LIMIT_S, MAX_STEP_BACK_NS, QUATERNION_TOLERANCE
from hapticlog.mcap.names import check_frame_id
from hapticlog.plausibility import Limit, first_over, refusal

# -- reading ------------------------------------------------------------------------------------


@dataclasses.dataclass
class Stream:
    """One topic's messages, sorted by time: `t_ns` (N,) int64 nanoseconds, `values` (N, k)."""

    topic: str
    frame_id: str
    t_ns: npt.NDArray[np.int64]
    values: npt.NDArray[np.float64]
    time_source: str  # "header.stamp" or "log_time"


@dataclasses.dataclass
class RawStreams:
    """What `read_bag` found: the wrench (fx..tz), pose (x, y, z) and optional command streams,
    the phase marks [(t_ns, phase name)], every topic with its schema, and notes for the user."""

    wrench: Stream
    pose: Stream
    command: Stream | None
    phase_marks: list[tuple[int, str]]
    topics: dict[str, str]
    notes: list[str]
    recovered: bool = False
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)  # MCAP metadata records
    orientation: Stream | None = None  # the pose topic's orientation quaternions (x, y, z, w)
    tf_static: list[tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]]] = dataclasses.field(
        default_factory=list
    )  # parent, child, xyz, quat


def refuse_above(stream: Stream, limit: Limit) -> None:
    """Refuse a stream with any |value| above `limit` (hapticlog.plausibility), naming the first such message."""
    first = first_over(stream.values, limit)
    if first is not None:
        where = f"the first over the limit at {stream.time_source} {int(stream.t_ns[first])} ns"
        raise HapticlogError(f"topic {stream.topic} has {refusal(limit, stream.values, where)}")


def refuse_unstamped(topic: str, stamps: npt.NDArray[np.int64]) -> None:
    """Refuse a topic (not all of whose stamps are zero) with zero stamps that are not the start
    of a clock at 0 (module doc): a zero after a nonzero stamp, in the order recorded, or zeros
    followed by a first nonzero stamp more than MAX_GAP_LIMIT_S later (a driver publishing before
    it had a clock, then stamping in another time base)."""
    zero = stamps == 0
    if not zero.any():
        return
    first = int(np.argmax(~zero))  # the first message with a nonzero stamp
    start = int(stamps[first])
    late = int(zero[first:].sum())
    if late == 0 and 0 < start <= round(MAX_GAP_LIMIT_S * 1e9):
        return  # a clock starting at 0: simulation time
    why = (
        f"{late} of them after its first nonzero stamp"
        if late
        else f"the first nonzero stamp is {start / 1e9:.3f} s, not a clock continuing from 0"
    )
    raise HapticlogError(
        f"{int(zero.sum())} of {len(stamps)} messages on {topic} have a zero header.stamp, so the topic "
        f"has no consistent time base ({why}; a stamp of 0 counts as a time only as the start of a clock "
        f"at 0, before the topic's first nonzero stamp, at most {MAX_GAP_LIMIT_S:g} s)"
    )


def make_stream(
    topic: str,
    rows: list[tuple[int, Any]],
    values_of: Callable[[Any], Sequence[float]],
    width: int,
    notes: list[str],
    damaged: bool = False,
) -> Stream:
    if not rows:
        raise HapticlogError(f"topic {topic} has no messages{' before the damage' if damaged else ''}")
    stamps = np.array([stamp_ns(m) for _, m in rows], dtype=np.int64)
    log_times = np.array([lt for lt, _ in rows], dtype=np.int64)
    zero = stamps == 0
    if zero.all():
        t = log_times
        source = "log_time"
        notes.append(f"every header.stamp on {topic} is zero; used the bag's log time for that topic instead")
    else:
        refuse_unstamped(topic, stamps)
        t = stamps
        source = "header.stamp"
    frames = sorted({m.frame_id if isinstance(m, FlatMessage) else m.header.frame_id for _, m in rows})
    if len(frames) > 1:
        raise HapticlogError(f"topic {topic} changes frame_id within the bag ({', '.join(map(repr, frames))})")
    check_frame_id(frames[0], f"the header.frame_id of topic {topic}")
    values: npt.NDArray[np.float64] = np.array([values_of(m) for _, m in rows], dtype=np.float64).reshape(
        len(rows), width
    )
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise HapticlogError(
            f"topic {topic} has {int(bad.sum())} messages with NaN or inf values (the first at "
            f"{source} {int(t[np.argmax(bad)])} ns)"
        )
    # Recorders write in arrival order, which can differ from stamp order (several publishers,
    # a driver stamping in hardware): sort by the time base, stably. A message stamped more than
    # a frame before one that arrived earlier is not a late arrival but a clock that stepped back
    # (NTP/PTP correction, a restarted driver): sorting would interleave two stretches of time.
    lag = np.maximum.accumulate(t) - t
    worst = int(np.argmax(lag))
    if lag[worst] > MAX_STEP_BACK_NS:
        raise HapticlogError(
            f"topic {topic} steps back in time by {lag[worst] / 1e9:.3f} s at {source} {int(t[worst])} ns "
            f"({(int(t[worst]) - int(t[0])) / 1e9:.3f} s after its first message): the clock was reset or "
            f"stepped; hapticlog refuses steps back of more than {MAX_STEP_BACK_NS / 1e6:g} ms rather than "
            "merging two stretches of time"
        )
    backwards = int((np.diff(t) < 0).sum())
    if backwards:
        order = np.argsort(t, kind="stable")
        t, values = t[order], values[order]
        notes.append(f"{backwards} messages on {topic} were out of {source} order and were sorted")
    uniq, first, inverse = np.unique(t, return_index=True, return_inverse=True)
    if len(uniq) < len(t):
        # The same message recorded twice (two recorders, a replayed bag) is one message; two
        # different readings under one stamp are two publishers or a clock too coarse for the
        # rate, and no value of theirs is the one at that instant: refused, not averaged.
        conflict = np.flatnonzero((values != values[first][inverse]).any(axis=1))
        if len(conflict):
            j = int(conflict[0])
            earlier = values[first[inverse[j]]]
            raise HapticlogError(
                f"topic {topic} has two messages at {source} {int(t[j])} ns with different values "
                f"({_shown(earlier)} and {_shown(values[j])}); hapticlog refuses to average them (two publishers "
                "on one topic, or a clock too coarse for the rate?)"
            )
        notes.append(
            f"{len(t) - len(uniq)} messages on {topic} repeated an earlier one (same {source}, same values) and were dropped"
        )
        t, values = uniq, values[first]
    return Stream(topic, frames[0], t, values, source)


def _shown(row: npt.NDArray[np.float64]) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in row) + "]"


def refuse_non_unit_quaternions(orientation: Stream) -> None:
    """Refuse a PoseStamped topic with an orientation whose norm is outside 1 +- QUATERNION_TOLERANCE
    (an all-zero quaternion, an unnormalised one), naming the first such message."""
    norms = np.linalg.norm(orientation.values, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_TOLERANCE)
    if len(bad):
        j = int(bad[0])
        raise HapticlogError(
            f"topic {orientation.topic} has {len(bad)} orientations that are not unit quaternions (the first "
            f"{_shown(orientation.values[j])}, norm {norms[j]:.4g}, at {orientation.time_source} "
            f"{int(orientation.t_ns[j])} ns); hapticlog refuses norms outside 1 +- {QUATERNION_TOLERANCE:g}"
        )


def check_gaps(stream: Stream, t0: int, t1: int, max_gap_ns: int) -> None:
    # the samples that bracket [t0, t1]
    lo = max(int(np.searchsorted(stream.t_ns, t0, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(stream.t_ns, t1, side="left")) + 1, len(stream.t_ns))
    t = stream.t_ns[lo:hi]
    if len(t) < 2:
        return
    d = np.diff(t)
    worst = int(np.argmax(d))
    if d[worst] > max_gap_ns:
        raise HapticlogError(
            f"topic {stream.topic} has no message for {d[worst] / 1e9:.3f} s (from {(t[worst] - t0) / 1e9:.2f} s "
            f"after the start of the overlap), more than the allowed {max_gap_ns / 1e9:g} s"
        )

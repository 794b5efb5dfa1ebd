"""Writing an episode as a ROS 2 bag in MCAP.\n\nWriting (`episode_to_bag`): mcap_ros2's writer, the same schemas, one message per frame per topic
at 100 Hz from a configurable start time, header.stamp == log time == publish time, plus the
phase as a `std_msgs/msg/String` on `/hapticlog/phase` at each change.\n"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hapticlog.episode import (
    FPS,
    PHASES,
    Episode,
)
from hapticlog.errors import HapticlogError
from hapticlog.mcap.messages import (
    FRAME_NS,
    MAX_STAMP_NS,
    POSE_MSGDEF,
    POSE_TYPE,
    STRING_MSGDEF,
    STRING_TYPE,
    WRENCH_MSGDEF,
    WRENCH_TYPE,
)
from hapticlog.mcap.names import check_frame_id, check_topic_name
from hapticlog.mcap.ros_topics import (
    DEFAULT_COMMAND_TOPIC,
    DEFAULT_FRAME_ID,
    DEFAULT_POSE_TOPIC,
    DEFAULT_WRENCH_TOPIC,
    PHASE_TOPIC,
)

if TYPE_CHECKING:
    from mcap.records import Schema
    from mcap_ros2.writer import Writer

# -- writing ------------------------------------------------------------------------------------


def _header(t_ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}, "frame_id": frame_id}


def _pose(t_ns: int, frame_id: str, p: npt.NDArray[np.float64]) -> dict[str, Any]:
    return {
        "header": _header(t_ns, frame_id),
        "pose": {
            "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }


def offered_qos_profiles() -> str:
    """The `offered_qos_profiles` channel metadata the MCAP ros2 profile requires, as rosbag2
    writes it (rosbags' own YAML dump): one publisher with ROS 2's default QoS (reliable,
    volatile, keep last 10, no deadline, lifespan or lease: rosbag2's "infinite" durations)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2.metadata import dump_qos_v8

    infinite = QosTime(9223372036, 854775807)
    qos = Qos(
        QosHistory.KEEP_LAST,
        10,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )
    return dump_qos_v8([qos])


def _register_channels(writer: Writer, schemas: dict[str, Schema]) -> None:
    """Register each topic's channel with its QoS metadata before the first message:
    mcap_ros2's Writer registers channels on first use without metadata and has no argument for
    it, so its channel table (`_channel_ids`, topic -> id) is filled here the way it fills it."""
    qos = offered_qos_profiles()
    for topic, schema in schemas.items():
        writer._channel_ids[topic] = writer._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema.id, metadata={"offered_qos_profiles": qos}
        )


def check_start_ns(start_ns: object, frames: int) -> None:
    """Refuse a start stamp that is not a positive integer or puts the last frame past what a
    ROS 2 stamp can hold (int32 seconds: 2038-01-19)."""
    if isinstance(start_ns, bool) or not isinstance(start_ns, (int, np.integer)):
        raise HapticlogError(f"--start-ns must be a whole number of nanoseconds, got {start_ns!r}")
    if start_ns <= 0:
        raise HapticlogError(f"--start-ns must be a positive number of nanoseconds since the epoch, got {start_ns}")
    last = int(start_ns) + (frames - 1) * FRAME_NS
    if last > MAX_STAMP_NS:
        raise HapticlogError(
            f"--start-ns {start_ns} is out of range: the {frames} frames must be stamped in "
            f"(0, {MAX_STAMP_NS}] ns (a ROS 2 stamp holds int32 seconds), the last would be at {last} ns"
        )


def episode_to_bag(
    episode: Episode,
    path: str | Path,
    wrench_topic: str = DEFAULT_WRENCH_TOPIC,
    pose_topic: str = DEFAULT_POSE_TOPIC,
    frame_id: str = DEFAULT_FRAME_ID,
    *,
    command_topic: str | None = DEFAULT_COMMAND_TOPIC,
    phase_topic: str | None = PHASE_TOPIC,
    start_time_ns: int | None = None,
    metadata: dict[str, Any] | None = None,
    overwrite: bool = False,
    chunk_size: int = 1024 * 1024,
) -> Path:
    """Write `episode` as a ROS 2 MCAP bag: frame i at start + i * 10 ms on every topic.

    The wrench goes to `wrench_topic` (WrenchStamped), the measured position to `pose_topic` and
    the commanded one to `command_topic` (PoseStamped, identity orientation; None skips it), the
    phase to `phase_topic` (std_msgs/String, on the first frame and at each change; None skips
    it). `start_time_ns` defaults to now, rounded down to a whole frame. Chunks are zstd-compressed
    with CRCs, `chunk_size` bytes before compression. The file appears only once complete.
    """
    import time

    from mcap_ros2.writer import Writer

    path = Path(path)
    if path.exists() and not overwrite:
        raise HapticlogError(f"{path} already exists; choose another --out (nothing was written)")
    if not path.parent.exists():
        raise HapticlogError(f"the directory {path.parent} does not exist")
    for topic, flag in ((wrench_topic, "--wrench-topic"), (pose_topic, "--pose-topic")):
        check_topic_name(topic, flag)
    for optional, flag in ((command_topic, "--command-topic"), (phase_topic, "the phase topic")):
        if optional is not None:  # None: not written
            check_topic_name(optional, flag)
    check_frame_id(frame_id, "--frame-id")
    topics = [t for t in (wrench_topic, pose_topic, command_topic, phase_topic) if t]
    if len(set(topics)) != len(topics):
        raise HapticlogError(f"topics must be distinct, got {', '.join(topics)}")
    if start_time_ns is None:
        start_time_ns = time.time_ns() // FRAME_NS * FRAME_NS
    check_start_ns(start_time_ns, len(episode))

    tmp = path.with_name(path.name + ".partial")
    try:
        with open(tmp, "wb") as f, Writer(f, chunk_size=chunk_size) as writer:
            wrench_schema = writer.register_msgdef(WRENCH_TYPE, WRENCH_MSGDEF)
            pose_schema = writer.register_msgdef(POSE_TYPE, POSE_MSGDEF)
            string_schema = writer.register_msgdef(STRING_TYPE, STRING_MSGDEF) if phase_topic else None
            _register_channels(
                writer,
                {
                    t: sch
                    for t, sch in (
                        (phase_topic, string_schema),
                        (wrench_topic, wrench_schema),
                        (pose_topic, pose_schema),
                        (command_topic, pose_schema),
                    )
                    if t and sch is not None  # no string schema without a phase topic
                },
            )
            # every value JSON text (MCAP metadata maps strings to strings): numbers, names, records
            values = {"fps": FPS, "frames": len(episode), "frame_id": frame_id, **(metadata or {})}
            writer.add_metadata("hapticlog", {k: json.dumps(v) for k, v in values.items()})
            force = episode.force.astype(np.float64)
            state = episode.state.astype(np.float64)
            action = episode.action.astype(np.float64)
            last_phase = None
            for i in range(len(episode)):
                t = start_time_ns + i * FRAME_NS
                if phase_topic and episode.phase[i] != last_phase:
                    last_phase = episode.phase[i]
                    writer.write_message(
                        phase_topic, string_schema, {"data": PHASES[last_phase]}, log_time=t, publish_time=t
                    )
                fx, fy, fz, tx, ty, tz = force[i]
                writer.write_message(
                    wrench_topic,
                    wrench_schema,
                    {
                        "header": _header(t, frame_id),
                        "wrench": {"force": {"x": fx, "y": fy, "z": fz}, "torque": {"x": tx, "y": ty, "z": tz}},
                    },
                    log_time=t,
                    publish_time=t,
                    sequence=i,
                )
                writer.write_message(
                    pose_topic, pose_schema, _pose(t, frame_id, state[i]), log_time=t, publish_time=t, sequence=i
                )
                if command_topic:
                    writer.write_message(
                        command_topic,
                        pose_schema,
                        _pose(t, frame_id, action[i]),
                        log_time=t,
                        publish_time=t,
                        sequence=i,
                    )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

"""Reading a bag (`read_bag`): the MCAP records of the wrench, pose, command and phase topics,\nfound by name and type, decoded and cleaned into `RawStreams`; damaged bags recovered on request."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hapticlog.episode import (
    PHASES,
)
from hapticlog.errors import HapticlogError
from hapticlog.mcap.clean import RawStreams, make_stream, refuse_above, refuse_non_unit_quaternions
from hapticlog.mcap.decode import FAST_FLOATS, FlatMessage, fast_decode
from hapticlog.mcap.messages import (
    POSE_TYPE,
    STRING_TYPE,
    TF_TYPE,
    WRENCH_TYPE,
)
from hapticlog.mcap.names import check_topic_name
from hapticlog.mcap.ros_topics import (
    DEFAULT_COMMAND_TOPIC,
    DEFAULT_POSE_TOPIC,
    DEFAULT_WRENCH_TOPIC,
    PHASE_TOPIC,
    TF_STATIC_TOPIC,
)
from hapticlog.plausibility import POSITION_LIMITS, WRENCH_LIMITS

if TYPE_CHECKING:
    from mcap.records import Channel, Message, Schema


def _bag_files(path: Path) -> list[Path]:
    """A .mcap file, or a rosbag2 directory (as `ros2 bag record -s mcap` makes) of .mcap files."""
    if not path.exists():
        raise HapticlogError(f"{path} does not exist")
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise HapticlogError(f"{path} is a directory without any .mcap file (is it a sqlite3 bag?)")
        return files
    return [path]


def _read_records(
    path: Path, recover: bool, notes: list[str], metadata: dict[str, Any]
) -> tuple[dict[int, Schema], dict[int, Channel], list[Message], bool]:
    """Schemas, channels and raw message records of one MCAP file, read linearly with CRC checks.

    The mcap library reads the stream record by record, so the records before a truncation or
    corruption point are readable (chunks are all-or-nothing: a damaged chunk fails its CRC or
    its decompression). With `recover` those are kept (with a note); without, the file is refused.
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    damaged: Exception | None = None
    with open(path, "rb") as f:
        if not f.read(1):
            raise HapticlogError(f"{path} is empty")
        f.seek(0)
        reader = StreamReader(f, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
        except InvalidMagic:
            if not messages and not channels:
                raise HapticlogError(f"{path} is not an MCAP file (bad magic bytes)") from None
            damaged = ValueError("bad magic bytes at the end")
        except (Exception, MemoryError) as err:  # EndOfFile, struct.error, CRC, zstd/lz4 errors...
            damaged = err
    recovered = False
    if damaged is not None:
        what = f"{type(damaged).__name__}: {damaged}".rstrip(": ")
        if not recover:
            raise HapticlogError(
                f"{path} is truncated or corrupt ({what}); "
                + (
                    f"{len(messages)} messages before the damage are readable, pass --recover to import those"
                    if messages
                    else "no message before the damage is readable, so nothing can be recovered"
                )
            )
        notes.append(
            f"{path.name} is truncated or corrupt ({what}); recovered the {len(messages)} messages before the damage"
        )
        recovered = True
    return schemas, channels, messages, recovered


def _type_matches(found: str, expected: str) -> bool:
    # ROS 2 writes "pkg/msg/Type"; accept the ROS 1-style short "pkg/Type" some tools write.
    return found == expected or found == expected.replace("/msg/", "/")


def read_bag(
    path: str | Path,
    wrench_topic: str = DEFAULT_WRENCH_TOPIC,
    pose_topic: str = DEFAULT_POSE_TOPIC,
    *,
    command_topic: str | None = None,
    phase_topic: str | None = PHASE_TOPIC,
    recover: bool = False,
) -> RawStreams:
    """Read the wrench, pose (and optional command and phase) topics of a ROS 2 MCAP bag.

    Values come back sorted by time with the time base of each topic decided (header.stamp, or
    log time when every stamp is zero), and checked: types, frame ids constant per topic, finite
    values, positions in metres. Nothing is resampled here.
    """
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    check_topic_name(wrench_topic, "--wrench-topic")
    check_topic_name(pose_topic, "--pose-topic")
    if command_topic:  # None: the default when the bag has it; "" (NO_COMMAND_TOPIC): none
        check_topic_name(command_topic, "--command-topic")
    if phase_topic is not None:
        check_topic_name(phase_topic, "--phase-topic")
    notes: list[str] = []
    schemas: dict[tuple[int, int], Schema] = {}  # (file, id in it)
    channels: dict[tuple[int, int], tuple[Channel, tuple[int, int] | None]] = {}  # with its schema's key
    messages: list[tuple[tuple[int, int], Message]] = []
    recovered = False
    metadata: dict[str, dict[str, str]] = {}
    for i, file in enumerate(_bag_files(path)):
        s, c, m, r = _read_records(file, recover, notes, metadata)
        # channel and schema ids are per file: renumber them so split bags can be merged
        sid = {k: (i, k) for k in s}
        schemas.update({(i, k): v for k, v in s.items()})
        channels.update({(i, k): (v, sid.get(v.schema_id)) for k, v in c.items()})
        messages.extend(((i, msg.channel_id), msg) for msg in m)
        recovered |= r

    topics: dict[str, str] = {}
    for channel, schema_key in channels.values():
        topics.setdefault(channel.topic, schemas[schema_key].name if schema_key in schemas else "(no schema)")

    def present() -> str:
        listed = ", ".join(f"{t} ({s})" for t, s in sorted(topics.items())) or "none"
        if recovered:
            listed += f" (the file is damaged; only the {len(messages)} messages before the damage were read)"
        return listed

    if (  # None: the default topic when the bag has it; "" (NO_COMMAND_TOPIC): none
        command_topic is None
        and DEFAULT_COMMAND_TOPIC not in (wrench_topic, pose_topic)
        and _type_matches(topics.get(DEFAULT_COMMAND_TOPIC, ""), POSE_TYPE)
    ):
        # the topic `export mcap` writes the commands to: read it rather than guess them
        command_topic = DEFAULT_COMMAND_TOPIC
        notes.append(f"read the commanded positions from {DEFAULT_COMMAND_TOPIC} (the bag has it)")
    wanted = {wrench_topic: WRENCH_TYPE, pose_topic: POSE_TYPE}
    if command_topic:
        wanted[command_topic] = POSE_TYPE
    if len(wanted) < 2 + bool(command_topic):
        raise HapticlogError("the wrench, pose and command topics must be different topics")
    for topic, expected in wanted.items():
        if topic not in topics:
            raise HapticlogError(f"{path} has no topic {topic}; topics present: {present()}")
        if not _type_matches(topics[topic], expected):
            raise HapticlogError(f"topic {topic} carries {topics[topic]}, expected {expected}")
    # The phase topic actually read: None when not asked for, absent, or of another type.
    phase = phase_topic if phase_topic is not None and phase_topic in topics else None
    if phase is not None and not _type_matches(topics[phase], STRING_TYPE):
        notes.append(f"ignored {phase}: it carries {topics[phase]}, not {STRING_TYPE}")
        phase = None
    if phase is not None:
        wanted[phase] = STRING_TYPE
    tf_static = TF_STATIC_TOPIC in topics and _type_matches(topics[TF_STATIC_TOPIC], TF_TYPE)
    if tf_static and TF_STATIC_TOPIC not in wanted:
        wanted[TF_STATIC_TOPIC] = TF_TYPE

    factory = DecoderFactory()
    decoders = {}
    for key, (channel, schema_key) in channels.items():
        if channel.topic not in wanted:
            continue
        schema = schemas.get(schema_key) if schema_key is not None else None
        if schema is None or not _type_matches(schema.name, wanted[channel.topic]):
            raise HapticlogError(
                f"topic {channel.topic} carries {schema.name if schema else 'no schema'} on one of its "
                f"channels, expected {wanted[channel.topic]}"
            )
        if channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
            raise HapticlogError(
                f"topic {channel.topic} uses message encoding {channel.message_encoding!r} with schema "
                f"encoding {schema.encoding!r}; only 'cdr' with 'ros2msg' schemas is supported"
            )
        try:
            decoders[key] = factory.decoder_for("cdr", schema)
        except Exception as err:
            raise HapticlogError(
                f"the {schema.name} schema of topic {channel.topic} cannot be parsed ({err})"
            ) from None

    rows: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted}  # (log time, decoded message)
    for key, msg in messages:
        decoder = decoders.get(key)
        if decoder is None:
            continue
        topic = channels[key][0].topic
        fast = FAST_FLOATS.get(wanted[topic])
        try:
            decoded = fast_decode(msg.data, fast) if fast else None
            rows[topic].append((msg.log_time, decoded if decoded is not None else decoder(msg.data)))
        except Exception as err:
            raise HapticlogError(
                f"a message on {topic} at log time {msg.log_time} ns cannot be decoded as "
                f"{wanted[topic]} ({type(err).__name__}: {err})"
            ) from None

    def wrench_values(m: Any) -> Sequence[float]:  # a FlatMessage or mcap_ros2's dynamic message
        if isinstance(m, FlatMessage):
            return m.floats
        f, t = m.wrench.force, m.wrench.torque
        return [f.x, f.y, f.z, t.x, t.y, t.z]

    def pose_values(m: Any) -> Sequence[float]:
        if isinstance(m, FlatMessage):
            return m.floats[:3]
        p = m.pose.position
        return [p.x, p.y, p.z]

    def orientation_values(m: Any) -> Sequence[float]:
        if isinstance(m, FlatMessage):
            return m.floats[3:7]
        q = m.pose.orientation
        return [q.x, q.y, q.z, q.w]

    wrench = make_stream(wrench_topic, rows[wrench_topic], wrench_values, 6, notes, recovered)
    pose = make_stream(pose_topic, rows[pose_topic], pose_values, 3, notes, recovered)
    # the tool orientation, for a wrench in a sensor frame (hapticlog.mcap.frames); notes said once
    orientation = make_stream(pose_topic, rows[pose_topic], orientation_values, 4, [], recovered)
    refuse_non_unit_quaternions(orientation)
    transforms = [
        (
            str(tf.header.frame_id),
            str(tf.child_frame_id),
            (tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z),
            (tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w),
        )
        for _, m in rows.get(TF_STATIC_TOPIC, [])
        for tf in m.transforms
    ]
    command = None
    if command_topic:
        command = make_stream(command_topic, rows[command_topic], pose_values, 3, notes, recovered)
        refuse_non_unit_quaternions(make_stream(command_topic, rows[command_topic], orientation_values, 4, []))
    for limit in WRENCH_LIMITS:
        refuse_above(wrench, limit)
    for stream in [s for s in (pose, command) if s is not None]:
        for limit in POSITION_LIMITS:
            refuse_above(stream, limit)

    marks: list[tuple[int, str]] = []
    if phase is not None:
        for log_time, m in rows[phase]:
            name = str(m.data).strip()
            if name not in PHASES:
                raise HapticlogError(f"{phase} names an unknown phase {name!r}; phases are {', '.join(PHASES)}")
            marks.append((int(log_time), name))
        marks.sort(key=lambda m: m[0])

    return RawStreams(wrench, pose, command, marks, topics, notes, recovered, metadata, orientation, transforms)

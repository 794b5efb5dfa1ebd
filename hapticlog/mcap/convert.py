"""The whole import of one ROS 2 bag (`convert_bag`, `bag_to_episode`): read_bag, the frame_id
checks, the wrench into world axes, resample, then split_frames, with notes and provenance.

Checks: each topic keeps one frame_id; the wrench and pose frame_ids must be equal unless both are
given explicitly (or the sensor's mount is known, from /tf_static or --sensor-to-tool, and the
wrench is rotated into the pose's axes); |position| <= 10 m (else probably millimetres); no
NaN/inf."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, Episode
from hapticlog.errors import HapticlogError
from hapticlog.mcap.bag_metadata import METADATA_RULE, bag_layout, bag_robot, bag_sponge, kind_layout
from hapticlog.mcap.clean import RawStreams
from hapticlog.mcap.frames import SENSOR_TO_TOOL_FLAG, mount_from_tf_static, parse_sensor_to_tool, wrench_to_world
from hapticlog.mcap.messages import FRAME_NS
from hapticlog.mcap.read import read_bag
from hapticlog.mcap.resample import Resampled, check_max_gap, resample
from hapticlog.mcap.ros_topics import (
    DEFAULT_CONTACT_THRESHOLD_N,
    DEFAULT_MAX_GAP_S,
    DEFAULT_POSE_TOPIC,
    DEFAULT_WRENCH_TOPIC,
    PHASE_TOPIC,
    TF_STATIC_TOPIC,
)
from hapticlog.mcap.split import split_frames
from hapticlog.sponges import Sponge


@dataclasses.dataclass
class BagImport:
    episode: Episode
    kind: str  # "exploration" or "demo"
    notes: list[str]
    meta: dict[str, Any]  # where the frames came from (file, topics, frames, grid start, split)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)  # the bag's MCAP metadata
    path: str | Path = ""

    def bag_sponge(self) -> Sponge | None:
        """The label `export mcap` wrote into the bag's metadata, if any; read only when asked for,
        so a bag whose label is refused still imports with --sponge."""
        return bag_sponge(self.metadata, self.path)

    def bag_robot(self) -> str | None:
        """The robot (LeRobot robot_type) `export mcap` wrote into the bag's metadata, if any; read
        only when asked for, so a bag whose robot is refused still imports with --robot-type."""
        return bag_robot(self.metadata, self.path)


def convert_bag(
    path: str | Path,
    wrench_topic: str = DEFAULT_WRENCH_TOPIC,
    pose_topic: str = DEFAULT_POSE_TOPIC,
    *,
    command_topic: str | None = None,
    phase_topic: str | None = PHASE_TOPIC,
    kind: str = "auto",
    explore_start: float | None = None,
    demo_start: float | None = None,
    contact_threshold: float = DEFAULT_CONTACT_THRESHOLD_N,
    wrench_frame: str | None = None,
    pose_frame: str | None = None,
    max_gap: float = DEFAULT_MAX_GAP_S,
    recover: bool = False,
    sensor_to_tool: str | None = None,
    dataset_kind: str | None = None,
) -> BagImport:
    """read_bag + frame checks + the wrench into world axes + resample + split_frames, with notes
    and provenance. `sensor_to_tool`: the sensor's mount `x,y,z,qx,qy,qz,qw` (hapticlog.mcap.frames),
    used when the bag's /tf_static has none for the wrench's frame. `dataset_kind`: the kind of the
    dataset the episode goes into (`kind="auto"` takes it, checked against the recording)."""
    check_max_gap(max_gap)
    raw = read_bag(
        path, wrench_topic, pose_topic, command_topic=command_topic, phase_topic=phase_topic, recover=recover
    )
    for stream, given, flag in ((raw.wrench, wrench_frame, "--wrench-frame"), (raw.pose, pose_frame, "--pose-frame")):
        if given is not None and stream.frame_id != given:
            raise HapticlogError(f"topic {stream.topic} is in frame {stream.frame_id!r}, but {flag} says {given!r}")
    if raw.command is not None and raw.command.frame_id != raw.pose.frame_id:
        raise HapticlogError(
            f"the command topic {raw.command.topic} is in frame {raw.command.frame_id!r} but the pose topic "
            f"{raw.pose.topic} is in {raw.pose.frame_id!r}"
        )
    raw, applied, frame_notes = _wrench_in_world(
        raw, sensor_to_tool, wrench_frame is not None and pose_frame is not None
    )
    res = resample(raw, max_gap=max_gap)
    marks, marks_from, layout_notes = _phase_marks(raw, res, phase_topic)
    episode, kind, split, split_notes = split_frames(
        res,
        kind=kind,
        explore_start=explore_start,
        demo_start=demo_start,
        contact_threshold=contact_threshold,
        phase_marks=marks,
        marks_from=marks_from,
        dataset_kind=dataset_kind,
        bag_layout=kind_layout(raw.metadata) if phase_topic is not None else None,
    )
    meta = {
        "source_file": Path(path).name,
        "wrench_topic": wrench_topic,
        "pose_topic": pose_topic,
        "command_topic": raw.command.topic if raw.command is not None else None,
        "wrench_frame_id": raw.wrench.frame_id,
        "pose_frame_id": raw.pose.frame_id,
        "grid_start_ns": res.t0_ns,
        "recovered_truncated_file": raw.recovered,
        "wrench_to_world": applied,
        **split,
    }
    notes = raw.notes + frame_notes + res.notes + layout_notes + split_notes
    return BagImport(episode, kind, notes, meta, raw.metadata, path)


def _phase_marks(
    raw: RawStreams, res: Resampled, phase_topic: str | None
) -> tuple[list[tuple[int, str]], str, list[str]]:
    """The phase marks to split by: the phase topic's; else, for a bag `export mcap --no-phase`
    wrote, its hapticlog metadata's layout (`frames` on the grid from frame 0: an exploration, or
    an exploration then the wipe), so the round trip keeps the episode; else none (contact rule).
    `--ignore-phase-topic` (phase_topic None) ignores the metadata too."""
    if raw.phase_marks or phase_topic is None:
        return list(raw.phase_marks), "phase topic", []
    layout = bag_layout(raw.metadata)
    if layout is None:
        return [], "phase topic", []
    kind, frames = layout
    rule = f"{METADATA_RULE} (kind {kind}, {frames} frames)"
    if len(res) != frames:  # not the file export wrote (cut or extended): fall back, and say so
        return [], "phase topic", [f"the {rule} does not match the {len(res)} frames it holds; split by contact"]
    marks = [(res.t0_ns, "press")]
    if frames == DEMO_FRAMES:
        marks.append((res.t0_ns + EXPLORATION_FRAMES * FRAME_NS, "wipe"))
    return marks, rule, []


def _wrench_in_world(
    raw: RawStreams, sensor_to_tool: str | None, frames_given: bool
) -> tuple[RawStreams, dict[str, Any] | None, list[str]]:
    """The streams with the wrench rotated into the pose's (world) frame when it is in a sensor
    frame whose mount is known, and what was applied (for provenance), or a refusal."""
    sensor = raw.wrench.frame_id
    mount = mount_from_tf_static(raw.tf_static, sensor, TF_STATIC_TOPIC) if sensor != raw.pose.frame_id else None
    if mount is None and sensor_to_tool is not None:
        mount = parse_sensor_to_tool(sensor_to_tool, sensor)
    if mount is None:
        if sensor == raw.pose.frame_id:
            return raw, None, []
        if not frames_given:
            raise HapticlogError(
                f"the wrench is in frame {sensor!r} and the pose in {raw.pose.frame_id!r}, and the bag's "
                f"{TF_STATIC_TOPIC} has no transform to {sensor!r}: pass {SENSOR_TO_TOOL_FLAG} x,y,z,qx,qy,qz,qw "
                f"(the sensor's mount on the tool) to rotate it into world axes, or --wrench-frame {sensor} "
                f"--pose-frame {raw.pose.frame_id} to keep it as published"
            )
        return raw, None, [f"the wrench is kept in its own frame {sensor!r} as published (not world-aligned)"]
    assert raw.orientation is not None
    w, o = raw.wrench, raw.orientation
    values = wrench_to_world(w.t_ns, w.values, o.t_ns, o.values, mount)
    wrench = dataclasses.replace(w, values=values, frame_id=raw.pose.frame_id)
    applied = {
        "from_frame": sensor,
        "to_frame": raw.pose.frame_id,
        "mount": mount.to_json(),
        "torque_about": "sensor origin",
    }
    note = (
        f"rotated the wrench from {sensor!r} into {raw.pose.frame_id!r} axes with the pose orientation and the "
        f"sensor mount from {mount.source} (torque about the sensor origin, as recorded datasets)"
    )
    return dataclasses.replace(raw, wrench=wrench), applied, [note]


def bag_to_episode(
    path: str | Path, wrench_topic: str = DEFAULT_WRENCH_TOPIC, pose_topic: str = DEFAULT_POSE_TOPIC, **kwargs: Any
) -> Episode:
    """The Episode of a bag; keyword arguments as `convert_bag` (whose notes this drops)."""
    return convert_bag(path, wrench_topic, pose_topic, **kwargs).episode

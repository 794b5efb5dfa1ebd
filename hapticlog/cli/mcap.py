"""`hapticlog import mcap` and `hapticlog export mcap`: ROS 2 MCAP bags in and out of datasets.

Both sub-apps have a callback so Typer keeps them as groups: the commands are really
`hapticlog import mcap FILE ...` and `hapticlog export mcap DIR ...`, with room for other formats.
Rules (time base, resampling, split, checks) are in hapticlog/mcap/ and docs/mcap.md.
"""

from __future__ import annotations

from pathlib import Path

import typer

from hapticlog.dataset.robot_names import LEGACY_MCAP_ROBOT, UNKNOWN_ROBOT
from hapticlog.errors import HapticlogError
from hapticlog.mcap.ros_topics import (
    DEFAULT_COMMAND_TOPIC,
    DEFAULT_CONTACT_THRESHOLD_N,
    DEFAULT_FRAME_ID,
    DEFAULT_MAX_GAP_S,
    DEFAULT_POSE_TOPIC,
    DEFAULT_WRENCH_TOPIC,
    NO_COMMAND_TOPIC,
    PHASE_TOPIC,
)

import_app = typer.Typer(no_args_is_help=True, help="Import recordings into a hapticlog dataset.")
export_app = typer.Typer(no_args_is_help=True, help="Export hapticlog episodes to other formats.")


def parse_whole_number(text: str, flag: str) -> int:
    """An integer written plainly or in exponent notation (1.7e18), exactly: via Decimal, not float."""
    from decimal import Decimal, InvalidOperation

    try:
        value = Decimal(text.strip().replace("_", ""))
    except InvalidOperation:
        value = None
    if value is None or not value.is_finite() or value != value.to_integral_value():
        raise HapticlogError(f"{flag} must be a whole number of nanoseconds, got {text!r}")
    return int(value)


@import_app.callback()
def _import_group() -> None:
    """Import recordings into a hapticlog dataset."""


@export_app.callback()
def _export_group() -> None:
    """Export hapticlog episodes to other formats."""


@import_app.command("mcap")
def import_mcap(
    file: Path = typer.Argument(..., help="A ROS 2 bag: an .mcap file or a rosbag2 directory of .mcap files."),
    root: Path = typer.Option(..., "--root", help="Dataset directory; created if absent, appended to if present."),
    sponge: str | None = typer.Option(
        None,
        "--sponge",
        help="The sponge used: a grid name (k2-f1) or k=300:mu=1.5[:spin=0.4] (a label, never an input); "
        "default: the one in the bag's hapticlog metadata (`export mcap` writes it).",
    ),
    wrench_topic: str = typer.Option(
        DEFAULT_WRENCH_TOPIC, "--wrench-topic", help="geometry_msgs/msg/WrenchStamped topic."
    ),
    pose_topic: str = typer.Option(
        DEFAULT_POSE_TOPIC, "--pose-topic", help="geometry_msgs/msg/PoseStamped measured pose topic."
    ),
    command_topic: str | None = typer.Option(
        None,
        "--command-topic",
        help=f"PoseStamped commanded pose topic (default: {DEFAULT_COMMAND_TOPIC} when the bag has it; "
        "without one, action[t] = measured position at t+1).",
    ),
    no_command_topic: bool = typer.Option(
        False, "--no-command-topic", help="Read no command topic: action[t] = measured position at t+1."
    ),
    kind: str = typer.Option(
        "auto",
        "--kind",
        help="demo | exploration | auto (the existing dataset's kind, else demo if long enough; a recording "
        "that does not fit the kind chosen is refused, naming the options, never cut).",
    ),
    explore_start: float | None = typer.Option(
        None, "--explore-start", help="Exploration start, seconds from the start of the topics' overlap."
    ),
    demo_start: float | None = typer.Option(
        None, "--demo-start", help="Wipe start, seconds from the start of the topics' overlap."
    ),
    contact_threshold: float = typer.Option(
        DEFAULT_CONTACT_THRESHOLD_N,
        "--contact-threshold",
        help="|fz| in N that marks first contact (the default exploration start).",
    ),
    phase_topic: str = typer.Option(
        PHASE_TOPIC, "--phase-topic", help="std_msgs/msg/String phase marks used for the split when present."
    ),
    ignore_phase_topic: bool = typer.Option(
        False, "--ignore-phase-topic", help="Split by the flags/contact rule only."
    ),
    wrench_frame: str | None = typer.Option(None, "--wrench-frame", help="Expected frame_id of the wrench topic."),
    pose_frame: str | None = typer.Option(None, "--pose-frame", help="Expected frame_id of the pose topic."),
    sensor_to_tool: str | None = typer.Option(
        None,
        "--sensor-to-tool",
        help="The F/T sensor's mount on the tool, x,y,z,qx,qy,qz,qw (m, unit quaternion), used when the bag's "
        "/tf_static has no transform to the wrench's frame: the wrench is rotated into world axes with it.",
    ),
    max_gap: float = typer.Option(
        DEFAULT_MAX_GAP_S, "--max-gap", help="Longest tolerated gap between messages of a topic, s."
    ),
    recover: bool = typer.Option(
        False, "--recover", help="Import the messages before the damage of a truncated or corrupt file."
    ),
    robot_type: str | None = typer.Option(
        None,
        "--robot-type",
        help="The robot the bag was recorded on, the new dataset's LeRobot robot_type (e.g. franka_fr3); "
        f"default: the robot in the bag's hapticlog metadata (`export mcap` writes it), else {UNKNOWN_ROBOT!r}.",
    ),
) -> None:
    """Convert one ROS 2 MCAP bag into an episode and append it to a hapticlog dataset."""
    from hapticlog.mcap.messages import KINDS

    if no_command_topic and command_topic is not None:
        raise HapticlogError("give either --command-topic or --no-command-topic, not both")
    if command_topic is not None:  # "" would mean none: that is --no-command-topic
        from hapticlog.mcap.names import check_topic_name

        check_topic_name(command_topic, "--command-topic")
    from hapticlog.mcap.convert import convert_bag

    if kind not in KINDS:
        raise HapticlogError(f"unknown --kind {kind!r}; expected demo, exploration or auto")
    from hapticlog.dataset.robot_names import check_robot_type

    if robot_type is not None:
        check_robot_type(robot_type, "--robot-type")
    from hapticlog.sponges import parse_one_sponge

    the_sponge = parse_one_sponge(sponge) if sponge is not None else None
    from hapticlog.dataset.files import HAPTICLOG_META, a_dataset
    from hapticlog.dataset.reader import read_hapticlog_meta
    from hapticlog.dataset.writer import HapticDatasetWriter

    existing = (root / HAPTICLOG_META).exists()
    dataset_kind = None
    if existing:
        dataset_kind = read_hapticlog_meta(root)["kind"]
        if dataset_kind not in ("exploration", "demo"):
            raise HapticlogError(
                f"{root} is {a_dataset(dataset_kind)}; MCAP bags import into exploration or demo datasets"
            )
        if kind not in ("auto", dataset_kind):
            raise HapticlogError(f"{root} is {a_dataset(dataset_kind)}, but --kind {kind} was given")

    result = convert_bag(
        file,
        wrench_topic,
        pose_topic,
        command_topic=NO_COMMAND_TOPIC if no_command_topic else command_topic,
        phase_topic=None if ignore_phase_topic else phase_topic,
        kind=kind,
        explore_start=explore_start,
        demo_start=demo_start,
        contact_threshold=contact_threshold,
        wrench_frame=wrench_frame,
        pose_frame=pose_frame,
        max_gap=max_gap,
        recover=recover,
        sensor_to_tool=sensor_to_tool,
        dataset_kind=dataset_kind,  # what --kind auto takes, checked against the recording
    )
    if the_sponge is None:
        the_sponge = result.bag_sponge()
        if the_sponge is None:
            raise HapticlogError(f"{file} names no sponge (no hapticlog metadata): pass --sponge")
    robot = robot_type if robot_type is not None else result.bag_robot()
    if existing and robot is not None:
        from hapticlog.dataset.files import read_json

        held = read_json(root / "meta/info.json").get("robot_type")
        if robot != held:
            named = "--robot-type" if robot_type is not None else f"{file}'s hapticlog metadata"
            raise HapticlogError(
                f"{root} holds episodes of robot_type {held!r}, but {named} names {robot!r}: a dataset is one "
                f"robot's; pass --robot-type {held} if the bag was recorded on it, or import it into another --root"
            )
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    recording = {
        "source": "mcap",
        **({"robot": robot} if robot is not None else {}),  # the dataset's robot_type (else UNKNOWN_ROBOT)
        **{k: v for k, v in result.meta.items() if k.endswith("_topic")},
    }
    with HapticDatasetWriter.open_or_create(root, result.kind, recording=recording, commit_every=1) as writer:
        index = writer.num_episodes
        writer.add_episode(result.episode, the_sponge, {"source": result.meta})
    typer.echo(f"imported {file} as {result.kind} episode {index} ({len(result.episode)} frames) into {root}")


@export_app.command("mcap")
def export_mcap(
    root: Path = typer.Argument(..., help="A hapticlog dataset directory."),
    episode: int = typer.Option(..., "--episode", min=0, help="Episode index."),
    out: Path = typer.Option(..., "--out", help="The .mcap file to write (must not exist)."),
    wrench_topic: str = typer.Option(DEFAULT_WRENCH_TOPIC, "--wrench-topic"),
    pose_topic: str = typer.Option(DEFAULT_POSE_TOPIC, "--pose-topic"),
    command_topic: str = typer.Option(
        DEFAULT_COMMAND_TOPIC, "--command-topic", help="Topic for the commanded position."
    ),
    frame_id: str = typer.Option(DEFAULT_FRAME_ID, "--frame-id", help="header.frame_id of every message."),
    start_ns: str | None = typer.Option(
        None,
        "--start-ns",
        help="Stamp of frame 0 in ns since the epoch, e.g. 1700000000000000000 or 1.7e18 (default: now, whole 10 ms).",
    ),
    no_phase: bool = typer.Option(False, "--no-phase", help=f"Do not write the {PHASE_TOPIC} topic."),
) -> None:
    """Write one dataset episode as a ROS 2 MCAP bag (Foxglove, ros2 bag play)."""
    from hapticlog.dataset.files import refuse_inside_dataset
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.mcap.write import check_start_ns, episode_to_bag

    start = None if start_ns is None else parse_whole_number(start_ns, "--start-ns")
    refuse_inside_dataset(out, "the MCAP bag")  # before reading anything
    dataset = HapticDataset.open(root)
    ep = dataset.episode(episode)
    if start is not None:  # None: episode_to_bag stamps from now
        check_start_ns(start, len(ep))
    sponge = dataset.sponges[episode]
    meta = {"dataset": str(root), "kind": dataset.kind, "episode": episode, "sponge": sponge.to_json()}
    robot = dataset.info.get("robot_type")
    if isinstance(robot, str) and robot not in (UNKNOWN_ROBOT, LEGACY_MCAP_ROBOT):  # what import takes back
        meta["robot"] = robot
    episode_to_bag(
        ep,
        out,
        wrench_topic,
        pose_topic,
        frame_id,
        command_topic=command_topic,
        phase_topic=None if no_phase else PHASE_TOPIC,
        start_time_ns=start,
        metadata=meta,
    )
    typer.echo(f"wrote {dataset.kind} episode {episode} ({len(ep)} frames) to {out}")

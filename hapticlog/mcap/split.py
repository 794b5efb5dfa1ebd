"""Splitting the resampled frames into episodes and the whole import (`split_frames`,\n`convert_bag`, `bag_to_episode`).\n\n* Split (`split_frames`): the exploration (200 press + 200 lateral frames) starts at
  `explore_start` (seconds from t0) if given, else at the first `press` on the phase topic if the
  bag has one, else where the bag's own hapticlog metadata (kind, frames: `export mcap
  --no-phase`) puts it, else at the first frame whose |fz| exceeds `contact_threshold` (N; the
  sensor must be tared). A demonstration adds 2000 wipe frames starting at `demo_start` if given,
  else at the first `wipe` on the phase topic (or the metadata's), else right after the
  exploration. Kind "auto" means the dataset's kind, else demo when the bag is long enough for
  one (or names a wipe start), exploration otherwise; a kind chosen so that the recording
  contradicts (4 s or more beyond an exploration, a wipe, the metadata's kind) is refused, naming
  the options, not cut (`_refuse_unsaid_kind`).
* Checks: each topic keeps one frame_id; the wrench and pose frame_ids must be equal unless both
  are given explicitly; |position| <= 10 m (else probably millimetres); no NaN/inf.\n"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hapticlog.dataset.robot_names import NAME_RULE, is_robot_type
from hapticlog.episode import (
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    FPS,
    PHASES,
    WIPE_FRAMES,
    Episode,
    exploration_phases,
)
from hapticlog.errors import HapticlogError
from hapticlog.mcap.clean import RawStreams
from hapticlog.mcap.frames import SENSOR_TO_TOOL_FLAG, mount_from_tf_static, parse_sensor_to_tool, wrench_to_world
from hapticlog.mcap.messages import FRAME_NS, KINDS, MAX_UNSAID_TAIL_FRAMES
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
from hapticlog.sponges import Sponge


@dataclasses.dataclass
class BagImport:
    episode: Episode
    kind: str  # "exploration" or "demo"
    notes: list[str]
    meta: dict  # where the frames came from (file, topics, frames, grid start, split)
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


def bag_sponge(metadata: dict[str, dict[str, str]], path: str | Path) -> Sponge | None:
    """The sponge in the bag's `hapticlog` metadata record (JSON, as `export mcap` writes it)."""
    text = metadata.get("hapticlog", {}).get("sponge")
    if text is None:
        return None
    try:
        return Sponge.from_json(json.loads(text))
    except ValueError as err:  # json.JSONDecodeError is one
        raise HapticlogError(
            f"{path}: the sponge in its hapticlog metadata ({text[:80]!r}) is not a sponge record ({err}); "
            "pass --sponge"
        ) from None


def bag_robot(metadata: dict[str, dict[str, str]], path: str | Path) -> str | None:
    """The robot in the bag's `hapticlog` metadata record (JSON text, as `export mcap` writes it)."""
    text = metadata.get("hapticlog", {}).get("robot")
    if text is None:
        return None
    try:
        name = json.loads(text)
    except ValueError:  # json.JSONDecodeError is one
        name = None
    if not is_robot_type(name):
        raise HapticlogError(
            f"{path}: the robot in its hapticlog metadata ({text[:80]!r}) is not a robot type name ({NAME_RULE}); "
            "pass --robot-type NAME"
        )
    return name


def _frame_at(seconds: float, flag: str, n: int) -> int:
    if not np.isfinite(seconds) or seconds < 0:
        raise HapticlogError(f"{flag} must be a non-negative number of seconds, got {seconds}")
    k = round(seconds * FPS)
    if k >= n:
        raise HapticlogError(f"{flag}={seconds:g} s is past the end of the recording ({n / FPS:.2f} s of overlap)")
    return k


AFTER_EXPLORATION = "right after the exploration"  # the wipe start rule when nothing names one


def _demo_fits(n: int) -> str:
    """Where a demonstration fits in `n` frames, said in the option that puts it there."""
    if n > DEMO_FRAMES:
        return f"a demonstration fits with --explore-start from 0 to {(n - DEMO_FRAMES) / FPS:.2f}"
    if n == DEMO_FRAMES:
        return "a demonstration fits only with --explore-start 0"
    return f"the whole recording ({n} frames, {n / FPS:.2f} s) is too short for a demonstration ({DEMO_FRAMES})"


def _refuse_unsaid_kind(
    kind: str,
    n: int,
    e: int,
    how: str,
    names_a_wipe: bool,
    dataset_kind: str | None,
    bag_layout: tuple[str, int] | None,
) -> None:
    """Refuse a kind hapticlog chose (auto, or the dataset's at --root) that the recording
    contradicts, rather than cut it: the bag's metadata names another kind; or an exploration
    from a recording that names a wipe, or holds MAX_UNSAID_TAIL_FRAMES (4 s) or more after the
    exploration. One line: what was found, then the options that say what it is."""
    have, tail = n - e, n - e - EXPLORATION_FRAMES
    chose = f"the kind of the dataset at --root ({dataset_kind})" if dataset_kind else "--kind auto"
    found = f"{have} frames ({have / FPS:.2f} s) from the exploration start ({how}, {e / FPS:.2f} s)"
    fits = _demo_fits(n)
    starts = "--explore-start S [--demo-start S] (seconds from the start of the overlap)"
    keep = f"--kind exploration to keep only the {EXPLORATION_FRAMES} exploration frames"
    if dataset_kind is None:
        options = f"pass {keep}, or --kind demo with {starts}; {fits}"
    elif dataset_kind == "exploration":
        options = f"pass {keep} in this dataset, or import it into a demo dataset's --root"
    else:
        options = f"pass --kind demo with {starts} to import it into this dataset ({fits}), or import it into an exploration dataset's --root"
    if bag_layout is not None and bag_layout[0] != kind:
        said, frames = bag_layout
        raise HapticlogError(
            f"the bag's hapticlog metadata says it is a {said} episode of {frames} frames, but it holds {found}, "
            f"and {chose} makes it {'an' if kind == 'exploration' else 'a'} {kind}; hapticlog does not guess "
            f"which is right: {options}"
        )
    if kind != "exploration":
        return
    if names_a_wipe:
        raise HapticlogError(
            f"the recording names a wipe (it is a demonstration), but {chose} makes it an exploration, which "
            f"would cut it to its first {EXPLORATION_FRAMES} frames; {options}"
        )
    if tail >= MAX_UNSAID_TAIL_FRAMES:
        raise HapticlogError(
            f"the recording holds {found}: {tail} frames ({tail / FPS:.2f} s) more than an exploration "
            f"({EXPLORATION_FRAMES} frames), so it is not one, and {chose} makes it an exploration, which would "
            f"cut them off; say what it is: {options}"
        )


def split_frames(
    res: Resampled,
    *,
    kind: str = "auto",
    explore_start: float | None = None,
    demo_start: float | None = None,
    contact_threshold: float = DEFAULT_CONTACT_THRESHOLD_N,
    phase_marks: Iterable[tuple[int, str]] = (),
    marks_from: str = "phase topic",
    dataset_kind: str | None = None,
    bag_layout: tuple[str, int] | None = None,
) -> tuple[Episode, str, dict, list[str]]:
    """Cut the resampled frames into an exploration (400) or demonstration (2400) episode.

    Returns (episode, kind, split description, notes). `explore_start`/`demo_start` are seconds
    from the first grid frame. `marks_from` names where `phase_marks` came from, for messages.
    `dataset_kind`: the kind of the dataset the episode goes into, which `kind="auto"` takes.
    `bag_layout`: (kind, frames) the bag's hapticlog metadata names. A kind chosen here (auto or
    the dataset's) that the recording's length or metadata contradicts is refused, naming the
    options that say what it is (`_refuse_unsaid_kind`); a kind given is followed.
    """
    if kind not in KINDS:
        raise HapticlogError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    n = len(res)
    notes: list[str] = []
    marks = list(phase_marks)

    def mark_frame(name: str) -> int | None:
        for t, p in marks:
            if p == name:
                return round((t - res.t0_ns) / FRAME_NS)
        return None

    if explore_start is not None:
        e, how = _frame_at(explore_start, "--explore-start", n), "explore_start"
    elif (press := mark_frame("press")) is not None:
        e, how = press, marks_from
        if not 0 <= e < n:
            raise HapticlogError(f"the {marks_from} starts the press at frame {e}, outside the {n} recorded frames")
    else:
        if not (np.isfinite(contact_threshold) and contact_threshold > 0):
            raise HapticlogError(f"the contact threshold must be a positive force in N, got {contact_threshold}")
        over = np.flatnonzero(np.abs(res.force[:, 2]) > contact_threshold)
        if len(over) == 0:
            raise HapticlogError(
                f"no contact found: |fz| never exceeds {contact_threshold:g} N (max {np.abs(res.force[:, 2]).max():.3g} N); "
                "pass --explore-start or a lower --contact-threshold"
            )
        e, how = int(over[0]), f"first contact (|fz| > {contact_threshold:g} N)"

    chosen = kind == "auto"  # the kind is hapticlog's choice, not the user's
    if chosen and dataset_kind is not None:
        kind = dataset_kind
    if kind == "exploration" and demo_start is not None:
        raise HapticlogError("--demo-start was given for an exploration, which has no wipe; drop it or use --kind demo")
    d: int | None = None
    if demo_start is not None:
        d, dhow = _frame_at(demo_start, "--demo-start", n), "demo_start"
    elif mark_frame("wipe") is not None:
        d, dhow = mark_frame("wipe"), marks_from
    if kind == "auto":
        kind = "demo" if d is not None or n - e >= DEMO_FRAMES else "exploration"

    have = n - e
    if have < EXPLORATION_FRAMES:
        raise HapticlogError(
            f"the recording is too short: {have} frames ({have / FPS:.2f} s) from the exploration start "
            f"({how}, {e / FPS:.2f} s), an exploration needs {EXPLORATION_FRAMES} ({EXPLORATION_FRAMES / FPS:g} s)"
        )
    if chosen:
        _refuse_unsaid_kind(kind, n, e, how, d is not None and kind == "exploration", dataset_kind, bag_layout)
    if kind == "demo" and d is None:
        d, dhow = e + EXPLORATION_FRAMES, AFTER_EXPLORATION
    parts = [(e, e + EXPLORATION_FRAMES)]
    phases = [exploration_phases()]
    split = {"explore_start_frame": e, "explore_start_rule": how}
    if kind == "demo":
        assert d is not None
        if d < e + EXPLORATION_FRAMES:
            raise HapticlogError(
                f"the wipe start ({dhow}, {d / FPS:.2f} s) is before the exploration ends ({(e + EXPLORATION_FRAMES) / FPS:.2f} s)"
            )
        if n - d < WIPE_FRAMES:
            raise HapticlogError(
                f"the recording is too short for a demonstration: {max(n - d, 0)} wipe frames "
                f"({max(n - d, 0) / FPS:.2f} s) from {d / FPS:.2f} s, a demonstration needs {WIPE_FRAMES} "
                f"({WIPE_FRAMES / FPS:g} s); use --kind exploration to import only the exploration"
                + (f" ({_demo_fits(n)})" if dhow == AFTER_EXPLORATION and how != "explore_start" else "")
            )
        parts.append((d, d + WIPE_FRAMES))
        phases.append(np.full(WIPE_FRAMES, PHASES.index("wipe")))
        split.update(wipe_start_frame=d, wipe_start_rule=dhow)
        if d > e + EXPLORATION_FRAMES:
            notes.append(f"dropped {d - e - EXPLORATION_FRAMES} frames between the exploration and the wipe")
    end = parts[-1][1]
    if e > 0:
        notes.append(f"dropped {e} frames ({e / FPS:.2f} s) before the exploration start ({how})")
    if n > end:
        notes.append(f"dropped {n - end} frames ({(n - end) / FPS:.2f} s) after the {kind} episode")

    def cut(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a[s:t] for s, t in parts])

    state = cut(res.state)
    if res.action is not None:
        action = cut(res.action)
    else:
        # no command topic: the command of frame t is taken as the position measured at t+1
        nxt = np.minimum(np.arange(n) + 1, n - 1)
        action = cut(res.state[nxt])
        notes.append("no command topic: action[t] is the measured position of frame t+1")
    episode = Episode(cut(res.force), state, action, np.concatenate(phases))
    return episode, kind, split, notes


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
        bag_layout=_kind_layout(raw.metadata) if phase_topic is not None else None,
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


METADATA_RULE = "bag's hapticlog metadata"


def bag_layout(metadata: dict[str, dict[str, str]]) -> tuple[str, int] | None:
    """(kind, frames) of the episode the bag's `hapticlog` metadata describes (what `export mcap`
    writes), when it is 400 or 2400 frames (an exploration, or one followed by the wipe); else None."""
    meta = metadata.get("hapticlog", {})
    try:
        frames, kind = json.loads(meta["frames"]), json.loads(meta["kind"])
    except (KeyError, ValueError, TypeError):
        return None
    if frames not in (EXPLORATION_FRAMES, DEMO_FRAMES):
        return None
    return str(kind), frames


def _kind_layout(metadata: dict[str, dict[str, str]]) -> tuple[str, int] | None:
    """The metadata's (kind, frames) when it names an exploration or a demo: what the import's kind is checked against."""
    layout = bag_layout(metadata)
    return layout if layout is not None and layout[0] in ("exploration", "demo") else None


def _phase_marks(raw: RawStreams, res: Resampled, phase_topic: str | None) -> tuple[list, str, list[str]]:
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
) -> tuple[RawStreams, dict | None, list[str]]:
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
    path: str | Path, wrench_topic: str = DEFAULT_WRENCH_TOPIC, pose_topic: str = DEFAULT_POSE_TOPIC, **kwargs
) -> Episode:
    """The Episode of a bag; keyword arguments as `convert_bag` (whose notes this drops)."""
    return convert_bag(path, wrench_topic, pose_topic, **kwargs).episode

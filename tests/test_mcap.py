"""MCAP import/export with real files: bags written by an independent tool (rosbags' rosbag2
Writer, MCAP storage, its own CDR serializer and message definitions), exports read back by
rosbags' own CDR deserializer, and damaged, mistyped, reordered and aliasing-prone inputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, FPS, PHASES, Episode, exploration_phases
from hapticlog.errors import HapticlogError
from hapticlog.mcap.convert import BagImport, bag_to_episode, convert_bag
from hapticlog.mcap.decode import fast_decode, stamp_ns
from hapticlog.mcap.messages import FRAME_NS, POSE_MSGDEF, POSE_TYPE, WRENCH_MSGDEF, WRENCH_TYPE
from hapticlog.mcap.read import read_bag
from hapticlog.mcap.resample import Resampled, resample
from hapticlog.mcap.ros_topics import DEFAULT_COMMAND_TOPIC, NO_COMMAND_TOPIC, PHASE_TOPIC
from hapticlog.mcap.split import split_frames
from hapticlog.mcap.write import episode_to_bag

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
WRENCH = "/ft_sensor/wrench"
POSE = "/ee_pose"
CMD = "/ee_pose_command"
T0 = 1_700_000_000_000_000_000  # bag start, ns
MS = 1_000_000

# -- synthetic ground truth (t in seconds since T0) ----------------------------------------------

TC = 0.503  # contact, between two grid frames


def true_wrench(t: np.ndarray) -> np.ndarray:
    x = np.maximum(t - TC, 0.0)
    fz = np.where(t < TC, 0.0, -8.0 * (1.0 - np.exp(-x / 0.3)) - 1.5 * np.sin(2 * np.pi * 0.4 * x))
    return np.stack(
        [
            0.5 * np.sin(2 * np.pi * 0.7 * t),
            0.3 * np.cos(2 * np.pi * 0.5 * t),
            fz,
            0.05 * np.sin(2 * np.pi * 0.3 * t + 1.0),
            0.04 * np.sin(2 * np.pi * 0.2 * t + 2.0),
            0.03 * np.cos(2 * np.pi * 0.1 * t),
        ],
        axis=1,
    )


def true_position(t: np.ndarray) -> np.ndarray:
    return np.stack(
        [0.45 + 0.05 * np.sin(2 * np.pi * 0.25 * t), 0.02 * np.cos(2 * np.pi * 0.25 * t), 0.30 - 0.002 * t], axis=1
    )


# -- independent writer: rosbags ------------------------------------------------------------------


def _header(t_ns: int, frame: str):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame
    )


def wrench_msg(t_ns: int, v, frame: str = "world"):
    V = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/WrenchStamped"](
        header=_header(t_ns, frame),
        wrench=T["geometry_msgs/msg/Wrench"](force=V(x=v[0], y=v[1], z=v[2]), torque=V(x=v[3], y=v[4], z=v[5])),
    )


def pose_msg(t_ns: int, p, frame: str = "world"):
    return T["geometry_msgs/msg/PoseStamped"](
        header=_header(t_ns, frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def write_rosbag(path: Path, records: list[tuple[int, str, str, object]]) -> Path:
    """records: (log time ns, topic, msgtype, message), written in the given order. Returns the
    bag directory (rosbags writes DIR/DIR.mcap plus metadata.yaml, like `ros2 bag record -s mcap`)."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for log_time, topic, msgtype, msg in records:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=TS)
            w.write(conns[topic], log_time, TS.serialize_cdr(msg, msgtype))
    return path


def synthetic_records(
    duration: float,
    *,
    wrench_hz: int = 1000,
    pose_period_ns: int = 8 * MS,
    pose_offset_ns: int = 3 * MS,
    jitter_ns: int = 50_000,
    wrench_fn=true_wrench,
    wrench_frame: str = "world",
    seed: int = 0,
) -> tuple[list, np.ndarray]:
    """1 kHz wrench (jittered stamps), 125 Hz pose and command, all in log-time order.
    Returns the records and the wrench stamps."""
    rng = np.random.default_rng(seed)
    n_w = int(duration * wrench_hz)
    tw = T0 + np.arange(n_w, dtype=np.int64) * (10**9 // wrench_hz) + rng.integers(-jitter_ns, jitter_ns + 1, n_w)
    tw[0] = T0
    wv = wrench_fn((tw - T0) / 1e9)
    tp = (
        T0
        + pose_offset_ns
        + np.arange(int((duration * 1e9 - pose_offset_ns) // pose_period_ns), dtype=np.int64) * pose_period_ns
    )
    pv = true_position((tp - T0) / 1e9)
    cv = true_position((tp - T0) / 1e9 + 0.01)
    recs = [
        (int(t), WRENCH, "geometry_msgs/msg/WrenchStamped", wrench_msg(int(t), v, wrench_frame))
        for t, v in zip(tw, wv, strict=True)
    ]
    recs += [(int(t), POSE, "geometry_msgs/msg/PoseStamped", pose_msg(int(t), p)) for t, p in zip(tp, pv, strict=True)]
    recs += [(int(t), CMD, "geometry_msgs/msg/PoseStamped", pose_msg(int(t), p)) for t, p in zip(tp, cv, strict=True)]
    recs.sort(key=lambda r: r[0])
    return recs, tw


@pytest.fixture(scope="module")
def demo_bag(tmp_path_factory) -> Path:
    """A 25.5 s recording with contact at 0.503 s, written by rosbags."""
    recs, _ = synthetic_records(25.5)
    return write_rosbag(tmp_path_factory.mktemp("bags") / "demo", recs)


@pytest.fixture(scope="module")
def demo_import(demo_bag) -> BagImport:
    return convert_bag(demo_bag, WRENCH, POSE, command_topic=CMD)


@pytest.fixture(scope="module")
def demo_resampled(demo_bag) -> Resampled:
    return resample(read_bag(demo_bag, WRENCH, POSE))


def mcap_file(bag_dir: Path) -> Path:
    return next(bag_dir.glob("*.mcap"))


def make_episode(n: int = DEMO_FRAMES, seed: int = 1) -> Episode:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    force = np.stack([np.sin(2 * np.pi * 0.3 * t + i) * (i + 1) for i in range(6)], 1) + rng.normal(0, 0.1, (n, 6))
    state = true_position(t)
    phase = np.concatenate([exploration_phases(), np.full(n - EXPLORATION_FRAMES, PHASES.index("wipe"))])[:n]
    return Episode(force, state, state + rng.normal(0, 1e-3, (n, 3)), phase)


def assert_episodes_equal(a: Episode, b: Episode) -> None:
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.phase, b.phase)


# -- (1) independent writer -> Episode equal to the source ----------------------------------------


def test_rosbags_written_bag_imports_as_the_source_episode(demo_bag, demo_import):
    result = demo_import
    ep = result.episode
    assert result.kind == "demo" and len(ep) == DEMO_FRAMES
    # the grid starts where both topics exist: the pose's first stamp, 3 ms after the wrench's
    t0 = T0 + 3 * MS
    assert result.meta["grid_start_ns"] == t0
    grid = (t0 - T0) / 1e9 + np.arange(3000) / FPS
    # expected split: first grid frame with |fz| > 1 N (checked to be far from the threshold)
    fz = np.abs(true_wrench(grid)[:, 2])
    e = int(np.argmax(fz > 1.0))
    assert fz[e] > 1.1 and fz[e - 1] < 0.9
    assert result.meta["explore_start_frame"] == e
    frames = np.arange(e, e + DEMO_FRAMES)
    np.testing.assert_allclose(ep.force, true_wrench(grid[frames]), atol=0.03)  # tent-mean smoothing
    np.testing.assert_allclose(ep.state, true_position(grid[frames]), atol=1e-5)  # linear interp of 125 Hz
    np.testing.assert_allclose(ep.action, true_position(grid[frames] + 0.01), atol=1e-5)
    np.testing.assert_array_equal(ep.phase[:EXPLORATION_FRAMES], exploration_phases())
    assert (ep.phase[EXPLORATION_FRAMES:] == PHASES.index("wipe")).all()
    assert any("tent-weighted mean" in n for n in result.notes)
    # the directory and the .mcap file inside it read the same
    assert_episodes_equal(bag_to_episode(mcap_file(demo_bag), WRENCH, POSE, command_topic=CMD), ep)


def test_split_flags_and_default_action(demo_bag, demo_resampled, demo_import):
    res = convert_bag(demo_bag, WRENCH, POSE, command_topic=NO_COMMAND_TOPIC, explore_start=0.2, demo_start=4.5)
    assert res.meta["explore_start_frame"] == 20 and res.meta["wipe_start_frame"] == 450
    full = demo_resampled
    np.testing.assert_array_equal(res.episode.force[:400], full.force[20:420].astype(np.float32))
    np.testing.assert_array_equal(res.episode.force[400:], full.force[450:2450].astype(np.float32))
    # no command topic: action[t] is the next measured position
    np.testing.assert_array_equal(res.episode.action[:399], res.episode.state[1:400])
    assert any("action[t]" in n for n in res.notes)
    with pytest.raises(HapticlogError, match="before the exploration ends"):
        split_frames(full, explore_start=0.2, demo_start=3.0)
    with pytest.raises(HapticlogError, match="too short for a demonstration"):
        split_frames(full, demo_start=10.0)
    with pytest.raises(HapticlogError, match="past the end of the recording"):
        split_frames(full, explore_start=100.0)
    with pytest.raises(HapticlogError, match="--demo-start was given for an exploration"):
        split_frames(full, kind="exploration", demo_start=5.0)
    # forced exploration of a demo-length bag: 400 frames from first contact, the rest dropped (noted)
    ep, kind, split, notes = split_frames(full, kind="exploration")
    assert (
        kind == "exploration"
        and len(ep) == EXPLORATION_FRAMES
        and split["explore_start_frame"] == demo_import.meta["explore_start_frame"]
    )
    assert any("after the exploration episode" in n for n in notes)


def test_exploration_only_bag_and_too_short(tmp_path):
    recs, _ = synthetic_records(5.0, seed=3)
    bag = write_rosbag(tmp_path / "explore", recs)
    res = convert_bag(bag, WRENCH, POSE)
    assert res.kind == "exploration" and len(res.episode) == EXPLORATION_FRAMES
    np.testing.assert_array_equal(res.episode.phase, exploration_phases())
    with pytest.raises(HapticlogError, match="too short for a demonstration"):
        convert_bag(bag, WRENCH, POSE, kind="demo")
    recs, _ = synthetic_records(3.0, seed=4)
    with pytest.raises(HapticlogError, match=r"too short: .* an exploration needs 400"):
        convert_bag(write_rosbag(tmp_path / "short", recs), WRENCH, POSE)


# -- (2) export -> import round trips -------------------------------------------------------------


def test_export_import_round_trip_is_exact(tmp_path):
    ep = make_episode()
    out = episode_to_bag(ep, tmp_path / "ep.mcap", start_time_ns=T0)
    back = convert_bag(out, command_topic=DEFAULT_COMMAND_TOPIC)
    assert back.kind == "demo" and back.meta["explore_start_rule"] == "phase topic"
    assert_episodes_equal(back.episode, ep)  # float32 -> float64 CDR -> float32, on-grid samples
    # an exploration episode round-trips too
    ex = make_episode(EXPLORATION_FRAMES, seed=2)
    out = episode_to_bag(ex, tmp_path / "ex.mcap", start_time_ns=T0)
    assert_episodes_equal(bag_to_episode(out, command_topic=DEFAULT_COMMAND_TOPIC), ex)
    with pytest.raises(HapticlogError, match="already exists"):
        episode_to_bag(ex, out, start_time_ns=T0)


def test_export_is_readable_by_an_independent_decoder(tmp_path):
    """Schemas parse with rosbags' msg parser and payloads decode with rosbags' CDR deserializer."""
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg

    ep = make_episode(EXPLORATION_FRAMES)
    out = episode_to_bag(ep, tmp_path / "ep.mcap", frame_id="base_link", start_time_ns=T0)
    seen: dict[str, list] = {}
    parsed = set()
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            if schema.name not in parsed:  # parses as a ROS 2 definition
                assert get_types_from_msg(schema.data.decode(), schema.name)
                parsed.add(schema.name)
            msg = TS.deserialize_cdr(message.data, schema.name)
            seen.setdefault(channel.topic, []).append((message.log_time, msg))
    assert set(seen) == {WRENCH, POSE, CMD, PHASE_TOPIC}
    wr = seen[WRENCH]
    assert len(wr) == EXPLORATION_FRAMES
    for i in (0, 1, 399):
        log_time, m = wr[i]
        assert log_time == T0 + i * 10 * MS == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert m.header.frame_id == "base_link"
        np.testing.assert_array_equal(
            np.float32(
                [
                    m.wrench.force.x,
                    m.wrench.force.y,
                    m.wrench.force.z,
                    m.wrench.torque.x,
                    m.wrench.torque.y,
                    m.wrench.torque.z,
                ]
            ),
            ep.force[i],
        )
    assert [(t, m.data) for t, m in seen[PHASE_TOPIC]] == [(T0, "press"), (T0 + 200 * 10 * MS, "lateral")]
    p = seen[POSE][7][1].pose.position
    np.testing.assert_array_equal(np.float32([p.x, p.y, p.z]), ep.state[7])


def test_cli_import_export_through_a_dataset(tmp_path):
    from typer.testing import CliRunner

    from hapticlog.cli import app
    from hapticlog.dataset.reader import HapticDataset

    ep = make_episode(seed=4)
    src = episode_to_bag(ep, tmp_path / "src.mcap", start_time_ns=T0)
    runner = CliRunner()
    root = tmp_path / "ds"
    r = runner.invoke(
        app, ["import", "mcap", str(src), "--root", str(root), "--sponge", "k2-f1", "--command-topic", CMD]
    )
    assert r.exit_code == 0, r.output
    ds = HapticDataset.open(root)
    assert ds.kind == "demo" and ds.num_episodes == 1 and ds.sponges[0].name == "k2-f1"
    assert_episodes_equal(ds.episode(0), ep)
    # export the dataset episode, import the export into the same dataset: identical episode
    out = tmp_path / "ep0.mcap"
    r = runner.invoke(
        app, ["export", "mcap", str(root), "--episode", "0", "--out", str(out), "--start-ns", str(T0 + 5)]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        app, ["import", "mcap", str(out), "--root", str(root), "--sponge", "k=300:mu=1.5", "--command-topic", CMD]
    )
    assert r.exit_code == 0, r.output
    ds = HapticDataset.open(root)
    assert ds.num_episodes == 2 and ds.sponges[1].stiffness == 300.0
    assert_episodes_equal(ds.episode(1), ep)
    # the single-command sub-apps did not collapse: `hapticlog import FILE` is not a command
    r = runner.invoke(app, ["import", str(out), "--root", str(root), "--sponge", "k2-f1"])
    assert r.exit_code != 0 and "No such command" in r.output
    r = runner.invoke(
        app, ["import", "mcap", str(out), "--root", str(root), "--sponge", "k2-f1", "--kind", "exploration"]
    )
    assert isinstance(r.exception, HapticlogError) and "is a demo dataset" in str(r.exception)
    r = runner.invoke(app, ["export", "mcap", str(root), "--episode", "2", "--out", str(tmp_path / "x.mcap")])
    assert isinstance(r.exception, HapticlogError) and "out of range" in str(r.exception)
    assert HapticDataset.open(root).num_episodes == 2


# -- (3) anti-aliasing of a 1 kHz stream ----------------------------------------------------------


def test_1khz_noisy_wrench_keeps_its_mean_and_does_not_alias_300hz(tmp_path):
    rng = np.random.default_rng(7)
    mean = np.array([0.4, -0.2, -5.0, 0.01, -0.02, 0.03])
    amp300, phase300 = 2.0, 1.1  # 300 Hz = 3 x 100 Hz: plain decimation folds it onto DC
    noise = 0.5

    def wrench(t):
        out = np.tile(mean, (len(t), 1))
        out[:, 2] += amp300 * np.sin(2 * np.pi * 300 * t + phase300) + 0.5 * np.sin(2 * np.pi * 5 * t)
        return out + rng.normal(0.0, noise, out.shape)

    recs, _ = synthetic_records(6.0, wrench_fn=wrench, jitter_ns=100_000, seed=7)
    raw = read_bag(write_rosbag(tmp_path / "fast", recs), WRENCH, POSE)
    res = resample(raw)
    grid_s = (res.t0_ns - T0) / 1e9 + np.arange(len(res)) / FPS
    fz = res.force[:, 2] - 0.5 * np.sin(2 * np.pi * 5 * grid_s) * 0.992  # 5 Hz passes at sinc^2(0.05)
    inner = slice(2, -2)
    assert abs(fz[inner].mean() - mean[2]) < 0.03
    np.testing.assert_allclose(res.force[inner].mean(axis=0)[[0, 1, 3, 4, 5]], mean[[0, 1, 3, 4, 5]], atol=0.03)
    # what is left around the mean: noise / sqrt(~15 effective samples) plus a little 300 Hz leak
    assert fz[inner].std() < 0.2
    # the 5 Hz component survives (amplitude via projection)
    c = res.force[inner, 2] - res.force[inner, 2].mean()
    a5 = 2 * np.abs(np.mean(c * np.exp(-2j * np.pi * 5 * grid_s[inner])))
    assert 0.45 < a5 < 0.55
    # the test would catch a missing filter: picking the nearest 1 kHz sample aliases 300 Hz to DC
    nearest = raw.wrench.values[np.searchsorted(raw.wrench.t_ns, res.t0_ns + np.arange(len(res)) * FRAME_NS), 2]
    assert abs(nearest[inner].mean() - mean[2]) > 1.0
    assert nearest[inner].std() > 0.4


# -- (4) out-of-order messages, zero stamps ------------------------------------------------------


def test_out_of_order_messages_are_sorted_by_stamp(tmp_path, demo_bag):
    recs, _ = synthetic_records(5.0, seed=5)
    ordered = convert_bag(write_rosbag(tmp_path / "ordered", recs), WRENCH, POSE, command_topic=CMD)
    # swap the messages (not the log times) of many neighbouring pairs: arrival order != stamp order
    shuffled = list(recs)
    for i in range(0, len(shuffled) - 1, 7):
        (la, *a), (lb, *b) = shuffled[i], shuffled[i + 1]
        shuffled[i], shuffled[i + 1] = (la, *b), (lb, *a)
    res = convert_bag(write_rosbag(tmp_path / "shuffled", shuffled), WRENCH, POSE, command_topic=CMD)
    assert any("out of header.stamp order and were sorted" in n for n in res.notes)
    assert_episodes_equal(res.episode, ordered.episode)


def test_zero_stamps_fall_back_to_log_time(tmp_path):
    ep = make_episode(EXPLORATION_FRAMES)
    recs = []
    for i in range(len(ep)):
        t = T0 + i * 10 * MS
        recs.append((t, WRENCH, "geometry_msgs/msg/WrenchStamped", wrench_msg(0, ep.force[i].astype(float))))
        recs.append((t, POSE, "geometry_msgs/msg/PoseStamped", pose_msg(0, ep.state[i].astype(float))))
    res = convert_bag(write_rosbag(tmp_path / "zero", recs), WRENCH, POSE, explore_start=0.0)
    assert sum("every header.stamp" in n and "log time" in n for n in res.notes) == 2
    np.testing.assert_array_equal(res.episode.force, ep.force)
    np.testing.assert_array_equal(res.episode.state, ep.state)
    # only some zero stamps: refused
    recs[10] = (
        recs[10][0],
        WRENCH,
        "geometry_msgs/msg/WrenchStamped",
        wrench_msg(T0 + 12345, ep.force[5].astype(float)),
    )
    with pytest.raises(HapticlogError, match=r"zero header\.stamp"):
        convert_bag(write_rosbag(tmp_path / "somezero", recs), WRENCH, POSE, explore_start=0.0)


# -- (5) missing topic, (7) wrong type ------------------------------------------------------------


def test_missing_topic_lists_the_topics_present(demo_bag):
    with pytest.raises(HapticlogError) as err:
        convert_bag(demo_bag, "/wrist/wrench", POSE)
    msg = str(err.value)
    assert "no topic /wrist/wrench" in msg
    assert f"{WRENCH} (geometry_msgs/msg/WrenchStamped)" in msg and f"{POSE} (geometry_msgs/msg/PoseStamped)" in msg


def test_wrong_message_type_on_the_wrench_topic(tmp_path):
    recs = [
        (T0 + i * 10 * MS, POSE, "geometry_msgs/msg/PoseStamped", pose_msg(T0 + i * 10 * MS, (0.4, 0.0, 0.3)))
        for i in range(500)
    ]
    recs += [(T0 + i * 10 * MS, WRENCH, "std_msgs/msg/String", T["std_msgs/msg/String"](data="hi")) for i in range(500)]
    with pytest.raises(
        HapticlogError,
        match=r"topic /ft_sensor/wrench carries std_msgs/msg/String, expected geometry_msgs/msg/WrenchStamped",
    ):
        convert_bag(write_rosbag(tmp_path / "wrong", sorted(recs, key=lambda r: r[0])), WRENCH, POSE)
    # a pose topic given as the wrench topic is refused the same way
    recs, _ = synthetic_records(1.0)
    with pytest.raises(
        HapticlogError, match="carries geometry_msgs/msg/PoseStamped, expected geometry_msgs/msg/WrenchStamped"
    ):
        convert_bag(write_rosbag(tmp_path / "swapped", recs), POSE, CMD)


# -- (6) truncated and corrupt files --------------------------------------------------------------


def test_truncated_file_is_refused_or_recovered_on_request(tmp_path):
    ep = make_episode(seed=6)
    src = episode_to_bag(ep, tmp_path / "src.mcap", start_time_ns=T0, chunk_size=64 * 1024)
    data = src.read_bytes()
    opts = {"command_topic": CMD}

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # in the middle of the data section
    with pytest.raises(HapticlogError, match=r"truncated or corrupt .* pass --recover"):
        convert_bag(cut, **opts)
    # only whole chunks survive, less than the 24 s of the demo: the phase topic still names a
    # wipe, so "auto" refuses rather than silently importing a cut demonstration as an exploration
    with pytest.raises(HapticlogError, match="too short for a demonstration"):
        convert_bag(cut, recover=True, **opts)
    rec = convert_bag(cut, recover=True, kind="exploration", **opts)
    assert rec.meta["recovered_truncated_file"] and any("recovered the" in n for n in rec.notes)
    assert_episodes_equal(rec.episode, ep.slice(0, EXPLORATION_FRAMES))

    tail = tmp_path / "tail.mcap"
    tail.write_bytes(data[:-40])  # only the footer area lost: still refused without --recover
    with pytest.raises(HapticlogError, match="truncated or corrupt"):
        convert_bag(tail, **opts)
    assert_episodes_equal(convert_bag(tail, recover=True, **opts).episode, ep)

    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:300])  # nothing usable survives
    with pytest.raises(HapticlogError, match=r"has no topic .*the file is damaged"):
        convert_bag(tiny, recover=True)


def test_corrupt_and_non_mcap_files(tmp_path):
    ep = make_episode(EXPLORATION_FRAMES)
    good = episode_to_bag(ep, tmp_path / "good.mcap", start_time_ns=T0)
    data = bytearray(good.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)  # zero out bytes inside the compressed, CRC-checked chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(HapticlogError, match="truncated or corrupt"):
        convert_bag(bad)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(HapticlogError, match="not an MCAP file"):
        convert_bag(junk)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(HapticlogError, match="is empty"):
        convert_bag(empty)
    with pytest.raises(HapticlogError, match="does not exist"):
        convert_bag(tmp_path / "nope.mcap")


# -- units, frames, values -----------------------------------------------------------------------


def _one_topic_edit(tmp_path: Path, name: str, edit) -> Path:
    recs, _ = synthetic_records(5.0, seed=9)
    return write_rosbag(tmp_path / name, [edit(r) for r in recs])


def test_millimetre_positions_are_refused(tmp_path):
    def to_mm(r):
        if r[1] != POSE:
            return r
        p = r[3].pose.position
        return (r[0], POSE, r[2], pose_msg(r[0], (p.x * 1000, p.y * 1000, p.z * 1000)))

    with pytest.raises(HapticlogError, match=r"positions up to .* m .*millimetres"):
        convert_bag(_one_topic_edit(tmp_path, "mm", to_mm), WRENCH, POSE)


def test_nan_wrench_is_refused(tmp_path):
    recs, tw = synthetic_records(5.0, seed=9)
    i = next(i for i, r in enumerate(recs) if r[1] == WRENCH and r[0] == tw[2000])
    recs[i] = (recs[i][0], WRENCH, recs[i][2], wrench_msg(int(tw[2000]), [0.0, math.nan, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(
        HapticlogError, match=f"topic {WRENCH} has 1 messages with NaN or inf .* at header.stamp {tw[2000]} ns"
    ):
        convert_bag(write_rosbag(tmp_path / "nan", recs), WRENCH, POSE)


def test_fast_cdr_path_matches_the_generic_decoder():
    """read_bag decodes WrenchStamped/PoseStamped with a fixed-layout fast path; it must agree
    with mcap_ros2's generic decoder for every frame_id length (CDR alignment) and refuse odd layouts."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    wdec = factory.decoder_for("cdr", Schema(id=1, name=WRENCH_TYPE, encoding="ros2msg", data=WRENCH_MSGDEF.encode()))
    pdec = factory.decoder_for("cdr", Schema(id=2, name=POSE_TYPE, encoding="ros2msg", data=POSE_MSGDEF.encode()))
    for frame in ("", "a", "ab", "abc", "world", "ft_sensor", "base_link_12", "tool0_flange_x"):
        t = T0 + 123_456_789 + len(frame)
        v = [1.5, -2.25, 3.0e3, -4e-3, 5.5, math.pi]
        data = TS.serialize_cdr(wrench_msg(t, v, frame), "geometry_msgs/msg/WrenchStamped")
        fast, ref = fast_decode(bytes(data), 6), wdec(bytes(data))
        assert stamp_ns(fast) == stamp_ns(ref) == t
        assert fast.frame_id == ref.header.frame_id == frame
        f, q = ref.wrench.force, ref.wrench.torque
        assert list(fast.floats) == [f.x, f.y, f.z, q.x, q.y, q.z] == v
        data = TS.serialize_cdr(pose_msg(t, (0.1, 0.2, 0.3), frame), "geometry_msgs/msg/PoseStamped")
        fast, ref = fast_decode(bytes(data), 7), pdec(bytes(data))
        assert fast.floats[:3] == (ref.pose.position.x, ref.pose.position.y, ref.pose.position.z) == (0.1, 0.2, 0.3)
        assert fast.frame_id == ref.header.frame_id
        assert fast_decode(bytes(data) + bytes(8), 7) is None  # wrong size: generic decoder
        assert fast_decode(b"\x01" + bytes(data)[1:], 7) is None  # big endian: generic decoder


def test_frame_ids_must_agree_or_be_given(tmp_path):
    recs, _ = synthetic_records(5.0, wrench_frame="ft_sensor")
    bag = write_rosbag(tmp_path / "frames", recs)
    with pytest.raises(HapticlogError, match=r"'ft_sensor' and the pose in 'world'.*pass --sensor-to-tool"):
        convert_bag(bag, WRENCH, POSE)
    res = convert_bag(bag, WRENCH, POSE, wrench_frame="ft_sensor", pose_frame="world")
    assert res.meta["wrench_frame_id"] == "ft_sensor"
    with pytest.raises(HapticlogError, match="is in frame 'ft_sensor', but --wrench-frame says 'tool0'"):
        convert_bag(bag, WRENCH, POSE, wrench_frame="tool0", pose_frame="world")


def test_gap_in_a_stream_is_refused(tmp_path):
    recs, _ = synthetic_records(5.0, seed=11)
    recs = [r for r in recs if not (r[1] == WRENCH and T0 + 2_000 * MS <= r[0] < T0 + 2_300 * MS)]
    with pytest.raises(HapticlogError, match=f"topic {WRENCH} has no message for 0.30"):
        convert_bag(write_rosbag(tmp_path / "gap", recs), WRENCH, POSE)


def test_no_contact_is_refused(tmp_path):
    recs, _ = synthetic_records(5.0, wrench_fn=lambda t: np.zeros((len(t), 6)) + 0.1)
    with pytest.raises(HapticlogError, match="no contact found"):
        convert_bag(write_rosbag(tmp_path / "nocontact", recs), WRENCH, POSE)

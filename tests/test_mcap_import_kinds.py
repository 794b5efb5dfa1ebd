"""MCAP import's time base, kind and robot type as a LeRobot/ROS user meets them (issue 25 item 6), each run as the user types
it (the real `hapticlog` CLI in a subprocess, or in-process for the refusals around it) on real
MCAP files with ROS 2 schemas (mcap_ros2's writer with rosbag2's message definitions, or
hapticlog's own `export mcap`), and each failing before its fix:

* a topic stamped in simulation time, its first header.stamp exactly 0, was refused as having "no
  consistent time base": it imports with header.stamp as its time base (zero stamps that are not
  a clock starting at 0 are still refused);
* a 24 s demonstration without phase marks exited 0 as a 400-frame exploration, 1995 frames cut
  with only a note: a recording that does not fit the kind hapticlog chose (by length, by the
  bag's own metadata, or by the dataset at --root) is refused in one line naming the options;
* imported datasets got `robot_type` "mcap": it is the bag's metadata robot, `--robot-type`, or
  "unknown".
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_refusals import refused, runner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import write_dataset
from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, PHASES, Episode, exploration_phases
from hapticlog.mcap.messages import POSE_MSGDEF, POSE_TYPE, WRENCH_MSGDEF, WRENCH_TYPE
from hapticlog.mcap.write import episode_to_bag
from hapticlog.sponges import GRID

HAPTICLOG = Path(sys.executable).with_name("hapticlog")
T0 = 1_700_000_000_000_000_000  # wall-clock log times, ns
FRAME = 10_000_000  # 10 ms


def hapticlog(*args) -> subprocess.CompletedProcess:
    """`hapticlog ARGS` as a user types it (PYTHONPATH inherited: this checkout's code)."""
    return subprocess.run([str(HAPTICLOG), *map(str, args)], capture_output=True, text=True, timeout=300)


def errors(proc: subprocess.CompletedProcess) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith("hapticlog: error:")]


def info(root: Path) -> dict:
    return json.loads((root / "meta/info.json").read_text())


def _header(t: int) -> dict:
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "world"}


def write_bag(path: Path, stamps, *, contact: int = 50) -> Path:
    """A 100 Hz WrenchStamped + PoseStamped bag as `ros2 bag record -s mcap` writes it (mcap_ros2's
    writer, rosbag2's concatenated message definitions): message i has header.stamp `stamps[i]`
    and log time T0 + i * 10 ms + 1 ms (the recorder's wall clock); |fz| = 8 N from `contact` on."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f, Writer(f) as w:
        wrench = w.register_msgdef(WRENCH_TYPE, WRENCH_MSGDEF)
        pose = w.register_msgdef(POSE_TYPE, POSE_MSGDEF)
        for i, stamp in enumerate(int(s) for s in stamps):
            log = T0 + i * FRAME + 1_000_000
            fz = 0.0 if i < contact else -8.0 - 0.01 * i
            force = {"x": 0.1, "y": 0.02 * np.sin(i / 30), "z": fz}
            w.write_message(
                "/ft_sensor/wrench",
                wrench,
                {"header": _header(stamp), "wrench": {"force": force, "torque": {"x": 0.0, "y": 0.0, "z": 0.01}}},
                log_time=log,
                publish_time=log,
            )
            position = {"x": 0.4 + 0.05 * np.sin(i / 100), "y": 0.0, "z": 0.3 - 1e-4 * i}
            w.write_message(
                "/ee_pose",
                pose,
                {"header": _header(stamp), "pose": {"position": position, "orientation": {"w": 1.0}}},
                log_time=log,
                publish_time=log,
            )
    return path


# -- 1: simulation time from 0 -------------------------------------------------------------------


def test_a_topic_stamped_in_simulation_time_from_0_imports(tmp_path):
    """Gazebo/Isaac with use_sim_time: header.stamp 0, 0.01, 0.02 ... s, logged at wall-clock time.
    Before: "1 of 500 messages on /ft_sensor/wrench have a zero header.stamp, so the topic has no
    consistent time base", exit 2."""
    bag = write_bag(tmp_path / "sim.mcap", np.arange(500) * FRAME)
    root = tmp_path / "ds"
    proc = hapticlog("import", "mcap", bag, "--root", root, "--sponge", "k1-f1")
    assert proc.returncode == 0, proc.stderr
    assert f"imported {bag} as exploration episode 0 (400 frames)" in proc.stdout
    source = HapticDataset.open(root).sponge_records[0]["source"]
    assert source["grid_start_ns"] == 0  # the time base is header.stamp, sim time, not the log time
    assert source["explore_start_frame"] == 50  # the contact, at sim time 0.5 s
    ep = HapticDataset.open(root).episode(0)
    np.testing.assert_allclose(ep.force[:, 2], -8.0 - 0.01 * np.arange(50, 450), rtol=1e-6)


def test_zero_stamps_that_are_no_clock_starting_at_0_are_still_refused(tmp_path):
    stamps = T0 + np.arange(500) * FRAME
    late = stamps.copy()
    late[200] = 0  # one unstamped message among wall-clock stamps
    refused(
        ["import", "mcap", write_bag(tmp_path / "late.mcap", late), "--root", tmp_path / "a", "--sponge", "k1-f1"],
        "1 of 500 messages on /ft_sensor/wrench have a zero header.stamp, so the topic has no consistent time base",
        "1 of them after its first nonzero stamp",
    )
    first = stamps.copy()
    first[0] = 0  # published before the driver had its clock, then wall-clock stamps
    refused(
        ["import", "mcap", write_bag(tmp_path / "first.mcap", first), "--root", tmp_path / "b", "--sponge", "k1-f1"],
        "1 of 500 messages on /ft_sensor/wrench have a zero header.stamp",
        "the first nonzero stamp is 1700000000.010 s, not a clock continuing from 0",
    )
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# -- 2: the kind ---------------------------------------------------------------------------------


def demo_episode(contact: int = 5) -> Episode:
    """A 2400-frame demonstration: no force before `contact` (the approach), ~10 N after."""
    n = DEMO_FRAMES
    t = np.arange(n) / 100
    force = np.zeros((n, 6))
    force[contact:, 2] = -10.0 - np.sin(t[contact:])
    force[:, 0] = 0.3 * np.sin(2 * np.pi * 0.2 * t)
    state = np.stack([0.45 + 0.05 * np.sin(2 * np.pi * 0.25 * t), 0.02 * np.cos(t), 0.30 - 0.002 * t], 1)
    phase = np.concatenate([exploration_phases(), np.full(n - EXPLORATION_FRAMES, PHASES.index("wipe"))])
    return Episode(force, state, state + 1e-3, phase)


@pytest.fixture(scope="module")
def demo24(tmp_path_factory) -> tuple[Path, Episode]:
    """A 24 s demonstration bag without phase marks (hapticlog's writer, no phase topic, no kind in
    its metadata), as a ROS recording is: the contact rule finds the press 5 frames in."""
    ep = demo_episode()
    bag = episode_to_bag(ep, tmp_path_factory.mktemp("bags") / "demo24.mcap", phase_topic=None, start_time_ns=T0)
    return bag, ep


def test_a_24_s_demonstration_is_refused_not_cut_to_an_exploration(demo24, tmp_path):
    """Before: exit 0, "imported ... as exploration episode 0 (400 frames)", and "note: dropped
    1995 frames (19.95 s) after the exploration episode" the only hint."""
    bag, ep = demo24
    root = tmp_path / "ds"
    proc = hapticlog("import", "mcap", bag, "--root", root, "--sponge", "k1-f1")
    assert proc.returncode == 2, proc.stdout
    (line,) = errors(proc)
    for needle in (
        "holds 2395 frames (23.95 s) from the exploration start (first contact (|fz| > 1 N), 0.05 s)",
        "1995 frames (19.95 s) more than an exploration",
        "--kind exploration",
        "--kind demo with --explore-start S",
        "a demonstration fits only with --explore-start 0",
    ):
        assert needle in line, line
    assert not root.exists()
    # the options it names work: the demonstration, every frame ...
    proc = hapticlog("import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--explore-start", "0")
    assert proc.returncode == 0, proc.stderr
    assert "as demo episode 0 (2400 frames)" in proc.stdout
    got = HapticDataset.open(root).episode(0)
    for field in ("force", "state", "action", "phase"):
        np.testing.assert_array_equal(getattr(got, field), getattr(ep, field), err_msg=field)
    # ... or, said explicitly, only the exploration (a kind given is followed, the cut noted)
    proc = hapticlog("import", "mcap", bag, "--root", tmp_path / "ex", "--sponge", "k1-f1", "--kind", "exploration")
    assert proc.returncode == 0, proc.stderr
    assert "as exploration episode 0 (400 frames)" in proc.stdout and "dropped 1995 frames" in proc.stderr


def test_a_demonstration_is_not_cut_to_fit_an_exploration_dataset(demo24, tmp_path):
    """`--kind auto` takes the kind of the dataset at --root; before, a demonstration bag went into
    an exploration dataset cut to 400 frames without a word."""
    bag, _ = demo24
    root = tmp_path / "explorations"
    write_bag(tmp_path / "ex.mcap", T0 + np.arange(500) * FRAME)
    assert (
        runner.invoke(
            app, ["import", "mcap", str(tmp_path / "ex.mcap"), "--root", str(root), "--sponge", "k1-f1"]
        ).exit_code
        == 0
    )
    refused(
        ["import", "mcap", bag, "--root", root, "--sponge", "k1-f1"],
        "1995 frames (19.95 s) more than an exploration",
        "the kind of the dataset at --root (exploration) makes it an exploration",
        "--kind exploration to keep only the 400 exploration frames in this dataset",
        "demo dataset's --root",
    )
    # a demonstration whose phase topic names the wipe, too
    full = episode_to_bag(demo_episode(), tmp_path / "marked.mcap", start_time_ns=T0)
    refused(
        ["import", "mcap", full, "--root", root, "--sponge", "k1-f1"],
        "the recording names a wipe (it is a demonstration)",
        "--kind exploration",
    )
    assert HapticDataset.open(root).num_episodes == 1


def _trimmed(src: Path, out: Path, frames: int) -> Path:
    """`src` with only its first `frames` frames, schemas, channels and metadata kept: what
    `mcap filter --end` or a shorter `ros2 bag play | record` leaves of an exported bag."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        writer = Writer(g)
        writer.start(profile="ros2", library="test")
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        end = None
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            end = message.log_time + frames * FRAME if end is None else end
            if message.log_time >= end:
                break
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], dict(channel.metadata)
                )
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out


def test_a_bag_whose_metadata_names_another_kind_is_refused(tmp_path):
    """An `export mcap --no-phase` demonstration cut to 7 s: its metadata says demo, 2400 frames.
    Before: a note that the metadata does not match, then exit 0 as a 400-frame exploration."""
    src = write_dataset(tmp_path / "src", "demo", [demo_episode(contact=0)], [GRID["k2-f1"]])
    bag = tmp_path / "demo.mcap"
    assert (
        runner.invoke(app, ["export", "mcap", str(src), "--episode", "0", "--out", str(bag), "--no-phase"]).exit_code
        == 0
    )
    cut = _trimmed(bag, tmp_path / "cut.mcap", 700)
    refused(
        ["import", "mcap", cut, "--root", tmp_path / "ds"],
        "the bag's hapticlog metadata says it is a demo episode of 2400 frames, but it holds 700 frames",
        "and --kind auto makes it an exploration",
        "--kind exploration",
        "--kind demo with --explore-start S",
        "too short for a demonstration",
    )
    result = runner.invoke(app, ["import", "mcap", str(cut), "--root", str(tmp_path / "ds"), "--kind", "exploration"])
    assert result.exit_code == 0, (result.output, result.exception)
    assert HapticDataset.open(tmp_path / "ds").episode(0).phase.tolist() == exploration_phases().tolist()


# -- 3: robot_type -------------------------------------------------------------------------------


def test_robot_type_comes_from_the_bag_or_the_option_never_mcap(demo24, tmp_path):
    """Before: every imported dataset's info.json said robot_type "mcap", and --robot-type did not exist."""
    src = write_dataset(tmp_path / "src", "demo", [demo_episode()], [GRID["k1-f1"]], {"robot": "franka_fr3"})
    bag = tmp_path / "fr3.mcap"
    assert hapticlog("export", "mcap", src, "--episode", "0", "--out", bag).returncode == 0
    # the robot travels in the bag's hapticlog metadata, as the sponge does
    proc = hapticlog("import", "mcap", bag, "--root", tmp_path / "back")
    assert proc.returncode == 0, proc.stderr
    assert info(tmp_path / "back")["robot_type"] == "franka_fr3"
    # a ROS bag without it: --robot-type names the robot, else "unknown" (not the file format)
    plain, _ = demo24
    proc = hapticlog(
        "import", "mcap", plain, "--root", tmp_path / "named", "--sponge", "k1-f1", "--explore-start", "0",
        "--robot-type", "koch_follower",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert info(tmp_path / "named")["robot_type"] == "koch_follower"
    proc = hapticlog("import", "mcap", plain, "--root", tmp_path / "anon", "--sponge", "k1-f1", "--explore-start", "0")
    assert proc.returncode == 0, proc.stderr
    assert info(tmp_path / "anon")["robot_type"] == "unknown"


def test_robot_type_refusals(tmp_path):
    src = write_dataset(tmp_path / "src", "demo", [demo_episode()], [GRID["k1-f1"]], {"robot": "franka_fr3"})
    bag = tmp_path / "fr3.mcap"
    assert runner.invoke(app, ["export", "mcap", str(src), "--episode", "0", "--out", str(bag)]).exit_code == 0
    refused(
        ["import", "mcap", bag, "--root", tmp_path / "x", "--robot-type", "franka fr3"],
        "--robot-type 'franka fr3' is not a robot type name",
    )
    # an episode of one robot is not appended to another robot's dataset, unless the option says so
    refused(
        ["import", "mcap", bag, "--root", src, "--robot-type", "koch_follower"],
        "holds episodes of robot_type 'franka_fr3', but --robot-type names 'koch_follower'",
        "--root",
    )
    other = write_dataset(tmp_path / "other", "demo", [demo_episode()], [GRID["k1-f1"]], {"robot": "pybullet_iiwa"})
    refused(
        ["import", "mcap", bag, "--root", other],
        "holds episodes of robot_type 'pybullet_iiwa'",
        "hapticlog metadata names 'franka_fr3'",
        "--robot-type pybullet_iiwa",
    )
    result = runner.invoke(app, ["import", "mcap", str(bag), "--root", str(src)])  # the same robot: appended
    assert result.exit_code == 0, (result.output, result.exception)
    assert HapticDataset.open(src).num_episodes == 2

"""Issue 25 item 6, MCAP import as a LeRobot/ROS user meets it, each finding run as the user types
it (the real `hapticlog` CLI in a subprocess, or in-process for the refusals around it) on real
MCAP files with ROS 2 schemas (mcap_ros2's writer with rosbag2's message definitions, or
hapticlog's own `export mcap`), and each failing before its fix:

* a topic stamped in simulation time, its first header.stamp exactly 0, was refused as having "no
  consistent time base": it imports with header.stamp as its time base (zero stamps that are not
  a clock starting at 0 are still refused).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from cli_refusals import refused

from hapticlog.dataset.reader import HapticDataset
from hapticlog.mcap.messages import POSE_MSGDEF, POSE_TYPE, WRENCH_MSGDEF, WRENCH_TYPE

HAPTICLOG = Path(sys.executable).with_name("hapticlog")
T0 = 1_700_000_000_000_000_000  # wall-clock log times, ns
FRAME = 10_000_000  # 10 ms


def hapticlog(*args) -> subprocess.CompletedProcess:
    """`hapticlog ARGS` as a user types it (PYTHONPATH inherited: this checkout's code)."""
    return subprocess.run([str(HAPTICLOG), *map(str, args)], capture_output=True, text=True, timeout=300)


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

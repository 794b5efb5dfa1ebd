"""MCAP bags in the right frames and exact round trips: `export mcap` then `import mcap` with no
topic flags gives the same episode back; a wrist sensor's wrench, rotating with a tilted tool, is
imported world-aligned (checked against analytic truth, with a bag written here with rosbags,
independently of hapticlog's writer)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import write_dataset
from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, PHASES, Episode, exploration_phases
from hapticlog.sponges import GRID, Sponge

runner = CliRunner()


def _episode(frames: int, seed: int) -> Episode:
    rng = np.random.default_rng(seed)
    phase = exploration_phases()
    if frames > EXPLORATION_FRAMES:
        phase = np.concatenate([phase, np.full(frames - EXPLORATION_FRAMES, PHASES.index("wipe"))])
    force = rng.normal(0, 5, size=(frames, 6))
    force[:, 2] -= 10  # pressing on the sponge
    state = rng.uniform(-0.5, 0.5, size=(frames, 3))
    return Episode(force, state, state + rng.normal(0, 0.01, size=(frames, 3)), phase)


def _invoke(*args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, (result.output, result.exception)
    return result.output


@pytest.mark.parametrize(
    ("kind", "frames", "sponge"),
    [("demo", DEMO_FRAMES, GRID["k2-f3"]), ("exploration", EXPLORATION_FRAMES, Sponge(123.456789, 0.987654321, 0.3))],
)
def test_export_then_import_with_no_flags_is_the_same_episode(tmp_path, kind, frames, sponge):
    from mcap.reader import make_reader

    src = write_dataset(tmp_path / "src", kind, [_episode(frames, 1)], [sponge])
    bag = tmp_path / "ep.mcap"
    _invoke("export", "mcap", str(src), "--episode", "0", "--out", str(bag), "--start-ns", "1700000000000000000")
    _invoke("import", "mcap", str(bag), "--root", str(tmp_path / "back"))
    want, got = HapticDataset.open(src), HapticDataset.open(tmp_path / "back")
    assert got.kind == kind
    a, b = want.episode(0), got.episode(0)
    for field in ("force", "state", "action", "phase"):
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=field)
    assert got.sponges == [sponge]  # the label too, exactly (JSON in the bag's metadata)

    with open(bag, "rb") as f:
        summary = make_reader(f).get_summary()
        f.seek(0)
        (meta,) = list(make_reader(f).iter_metadata())
    assert summary is not None and len(summary.channels) == 4
    for channel in summary.channels.values():
        assert "reliability: 1" in channel.metadata["offered_qos_profiles"], channel.topic
    values = {k: json.loads(v) for k, v in meta.metadata.items()}  # every value is JSON
    assert values["sponge"] == sponge.to_json() and values["episode"] == 0 and values["fps"] == 100


# -- a wrist sensor on a tilted, rotating tool --------------------------------------------------

T0 = 1_700_000_000_000_000_000
YAW_RATE = 0.6  # rad/s about world z
TILT = np.radians(30.0)  # about the tool's x
MOUNT_XYZ = (0.01, -0.02, 0.05)  # the sensor origin in the tool frame, m
MOUNT_EULER = ("zx", (90.0, 10.0))  # the sensor axes in the tool frame


def _tool_rotation(t):
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("z", YAW_RATE * np.asarray(t)[:, None]) * Rotation.from_euler("x", TILT)


def _mount():
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler(MOUNT_EULER[0], MOUNT_EULER[1], degrees=True)


def _truth(t) -> np.ndarray:
    """(N, 6) world wrench, torque about the sensor origin (as every dataset): a press with a slow lateral swing."""
    t = np.asarray(t, dtype=float)
    force = np.stack([1.5 * np.sin(2 * np.pi * 0.3 * t), np.full_like(t, -0.8), -12.0 - 3.0 * np.sin(np.pi * t)], 1)
    torque = np.stack([np.full_like(t, 0.2), -0.1 * np.cos(t), np.full_like(t, 0.05)], 1)
    return np.concatenate([force, torque], axis=1)


def _tilted_bag(path, *, tf_static: bool, seconds: float = 5.0):
    """A rosbag2 MCAP bag written with rosbags (not hapticlog): a 500 Hz wrench in the sensor frame
    `ft_sensor`, computed from `_truth` through the tool's orientation and the mount; a 100 Hz
    pose in `world` stamped 3 ms after the wrench, whose orientation turns at YAW_RATE; and, when
    asked, /tf_static holding tool0 -> ft_sensor."""
    from test_mcap import TS, write_rosbag

    T = TS.types

    def header(t_ns, frame):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame
        )

    V = T["geometry_msgs/msg/Vector3"]
    records = []
    tw = T0 + np.arange(int(seconds * 500)) * 2_000_000
    sw = (tw - T0) / 1e9
    world = _truth(sw)
    r_wt, r_ts = _tool_rotation(sw), _mount()
    f_tool = r_wt.inv().apply(world[:, :3])
    tau_tool = r_wt.inv().apply(world[:, 3:])
    f_s = r_ts.inv().apply(f_tool)
    tau_s = r_ts.inv().apply(tau_tool)
    for t, f, tau in zip(tw, f_s, tau_s, strict=True):
        msg = T["geometry_msgs/msg/WrenchStamped"](
            header=header(int(t), "ft_sensor"),
            wrench=T["geometry_msgs/msg/Wrench"](
                force=V(x=f[0], y=f[1], z=f[2]), torque=V(x=tau[0], y=tau[1], z=tau[2])
            ),
        )
        records.append((int(t), "/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped", msg))
    tp = T0 + 3_000_000 + np.arange(int(seconds * 100) - 1) * 10_000_000
    quats = _tool_rotation((tp - T0) / 1e9).as_quat()
    for t, q in zip(tp, quats, strict=True):
        s = (int(t) - T0) / 1e9
        msg = T["geometry_msgs/msg/PoseStamped"](
            header=header(int(t), "world"),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.5 + 0.05 * np.sin(s), y=0.0, z=0.1),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        records.append((int(t), "/ee_pose", "geometry_msgs/msg/PoseStamped", msg))
    if tf_static:
        mq = _mount().as_quat()
        tf = T["geometry_msgs/msg/TransformStamped"](
            header=header(T0, "tool0"),
            child_frame_id="ft_sensor",
            transform=T["geometry_msgs/msg/Transform"](
                translation=V(x=MOUNT_XYZ[0], y=MOUNT_XYZ[1], z=MOUNT_XYZ[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=mq[0], y=mq[1], z=mq[2], w=mq[3]),
            ),
        )
        records.append((T0, "/tf_static", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=[tf])))
    records.sort(key=lambda r: r[0])
    return write_rosbag(path, records)  # rosbags' rosbag2 writer, as `ros2 bag record -s mcap`


def _errors(root) -> tuple[float, float]:
    """Largest force (N) and torque (N·m) error of the imported episode against the truth."""
    ds = HapticDataset.open(root)
    source = ds.sponge_records[0]["source"]
    e = source["explore_start_frame"]
    t = (source["grid_start_ns"] - T0) / 1e9 + (e + np.arange(len(ds.episode(0)))) / 100
    err = np.abs(ds.episode(0).force - _truth(t))
    return float(err[:, :3].max()), float(err[:, 3:].max())


def test_a_tilted_rotating_sensor_is_imported_world_aligned(tmp_path):
    bag = _tilted_bag(tmp_path / "tf_bag", tf_static=True)
    out = _invoke("import", "mcap", str(bag), "--root", str(tmp_path / "d"), "--sponge", "k1-f1")
    force_err, torque_err = _errors(tmp_path / "d")
    assert force_err < 0.05 and torque_err < 0.005, (force_err, torque_err)
    assert "from /tf_static" in out
    applied = HapticDataset.open(tmp_path / "d").sponge_records[0]["source"]["wrench_to_world"]
    assert applied["from_frame"] == "ft_sensor" and applied["to_frame"] == "world"
    assert applied["mount"]["source"] == "/tf_static" and applied["mount"]["parent"] == "tool0"
    np.testing.assert_allclose(applied["mount"]["xyz"], MOUNT_XYZ)


def test_the_mount_given_on_the_command_line_and_what_is_refused(tmp_path):
    bag = _tilted_bag(tmp_path / "no_tf", tf_static=False)
    # no /tf_static and no mount: refused in one line saying what to pass
    result = runner.invoke(app, ["import", "mcap", str(bag), "--root", str(tmp_path / "x"), "--sponge", "k1-f1"])
    assert result.exit_code != 0 and "pass --sensor-to-tool x,y,z,qx,qy,qz,qw" in str(result.exception)
    mount = ",".join(str(v) for v in (*MOUNT_XYZ, *_mount().as_quat()))
    _invoke("import", "mcap", str(bag), "--root", str(tmp_path / "d"), "--sponge", "k1-f1", "--sensor-to-tool", mount)
    force_err, torque_err = _errors(tmp_path / "d")
    assert force_err < 0.05 and torque_err < 0.005, (force_err, torque_err)
    source = HapticDataset.open(tmp_path / "d").sponge_records[0]["source"]
    assert source["wrench_to_world"]["mount"]["source"] == "--sensor-to-tool"
    # kept as published on request, and then it is not world-aligned (the test can tell)
    _invoke(
        "import", "mcap", str(bag), "--root", str(tmp_path / "raw"), "--sponge", "k1-f1",
        "--wrench-frame", "ft_sensor", "--pose-frame", "world",
    )  # fmt: skip
    assert _errors(tmp_path / "raw")[0] > 1.0
    bad = runner.invoke(
        app,
        [
            "import",
            "mcap",
            str(bag),
            "--root",
            str(tmp_path / "y"),
            "--sponge",
            "k1-f1",
            "--sensor-to-tool",
            "0,0,0,1,1,0,0",
        ],
    )
    assert "is not a unit quaternion" in str(bad.exception)

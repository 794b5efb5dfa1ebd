"""MCAP names and values that are refused in one line (issue 22 item 3): invalid ROS 2 topic names
and frame ids on export and import, two messages under one stamp with different values, pose
orientations that are not unit quaternions. Real bags (rosbags' writer, hapticlog's export) and a
real recorded dataset; nothing is written when a bag is refused."""

from __future__ import annotations

import numpy as np
import pytest
from cli_refusals import refused as _refused
from test_mcap import POSE, T0, WRENCH, T, pose_msg, synthetic_records, wrench_msg, write_rosbag
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.mcap.convert import convert_bag

runner = CliRunner()
POSE_TYPE = "geometry_msgs/msg/PoseStamped"


@pytest.fixture(scope="module")
def exploration(tmp_path_factory):
    from hapticlog.record.recorder import record_exploration

    root = tmp_path_factory.mktemp("ex") / "ex"
    record_exploration(root, 1, seed=0)
    return root


# -- names ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flag", "value", "problem"),
    [
        ("--wrench-topic", "", "it is empty"),
        ("--pose-topic", "/ee pose", "it contains ' '"),
        ("--command-topic", "/ee//command", "it contains '//'"),
        ("--wrench-topic", "/ft_sensor/", "it ends with '/'"),
        ("--pose-topic", "ee_pose", "must start with '/'"),
        ("--wrench-topic", "/ft/6axis", "its token '6axis' starts with a digit"),
        ("--command-topic", "~/cmd", "it contains '~'"),
        ("--frame-id", "", "it is empty"),
        ("--frame-id", "/world", "it starts with '/'"),
        ("--frame-id", "base link", "it contains ' '"),
        ("--frame-id", "3d_frame", "starts with a digit"),
    ],
)
def test_export_refuses_an_invalid_topic_name_or_frame_id(exploration, tmp_path, flag, value, problem):
    out = tmp_path / "ep.mcap"
    kind = "frame id" if flag == "--frame-id" else "topic name"
    _refused(
        ["export", "mcap", exploration, "--episode", 0, "--out", out, flag, value],
        f"{flag} {value!r} is not a valid ROS 2 {kind}: ",
        problem,
    )
    assert not out.exists() and not list(tmp_path.iterdir())


def test_valid_names_export_and_import(exploration, tmp_path):
    out = tmp_path / "ep.mcap"
    args = ["--wrench-topic", "/robot_1/ft/wrench", "--pose-topic", "/robot_1/ee_pose", "--frame-id", "fr3/link0"]
    assert (
        runner.invoke(app, ["export", "mcap", str(exploration), "--episode", "0", "--out", str(out), *args]).exit_code
        == 0
    )
    result = runner.invoke(app, ["import", "mcap", str(out), "--root", str(tmp_path / "d"), *args[:4]])
    assert result.exit_code == 0, result.output


def test_import_refuses_an_empty_or_invalid_frame_id(tmp_path):
    for frame, problem in (("", "it is empty"), ("/world", "starts with '/'"), ("ft sensor", "contains ' '")):
        recs, _ = synthetic_records(5.0, wrench_frame=frame)
        bag = write_rosbag(tmp_path / f"frame{len(list(tmp_path.iterdir()))}", recs)
        root = tmp_path / "d"
        _refused(
            ["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--kind", "exploration"],
            f"the header.frame_id of topic {WRENCH} {frame!r} is not a valid ROS 2 frame id: ",
            problem,
        )
        assert not root.exists()


def test_import_refuses_an_invalid_topic_name(tmp_path):
    recs, _ = synthetic_records(5.0)
    bad = "/ft_sensor//wrench"
    bag = write_rosbag(tmp_path / "bag", [(t, bad if topic == WRENCH else topic, ty, m) for t, topic, ty, m in recs])
    root = tmp_path / "d"
    _refused(
        ["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--wrench-topic", bad],
        f"--wrench-topic {bad!r} is not a valid ROS 2 topic name: it contains '//'",
    )
    _refused(["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--wrench-topic", ""], "it is empty")
    _refused(["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--command-topic", ""], "it is empty")
    assert not root.exists()


# -- duplicate stamps -----------------------------------------------------------------------------


def _with_duplicate(values):
    """A 5 s exploration bag with a second wrench message at the stamp of the 2000th, carrying `values`."""
    recs, tw = synthetic_records(5.0, seed=5)
    stamp = int(tw[2000])
    i = next(i for i, r in enumerate(recs) if r[1] == WRENCH and r[0] == stamp)
    original = recs[i][3].wrench
    same = [
        original.force.x,
        original.force.y,
        original.force.z,
        original.torque.x,
        original.torque.y,
        original.torque.z,
    ]
    recs.insert(i + 1, (stamp + 1, WRENCH, recs[i][2], wrench_msg(stamp, values(same))))
    return recs, stamp


def test_two_messages_with_one_stamp_and_different_values_are_refused(tmp_path):
    recs, stamp = _with_duplicate(lambda v: [v[0], v[1], v[2] - 4.0, *v[3:]])  # 4 N apart
    bag = write_rosbag(tmp_path / "conflict", recs)
    root = tmp_path / "d"
    _refused(
        ["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--kind", "exploration"],
        f"topic {WRENCH} has two messages at header.stamp {stamp} ns with different values",
        "refuses to average them",
    )
    assert not root.exists()


def test_a_repeated_identical_message_is_dropped_with_a_note(tmp_path):
    recs, _ = _with_duplicate(lambda v: v)
    res = convert_bag(write_rosbag(tmp_path / "repeat", recs), WRENCH, POSE, kind="exploration")
    assert any(f"1 messages on {WRENCH} repeated an earlier one" in n and "dropped" in n for n in res.notes)


# -- quaternions ----------------------------------------------------------------------------------


def _pose_with_orientation(t_ns: int, p, q):
    msg = pose_msg(t_ns, p)
    msg.pose.orientation = T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
    return msg


@pytest.mark.parametrize(
    ("q", "norm"),
    [((0.0, 0.0, 0.0, 0.0), "norm 0"), ((0.0, 0.0, 0.0, 2.0), "norm 2"), ((0.0, 0.0, 0.1, 1.0), "norm 1.005")],
)
def test_a_pose_orientation_that_is_not_a_unit_quaternion_is_refused(tmp_path, q, norm):
    """Even with the wrench and the pose in one frame, where the orientation turns nothing: docs/mcap.md
    promises every pose orientation is a unit quaternion."""
    recs, _ = synthetic_records(5.0, seed=6)
    first = next(i for i, r in enumerate(recs) if r[1] == POSE and r[0] > T0 + 1_000_000_000)
    t, topic, kind, msg = recs[first]
    position = msg.pose.position
    recs[first] = (t, topic, kind, _pose_with_orientation(t, (position.x, position.y, position.z), q))
    bag = write_rosbag(tmp_path / "quat", recs)
    root = tmp_path / "d"
    _refused(
        ["import", "mcap", bag, "--root", root, "--sponge", "k1-f1", "--kind", "exploration"],
        f"topic {POSE} has 1 orientations that are not unit quaternions",
        norm,
        f"at header.stamp {t} ns",
        "outside 1 +- 0.001",
    )
    assert not root.exists()


def test_a_unit_quaternion_to_float32_precision_is_accepted(tmp_path):
    recs, _ = synthetic_records(5.0, seed=6)
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)]) * (1 + 5e-4)  # within 1 +- 1e-3
    recs = [
        (t, s, k, _pose_with_orientation(t, (m.pose.position.x, m.pose.position.y, m.pose.position.z), q))
        if k == POSE_TYPE and s == POSE
        else (t, s, k, m)
        for t, s, k, m in recs
    ]
    assert convert_bag(write_rosbag(tmp_path / "ok", recs), WRENCH, POSE, kind="exploration").kind == "exploration"

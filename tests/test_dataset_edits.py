"""Datasets and bags edited by other tools and by hapticlog's own (select, merge, import, LeRobot's
modify_tasks) keep what hapticlog needs (issue 12), each checked with real parts (a PyBullet
recording, MCAP files) and failing before its fix: an `export --no-phase` bag's own metadata
splits it; merge/select keep the recording details the append checks compare; select cannot write
inside its source; an imported bag's torque is about the sensor origin, as every recorded
dataset's; a dataset whose tasks LeRobot rewrote says how to recover; one-sponge options do not
suggest 'all'."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import write_dataset
from hapticlog.errors import HapticlogError
from hapticlog.record.demos import record_demos
from hapticlog.record.recorder import record_exploration
from hapticlog.sponges import GRID, parse_sponges

runner = CliRunner()


def _refused(args: list[str]) -> str:
    """The one-line refusal of a hapticlog command."""
    result = runner.invoke(app, args)
    assert isinstance(result.exception, HapticlogError), (args, result.output, result.exception)
    return str(result.exception)


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.output


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One real simulated demonstration (PyBullet, seed 0): recording details seed, robot, table height."""
    root = tmp_path_factory.mktemp("demo") / "d"
    record_demos(root, [GRID["k1-f1"]], seed=0)
    return root


# -- 6: `export mcap --no-phase` then `import mcap` keeps the episode ---------------------------


def test_a_bag_without_phase_topic_is_split_by_its_hapticlog_metadata(demo, tmp_path):
    bag = tmp_path / "demo.mcap"
    _ok(["export", "mcap", str(demo), "--episode", "0", "--out", str(bag), "--no-phase"])
    out = _ok(["import", "mcap", str(bag), "--root", str(tmp_path / "back")])
    assert "as demo episode 0 (2400 frames)" in out
    back, ref = HapticDataset.open(tmp_path / "back"), HapticDataset.open(demo)
    assert back.kind == "demo"
    a, b = back.episode(0), ref.episode(0)
    for field in ("force", "state", "action", "phase"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert back.sponges[0] == ref.sponges[0]
    source = back.sponge_records[0]["source"]
    assert source["explore_start_frame"] == 0 and source["wipe_start_frame"] == 400
    assert source["explore_start_rule"].startswith("bag's hapticlog metadata (kind demo, 2400 frames)")
    # --ignore-phase-topic still means the contact rule, metadata or not
    _ok(["import", "mcap", str(bag), "--root", str(tmp_path / "c"), "--ignore-phase-topic", "--kind", "exploration"])
    rule = HapticDataset.open(tmp_path / "c").sponge_records[0]["source"]["explore_start_rule"]
    assert rule.startswith("first contact"), rule


# -- 8: merge and select keep the recording details; appends are checked against them --------


def test_select_and_merge_keep_the_recording_details_the_appends_check(demo, tmp_path):
    picked = tmp_path / "picked"
    assert "selected 1 episode of" in _ok(["dataset", "select", str(demo), "--out", str(picked), "--episodes", "0"])
    source = json.loads((demo / "meta/hapticlog.json").read_text())["recording"]
    kept = json.loads((picked / "meta/hapticlog.json").read_text())["recording"]
    for key in ("seed", "robot", "table_height"):
        assert kept[key] == source[key], key
    assert kept["selected_from"] == str(demo) and kept["episodes"] == [0]
    # an append with another seed is refused as on the source (it was silently accepted)
    with pytest.raises(HapticlogError, match="recorded with --seed 0, not 3"):
        record_demos(picked, [GRID["k2-f2"]], seed=3)
    assert HapticDataset.open(picked).num_episodes == 1

    # merged: agreed details kept, a differing seed kept per source (so appends still compare)
    other = write_dataset(
        tmp_path / "other",
        "demo",
        [HapticDataset.open(demo).episode(0)],
        [GRID["k2-f2"]],
        extra_meta={**source, "seed": 5},
    )
    merged = tmp_path / "merged"
    assert "merged 2 episodes" in _ok(["dataset", "merge", str(demo), str(other), "--out", str(merged)])
    rec = json.loads((merged / "meta/hapticlog.json").read_text())["recording"]
    assert rec["seed"] == [0, 5] and rec["table_height"] == source["table_height"] and rec["robot"] == source["robot"]
    with pytest.raises(HapticlogError, match=r"recorded with --seed \[0, 5\], not 0"):
        record_demos(merged, [GRID["k3-f3"]], seed=0)

    # another table: refused in one line, nothing written
    tall = write_dataset(
        tmp_path / "tall", "demo", [HapticDataset.open(demo).episode(0)], [GRID["k2-f2"]],
        extra_meta={**source, "table_height": source["table_height"] + 0.1},
    )  # fmt: skip
    message = _refused(["dataset", "merge", str(demo), str(tall), "--out", str(tmp_path / "n")])
    assert "table_height" in message and "one set-up" in message
    assert not (tmp_path / "n").exists()


def test_resuming_a_selected_exploration_is_refused(tmp_path):
    record_exploration(tmp_path / "e", 2, seed=4)
    _ok(["dataset", "select", str(tmp_path / "e"), "--out", str(tmp_path / "s"), "--episodes", "1"])
    assert json.loads((tmp_path / "s/meta/hapticlog.json").read_text())["recording"]["seed"] == 4
    # its one episode is seed 4's episode 1, so continuing "seed 4" would record episode 1 again
    with pytest.raises(HapticlogError, match="made by `hapticlog dataset select`"):
        record_exploration(tmp_path / "s", 3, seed=4, resume=True)
    assert HapticDataset.open(tmp_path / "s").num_episodes == 1


# -- 9: select/merge never write inside a dataset -----------------------------------------------


@pytest.mark.parametrize("where", ["meta/x", "data/chunk-000/x", "x"])
def test_select_out_inside_its_source_is_refused(demo, where):
    before = sorted(p.relative_to(demo) for p in demo.rglob("*"))
    message = _refused(["dataset", "select", str(demo), "--out", str(demo / where), "--episodes", "0"])
    assert "inside the dataset" in message and str(demo) in message
    assert sorted(p.relative_to(demo) for p in demo.rglob("*")) == before  # not even a staging folder


def test_merge_out_inside_a_source_is_refused(demo):
    message = _refused(["dataset", "merge", str(demo), str(demo), "--out", str(demo / "meta/m")])
    assert "inside the dataset" in message
    assert not (demo / "meta/m").exists()


# -- 10: an imported bag's torque is about the sensor origin, as the recorded datasets' ---------


def _static_tool_bag(path, force_world, tilt_deg: float, lever: float):
    """A rosbags-written bag (not hapticlog's writer): a tool tilted `tilt_deg` about x, the F/T
    sensor `lever` m up the tool axis from the tool point (as the sim's flange face is above the
    sponge face), turned 90° about z, pressed with `force_world` at the tool point. The sensor
    publishes in its own frame the force and the torque about its own origin."""
    from scipy.spatial.transform import Rotation
    from test_mcap import TS, write_rosbag

    T = TS.types
    V = T["geometry_msgs/msg/Vector3"]
    t0 = 1_700_000_000_000_000_000
    r_wt = Rotation.from_euler("x", tilt_deg, degrees=True)
    r_ts = Rotation.from_euler("z", 90, degrees=True)
    mount = np.array([0.0, 0.0, lever])
    f_w = np.asarray(force_world, dtype=float)
    tau_w = np.cross(r_wt.apply(-mount), f_w)  # the force acts at the tool point, -lever from the sensor
    f_s, tau_s = (r_wt * r_ts).inv().apply(f_w), (r_wt * r_ts).inv().apply(tau_w)
    q = r_wt.as_quat()

    def header(t, frame):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=frame
        )

    records = []
    for i in range(500):
        t = t0 + i * 10_000_000
        wrench = T["geometry_msgs/msg/Wrench"](force=V(*f_s), torque=V(*tau_s))
        records.append((t, "/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped", T["geometry_msgs/msg/WrenchStamped"](header=header(t, "ft_sensor"), wrench=wrench)))  # fmt: skip
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.5, y=0.0, z=0.1),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        records.append((t, "/ee_pose", "geometry_msgs/msg/PoseStamped", T["geometry_msgs/msg/PoseStamped"](header=header(t, "world"), pose=pose)))  # fmt: skip
    mq = r_ts.as_quat()
    tf = T["geometry_msgs/msg/TransformStamped"](
        header=header(t0, "tool0"),
        child_frame_id="ft_sensor",
        transform=T["geometry_msgs/msg/Transform"](
            translation=V(*mount), rotation=T["geometry_msgs/msg/Quaternion"](x=mq[0], y=mq[1], z=mq[2], w=mq[3])
        ),
    )
    records.append((t0, "/tf_static", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=[tf])))
    records.sort(key=lambda r: r[0])
    return write_rosbag(path, records), tau_w


def test_imported_torque_is_about_the_sensor_origin_like_the_sims(tmp_path):
    from hapticlog.robots.sim.model import SPONGE_SIZE

    force = (-3.0, 1.0, 12.0)  # friction against +x sliding plus a press, at the sponge face
    bag, tau_sensor = _static_tool_bag(tmp_path / "bag", force, tilt_deg=20.0, lever=SPONGE_SIZE[2])
    _ok(["import", "mcap", str(bag), "--root", str(tmp_path / "d"), "--sponge", "k1-f1", "--kind", "exploration"])
    ds = HapticDataset.open(tmp_path / "d")
    wrench = ds.episode(0).force
    np.testing.assert_allclose(wrench[:, :3], np.broadcast_to(force, (len(wrench), 3)), atol=1e-4)
    # the sim's convention: a friction fx at the sponge face, 4 cm below the sensor, is a torque
    # ty = -h fx about it (docs/simulation.md); before the fix the import moved the torque to the
    # tool point, where this force has none
    np.testing.assert_allclose(wrench[:, 3:], np.broadcast_to(tau_sensor, (len(wrench), 3)), atol=1e-4)
    assert np.abs(tau_sensor).max() > 0.1
    assert ds.sponge_records[0]["source"]["wrench_to_world"]["torque_about"] == "sensor origin"


# -- 11: tasks rewritten in place by lerobot-edit-dataset modify_tasks ---------------------------


def test_a_dataset_whose_tasks_lerobot_rewrote_says_how_to_recover(demo, tmp_path):
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_tools import modify_tasks

    copy = tmp_path / "edited"
    shutil.copytree(demo, copy)
    modify_tasks(LeRobotDataset("local/edited", root=copy), new_task="wipe the table")  # in place, as the CLI
    message = _refused(["dataset", "info", str(copy)])
    assert "unknown task 'wipe the table'" in message
    assert "modify_tasks" in message and "backup" in message and "\n" not in message


# -- 12: messages ---------------------------------------------------------------------------------


def test_one_sponge_options_do_not_suggest_all_and_out_is_named(demo, tmp_path):
    bag = tmp_path / "b.mcap"
    _ok(["export", "mcap", str(demo), "--episode", "0", "--out", str(bag)])
    typo = _refused(["import", "mcap", str(bag), "--root", str(tmp_path / "x"), "--sponge", "k9"])
    assert "unknown sponge 'k9'" in typo and "'all'" not in typo
    every = _refused(["import", "mcap", str(bag), "--root", str(tmp_path / "x"), "--sponge", "all"])
    assert "unknown sponge 'all'" in every and "'all'" not in every.replace("unknown sponge 'all'", "")
    with pytest.raises(HapticlogError, match="'all'"):  # a list of sponges may be 'all'
        parse_sponges("k9")
    existing = _refused(["dataset", "select", str(demo), "--out", str(demo.parent), "--episodes", "0"])
    assert "choose a new --out" in existing

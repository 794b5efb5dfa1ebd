"""Issue 15 items 9-10: bad input is refused with one line before anything is recorded or written.

Real MCAP files (rosbags' writer and hapticlog's own), real PyBullet demonstrations, real datasets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from cli_refusals import refused
from test_mcap import (
    CMD,
    MS,
    POSE,
    T0,
    WRENCH,
    make_episode,
    synthetic_records,
    true_wrench,
    wrench_msg,
    write_rosbag,
)
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.errors import HapticlogError
from hapticlog.mcap.convert import convert_bag
from hapticlog.mcap.messages import FRAME_NS, MAX_STAMP_NS
from hapticlog.mcap.read import read_bag
from hapticlog.mcap.resample import resample
from hapticlog.mcap.write import episode_to_bag

runner = CliRunner()


# -- sponge lists ---------------------------------------------------------------------------------


def test_a_sponge_listed_twice_is_refused(tmp_path):
    from hapticlog.sponges import parse_sponges

    with pytest.raises(HapticlogError, match="'k1-f1' is listed twice"):
        parse_sponges("k1-f1,k2-f2,k1-f1")
    with pytest.raises(HapticlogError, match="listed twice"):
        parse_sponges("k=300:mu=1.5, k=300:mu=1.5")
    with pytest.raises(HapticlogError, match="'k1-f1' is listed twice"):  # the grid sponge by its values and name
        parse_sponges("k1-f1,k=100:mu=0.4:name=k1-f1")
    assert [s.name for s in parse_sponges("k1-f1,k1-f2")] == ["k1-f1", "k1-f2"]
    # train lfd would count the one k1-f1 demonstration twice; record demo would record it twice
    refused(
        [
            "train",
            "lfd",
            "--demos",
            str(tmp_path / "d"),
            "--train-sponges",
            "k1-f1,k1-f1",
            "--no-pretrain",
            "--out",
            str(tmp_path / "o"),
        ],
        "listed twice",
    )
    refused(["record", "demo", "--root", str(tmp_path / "r"), "--sponges", "k1-f1,k1-f1"], "listed twice")
    assert not (tmp_path / "r").exists() and not (tmp_path / "o").exists()


# -- import mcap ----------------------------------------------------------------------------------


def test_a_clock_step_back_is_refused_not_averaged(tmp_path):
    """From 2 s on, the wrench driver's clock runs 0.5 s behind: sorting would interleave the
    stepped-back half second with the one already recorded and average them."""
    recs, _ = synthetic_records(6.0, seed=3)

    def stepped(r):
        if r[1] != WRENCH or r[0] < T0 + 2000 * MS:
            return r
        return (r[0], WRENCH, r[2], wrench_msg(r[0] - 500 * MS, true_wrench(np.array([(r[0] - T0) / 1e9]))[0]))

    bag = write_rosbag(tmp_path / "step", [stepped(r) for r in recs])
    with pytest.raises(
        HapticlogError, match=rf"topic {WRENCH} steps back in time by 0\.49\d s at header\.stamp 1700000001\d+ ns"
    ) as err:
        convert_bag(bag, WRENCH, POSE, kind="exploration")
    assert "\n" not in str(err.value)
    # late arrivals within one frame are still just sorted (test_mcap's reordering test covers more)
    recs[100], recs[101] = (recs[100][0], *recs[101][1:]), (recs[101][0], *recs[100][1:])
    assert convert_bag(write_rosbag(tmp_path / "late", recs), WRENCH, POSE, kind="exploration").kind == "exploration"


@pytest.mark.parametrize("spike", [1e30, 1e39])
def test_an_implausible_wrench_is_refused(tmp_path, spike):
    """1e30 N poisons training statistics; 1e39 N is finite in float64 but inf in the float32 dataset."""
    recs, tw = synthetic_records(5.0, seed=4)
    i = next(i for i, r in enumerate(recs) if r[1] == WRENCH and r[0] == tw[2000])
    recs[i] = (recs[i][0], WRENCH, recs[i][2], wrench_msg(int(tw[2000]), [0.0, 0.0, -spike, 0.0, 0.0, 0.0]))
    bag = write_rosbag(tmp_path / "spike", recs)
    root = tmp_path / "ds"
    refused(
        ["import", "mcap", str(bag), "--root", str(root), "--sponge", "k2-f1"],
        f"topic {WRENCH} has forces up to {spike:.4g} N",
        f"at header.stamp {tw[2000]} ns",
        "more than 10000 N",
    )
    assert not root.exists(), "nothing was written"
    # the same spike on a torque axis
    recs[i] = (recs[i][0], WRENCH, recs[i][2], wrench_msg(int(tw[2000]), [0.0, 0.0, -5.0, 0.0, spike, 0.0]))
    with pytest.raises(HapticlogError, match=r"has torques up to .* more than 1000 N·m"):
        convert_bag(write_rosbag(tmp_path / "torque", recs), WRENCH, POSE)


def test_a_wrench_within_a_real_sensors_range_is_kept(tmp_path):
    """900 N (an ATI Axia80's rated Fz) and 30 N·m (a Robotiq FT 300's torque range) are readings."""
    recs, tw = synthetic_records(5.0, seed=4)
    i = next(i for i, r in enumerate(recs) if r[1] == WRENCH and r[0] == tw[2000])
    recs[i] = (recs[i][0], WRENCH, recs[i][2], wrench_msg(int(tw[2000]), [0.0, 0.0, -900.0, 30.0, 0.0, 0.0]))
    res = convert_bag(write_rosbag(tmp_path / "big", recs), WRENCH, POSE, kind="exploration")
    assert np.abs(res.episode.force[:, 2]).max() > 50  # the tent mean spreads the one 1 kHz sample


@pytest.mark.parametrize("gap", ["nan", "inf", "0", "-0.1", "5"])
def test_max_gap_must_be_a_positive_finite_number_of_seconds(tmp_path, gap):
    bag = episode_to_bag(make_episode(400), tmp_path / "ep.mcap", start_time_ns=T0)
    refused(
        ["import", "mcap", str(bag), "--root", str(tmp_path / "ds"), "--sponge", "k2-f1", "--max-gap", gap],
        "--max-gap must be a number of seconds in (0, 4]",
    )
    with pytest.raises(HapticlogError, match="--max-gap"):
        resample(read_bag(bag), max_gap=float(gap))
    assert not (tmp_path / "ds").exists()


# -- export mcap ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def one_demo_dataset(tmp_path_factory) -> Path:
    from hapticlog.dataset.writer import write_dataset
    from hapticlog.sponges import GRID

    root = tmp_path_factory.mktemp("export") / "ds"
    return write_dataset(root, "demo", [make_episode(seed=5)], [GRID["k2-f1"]])


@pytest.mark.parametrize(
    "start, needle",
    [
        ("3e18", "out of range"),  # an int64, but the last frame's seconds overflow a ROS 2 stamp's int32
        ("2147483647000000000", "out of range"),  # frame 0 fits, frame 2399 (24 s later) does not
        ("1.5", "whole number of nanoseconds"),
        ("1e400", "out of range"),
        ("nan", "whole number of nanoseconds"),
        ("12abc", "whole number of nanoseconds"),
        ("0", "positive"),
        ("-5", "positive"),
    ],
)
def test_export_start_ns_must_fit_a_ros_stamp(one_demo_dataset, tmp_path, start, needle):
    out = tmp_path / "x.mcap"
    refused(
        ["export", "mcap", str(one_demo_dataset), "--episode", "0", "--out", str(out), f"--start-ns={start}"],
        "--start-ns",
        needle,
    )
    assert not out.exists() and not list(tmp_path.iterdir())


def test_export_start_ns_in_exponent_notation_is_exact(one_demo_dataset, tmp_path):
    out = tmp_path / "x.mcap"
    result = runner.invoke(
        app, ["export", "mcap", str(one_demo_dataset), "--episode", "0", "--out", str(out), "--start-ns", "1.7e18"]
    )
    assert result.exit_code == 0, result.output
    back = convert_bag(out, command_topic=CMD)
    assert back.meta["grid_start_ns"] == 1_700_000_000_000_000_000
    last = MAX_STAMP_NS - (2400 - 1) * FRAME_NS  # the latest start whose last frame fits
    assert episode_to_bag(make_episode(seed=5), tmp_path / "late.mcap", start_time_ns=last).exists()
    assert math.isclose(MAX_STAMP_NS / 1e9, 2**31, rel_tol=1e-9)


# -- record demo: one demonstration per sponge, --resume -------------------------------------------


def test_record_demo_resume_after_an_interrupt_equals_an_unbroken_run(tmp_path):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import record_demos
    from hapticlog.sponges import GRID

    two = [GRID["k1-f1"], GRID["k2-f2"]]
    unbroken = HapticDataset.open(record_demos(tmp_path / "unbroken", two, 0).root)

    def interrupt(index, episode, sponge):  # Ctrl-C right after the first demonstration is committed
        raise KeyboardInterrupt

    root = tmp_path / "demos"
    summary = record_demos(root, two, 0, on_episode=interrupt)
    assert summary.interrupted and summary.recorded == 1 and "continue with --resume" in summary.line()
    args = ["record", "demo", "--root", str(root), "--sponges", "k1-f1,k2-f2"]
    # a plain rerun would record k1-f1 a second time: refused, nothing recorded
    refused(args, f"{root} already holds a demonstration of k1-f1", "--resume", "another --root")
    assert HapticDataset.open(root).num_episodes == 1
    result = runner.invoke(app, [*args, "--resume"])
    assert result.exit_code == 0, result.output
    assert "recorded: 1 episodes" in result.output and "skipped, already recorded: k1-f1" in result.output
    resumed = HapticDataset.open(root)
    assert [s.name for s in resumed.sponges] == ["k1-f1", "k2-f2"]
    for i in range(2):  # the same demonstrations, variability seeds included, as one unbroken run
        np.testing.assert_array_equal(resumed.episode(i).force, unbroken.episode(i).force)
        np.testing.assert_array_equal(resumed.episode(i).state, unbroken.episode(i).state)
    assert resumed.sponge_records[1]["demonstrator"] == unbroken.sponge_records[1]["demonstrator"]
    result = runner.invoke(app, [*args, "--resume"])
    assert result.exit_code == 0 and "recorded: 0 episodes" in result.output
    # --resume (or appending) with other settings would mix two recordings
    refused([*args, "--resume", "--seed", "1"], "recorded with --seed 0, not 1")
    refused(
        ["record", "demo", "--root", str(root), "--sponges", "k3-f3", "--demonstrator-option", "radius=0.04"],
        "recorded with --demonstrator-option radius=0.05, not 0.04",
    )
    refused(["record", "demo", "--root", str(tmp_path / "none"), "--sponges", "k3-f3", "--resume"], "no dataset at")
    assert HapticDataset.open(root).num_episodes == 2 and not (tmp_path / "none").exists()


# -- --robot-option / --demonstrator-option ---------------------------------------------------------


_ROBOT = "--robot-option"
_DEMONSTRATOR = "--demonstrator-option"


@pytest.mark.parametrize(
    "flag, option, needle",
    [
        (_ROBOT, "physics_hz=1.5", "--robot-option physics_hz=1.5: expected int"),
        (_ROBOT, "physics_hz=-5", "physics_hz=-5 must be an integer multiple of 100"),
        (_ROBOT, "stiffness=nan", "--robot-option stiffness=nan: expected a finite number"),
        (_ROBOT, "stiffness=5000", "stiffness=5000.0 is outside the supported range"),
        (
            _ROBOT,
            "wheels=4",
            "--robot-option wheels: robot 'sim' has no option 'wheels'; its options are gui, physics_hz, table_height, stiffness",
        ),
        (_ROBOT, "gui", "--robot-option: expected key=value"),
        # off the table: checked against hapticlog.workspace before anything is recorded
        (
            _DEMONSTRATOR,
            "radius=0.3",
            "radius=0.3: expected at most 0.194 m: the wiping circle centred at (0.550, 0.000) m "
            "would take the sponge off the table (x in [0.30, 0.90] m, y in [-0.40, 0.40] m)",
        ),
        (
            _DEMONSTRATOR,
            "centre=[0.95, 0.0]",
            "centre=(0.95, 0.0): expected a point where the sponge fits on the table",
        ),
        (_DEMONSTRATOR, "period=0.5", "period=0.5: expected a circle no faster than 0.25 m/s"),
        (_DEMONSTRATOR, "radius=nan", "--demonstrator-option radius=nan: expected a finite number"),
        (_DEMONSTRATOR, "radius=abc", "--demonstrator-option radius=abc: expected float"),
        (_DEMONSTRATOR, "period=0", "period=0.0: expected a number in (0, 60] s"),
        (_DEMONSTRATOR, "radius_jitter=1", "radius_jitter=1.0: expected a number in [0, 1)"),
        (_DEMONSTRATOR, "f_max=1000", "f_max=1000.0: expected a number in (0, 60] N"),
        (_DEMONSTRATOR, "radius=2", "radius=2.0: expected a number in (0, 0.4] m (no larger circle fits on the table)"),
        (_DEMONSTRATOR, "clockwise=maybe", "--demonstrator-option clockwise=maybe: expected bool"),
        (_DEMONSTRATOR, "centre=[0.6]", "--demonstrator-option centre=[0.6]: expected 2 numbers separated by commas"),
        (
            _DEMONSTRATOR,
            "bogus=1",
            "--demonstrator-option bogus: the demonstrator has no option 'bogus'; its options are radius",
        ),
        (_DEMONSTRATOR, "seed=3", "--demonstrator-option seed: each episode's seed derives from --seed"),
    ],
)
def test_bad_options_are_one_line_and_record_nothing(tmp_path, flag, option, needle):
    root = tmp_path / "d"
    refused(["record", "demo", "--root", str(root), "--sponges", "k1-f1", flag, option], needle)
    assert not root.exists(), "nothing recorded"


def test_a_robot_option_is_decoded_to_its_type():
    from hapticlog.robots.factory import make_robot_from_spec

    # `gui=maybe` was a truthy string: PyBullet then waited for a display that is not there
    with pytest.raises(HapticlogError, match="--robot-option gui=maybe: expected bool"):
        make_robot_from_spec("sim", {"gui": "maybe"})
    arm = make_robot_from_spec("sim", {"gui": "false", "physics_hz": "600", "stiffness": "250"})
    assert arm.config.gui is False and arm.config.physics_hz == 600 and arm.config.stiffness == 250.0


def test_a_wiping_circle_on_the_table_is_recorded_where_asked(tmp_path):
    from hapticlog.dataset.reader import HapticDataset

    root = tmp_path / "d"
    result = runner.invoke(
        app,
        [
            "record",
            "demo",
            "--root",
            str(root),
            "--sponges",
            "k2-f1",
            "--demonstrator-option",
            "centre=[0.6, 0.05]",
            "--demonstrator-option",
            "radius=0.04",
        ],
    )
    assert result.exit_code == 0, result.output
    ds = HapticDataset.open(root)
    xy = ds.episode(0).state[1200:, :2].astype(float)  # steady circling, after the ramp-in
    np.testing.assert_allclose(xy.mean(axis=0), [0.6, 0.05], atol=0.01)
    assert np.linalg.norm(xy - [0.6, 0.05], axis=1).mean() == pytest.approx(0.04, rel=0.15)
    assert ds.sponge_records[0]["demonstrator"]["centre"] == [0.6, 0.05]

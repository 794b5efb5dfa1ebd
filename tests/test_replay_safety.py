"""Issue 15 items 2, 3, 6 and the headless half of 10: the whole plan is checked before the arm
moves, safety limits are capped at the robot's hard limits, `--rrd` never overwrites what is not a
Rerun recording, and commands needing a screen refuse at once without one.

Real parts: a recorded demo dataset (LeRobot v3.0), the PyBullet arm, real .rrd files."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import Episode
from hapticlog.errors import HapticlogError
from hapticlog.record.demos import record_demos
from hapticlog.replay.player import replay_dataset, replay_motion
from hapticlog.replay.safety import SafetyError, SafetyLimits
from hapticlog.robots.pybullet_iiwa import PyBulletIiwa

runner = CliRunner()


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos") / "d"
    record_demos(root, [_grid("k2-f2")], seed=0)
    return root


@pytest.fixture(scope="module")
def jumped(demos, tmp_path_factory):
    """The demo with its wipe jumping 0.5 m in +x from frame 1400 (wipe frame 1000) on."""
    src = HapticDataset.open(demos)
    ep, sponge = src.episode(0), src.sponges[0]
    state = ep.state.copy()
    state[1400:, 0] += 0.5
    ep = Episode(ep.force, state, ep.action, ep.phase)
    root = tmp_path_factory.mktemp("jumped") / "d"
    with HapticDatasetWriter.create(root, "demo", recording=src.meta.get("recording")) as writer:
        writer.add_episode(ep, sponge)
    return root


def _grid(name):
    from hapticlog.sponges import GRID

    return GRID[name]


class CountingArm:
    """The real simulated arm, counting the commands it is sent."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.commands = 0

    def send_action(self, action):
        self.commands += 1
        return self.robot.send_action(action)

    def __getattr__(self, name):
        return getattr(self.robot, name)


def _joint_state(robot) -> list:
    import pybullet as p

    s = robot.scene
    return [p.getJointState(s.robot, j, physicsClientId=s.client)[:2] for j in range(7)]


# -- item 2: the whole plan before the arm moves ------------------------------------------------


def test_dataset_with_a_jump_refused_before_the_exploration_moves_the_arm(robot, jumped):
    robot.reset_to_home()
    before = _joint_state(robot)
    arm = CountingArm(robot)
    with pytest.raises(SafetyError, match=r"leaves the workspace box at frame 1000: x = 1\.0\d+ m"):
        replay_dataset(arm, jumped, 0)
    assert arm.commands == 0  # before the fix: the 443 commands of the exploration
    assert _joint_state(robot) == before  # bit-identical


def test_cli_dataset_with_a_jump_sends_no_command(jumped, monkeypatch):
    sent = []
    real = PyBulletIiwa.send_action
    monkeypatch.setattr(PyBulletIiwa, "send_action", lambda self, a: sent.append(a) or real(self, a))
    result = runner.invoke(app, ["replay", "--dataset", str(jumped)])
    assert isinstance(result.exception, SafetyError), result.output
    assert "leaves the workspace box at frame 1000" in str(result.exception)
    assert sent == []


# -- item 3: limits capped at the robot's hard limits -----------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "field"),
    [
        ("--max-speed", "1e6", "max_speed"),
        ("--max-acceleration", "1e9", "max_acceleration"),
        ("--max-force", "1e12", "max_force"),
    ],
)
def test_cli_limits_above_the_robots_hard_limits_refused(demos, option, value, field):
    result = runner.invoke(app, ["replay", "--dataset", str(demos), "--dry-run", option, value])
    assert isinstance(result.exception, SafetyError), result.output
    msg = str(result.exception)
    assert f"safety limit {field} = " in msg and "above the robot's hard limit" in msg and "\n" not in msg


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-1"])
def test_cli_non_positive_or_non_finite_limits_refused(demos, value):
    """A guard (these were refused before the ceiling too): the ceiling check must not let them by."""
    result = runner.invoke(app, ["replay", "--dataset", str(demos), "--dry-run", "--max-speed", value])
    assert isinstance(result.exception, SafetyError), result.output
    assert "safety limit max_speed must be" in str(result.exception)


def test_a_30_m_per_s_plan_with_huge_limits_is_refused_and_the_arm_stays(robot):
    robot.reset_to_home()
    home = robot.home_position
    before = _joint_state(robot)
    motion = home + np.linspace(0, 1, 5)[:, None] * [0.0, 0.3, 0.0]  # 7.5 cm per frame: 7.5 m/s
    limits = SafetyLimits.for_table(robot.table_height, max_speed=1e6, max_acceleration=1e9)
    with pytest.raises(SafetyError, match="max_speed = 1e\\+06 m/s is above the robot's hard limit of 2 m/s"):
        replay_motion(robot, motion, limits)
    assert _joint_state(robot) == before


def test_table_height_disagreeing_with_the_robots_is_refused(robot, demos):
    robot.reset_to_home()
    before = _joint_state(robot)
    with pytest.raises(SafetyError, match=r"table height 0\.1 m disagrees with the robot's own table height 0\.2 m"):
        replay_motion(robot, [robot.home_position], SafetyLimits.for_table(0.1))
    assert _joint_state(robot) == before
    result = runner.invoke(app, ["replay", "--dataset", str(demos), "--table-height", "0.1"])
    assert isinstance(result.exception, SafetyError) and "disagrees" in str(result.exception)


def test_declared_iiwa_limits_are_below_what_its_joints_allow_anywhere_in_the_box():
    """Recompute the ceiling: sum_i joint_limit_i * |J_i(q)| at IK solutions over the default box."""
    import pybullet as p

    from hapticlog.robots.sim.arm import IIWA_HARD_LIMITS, IIWA_JOINT_ACCELERATION_RAD_S2, IIWA_JOINT_SPEED_DEG_S
    from hapticlog.robots.sim.model import N_ARM_JOINTS, TCP_LINK, load_robot
    from hapticlog.robots.sim.scene import DOWN

    c = p.connect(p.DIRECT)
    try:
        arm = load_robot(c)
        limits = SafetyLimits.for_table(0.2)
        speed_bounds, acc_bounds = [], []
        w, a = np.deg2rad(IIWA_JOINT_SPEED_DEG_S), np.asarray(IIWA_JOINT_ACCELERATION_RAD_S2)
        axes = [np.linspace(lo, hi, 3) for lo, hi in zip(limits.box_min, limits.box_max, strict=True)]
        for target in itertools.product(*axes):
            for _ in range(20):
                q = p.calculateInverseKinematics(arm, TCP_LINK, target, DOWN, maxNumIterations=200, physicsClientId=c)[
                    :N_ARM_JOINTS
                ]
                for j in range(N_ARM_JOINTS):
                    p.resetJointState(arm, j, q[j], physicsClientId=c)
            reached = p.getLinkState(arm, TCP_LINK, computeForwardKinematics=True, physicsClientId=c)[4]
            if np.linalg.norm(np.subtract(reached, target)) > 1e-3:
                continue  # out of the arm's reach with the sponge face down
            jac = np.asarray(
                p.calculateJacobian(arm, TCP_LINK, [0, 0, 0], list(q), [0.0] * 7, [0.0] * 7, physicsClientId=c)[0]
            )
            col = np.linalg.norm(jac, axis=0)
            speed_bounds.append(col @ w)
            acc_bounds.append(col @ a)
    finally:
        p.disconnect(c)
    assert len(speed_bounds) >= 10
    # at or below what the joints allow everywhere, but not arbitrarily far below it
    assert IIWA_HARD_LIMITS.max_speed <= min(speed_bounds) < 1.5 * IIWA_HARD_LIMITS.max_speed
    assert IIWA_HARD_LIMITS.max_acceleration <= min(acc_bounds) < 1.5 * IIWA_HARD_LIMITS.max_acceleration


# -- item 6: --rrd never overwrites what is not a Rerun recording ---------------------------------


def test_view_rrd_into_the_dataset_leaves_info_json_byte_identical(demos):
    info = demos / "meta" / "info.json"
    before = info.read_bytes()
    result = runner.invoke(app, ["view", str(demos), "--rrd", str(info)])
    assert isinstance(result.exception, HapticlogError), result.output
    assert "inside the dataset" in str(result.exception) and "\n" not in str(result.exception)
    assert info.read_bytes() == before


@pytest.mark.parametrize(
    "command",
    [
        ["view", "{demos}"],
        ["replay", "--dataset", "{demos}"],
        ["record", "explore", "--root", "{new}", "-n", "1"],
        ["record", "demo", "--root", "{new}", "--sponges", "k1-f1"],
    ],
    ids=["view", "replay", "record-explore", "record-demo"],
)
def test_rrd_refuses_an_existing_file_that_is_not_a_recording(demos, tmp_path, command):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    args = [a.format(demos=demos, new=tmp_path / "new") for a in command] + ["--rrd", str(notes)]
    result = runner.invoke(app, args)
    assert isinstance(result.exception, HapticlogError), result.output
    assert "is not a Rerun recording" in str(result.exception)
    assert notes.read_text() == "my notes\n"
    assert not (tmp_path / "new").exists()


def test_rrd_overwrites_an_earlier_recording(demos, tmp_path):
    """A guard: the refusals above leave replacing an earlier .rrd alone."""
    out = tmp_path / "ep.rrd"
    for _ in range(2):
        result = runner.invoke(app, ["view", str(demos), "--rrd", str(out)])
        assert result.exit_code == 0, result.output + repr(result.exception)
    assert out.read_bytes()[:4] == b"RRF2"


# -- item 10, headless ------------------------------------------------------------------------------


def _headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform != "linux":
        pytest.skip("the display check applies to Linux (X11/Wayland)")


def test_view_without_a_display_says_so_and_suggests_rrd(demos, monkeypatch):
    _headless(monkeypatch)
    result = runner.invoke(app, ["view", str(demos)])  # before the fix: a gRPC RuntimeError after ~20 s
    assert isinstance(result.exception, HapticlogError), repr(result.exception)
    msg = str(result.exception)
    assert "no display" in msg and "--rrd FILE" in msg and "\n" not in msg


def test_record_explore_gui_without_a_display_creates_nothing(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if sys.platform != "linux":
        pytest.skip("the display check applies to Linux (X11/Wayland)")
    root = tmp_path / "ex"
    # A subprocess: before the fix PyBullet's GUI connect blocks forever in C, deaf to SIGTERM.
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from hapticlog.cli import main; main()",
            "record",
            "explore",
            "--root",
            str(root),
            "-n",
            "1",
            "--gui",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("hapticlog:")]
    assert lines and "--gui" in lines[0] and "no display" in lines[0]
    assert not root.exists()


def test_a_hold_after_a_press_is_reached_within_the_arms_step_limit():
    """bridged: the hold's first target 7 mm from the last commanded one (the sponge held the arm
    back) is reached in even steps within a 2.5 mm limit; nothing is added well within the limit or
    for an arm without one (the registered study's)."""
    from hapticlog.replay.safety import bridged

    last = np.zeros(3)
    targets = np.array([[0.0, 0.0, 0.007], [0.0, 0.0, 0.008]])
    out = bridged(last, targets, 0.0025)
    np.testing.assert_array_equal(out[-2:], targets)
    steps = np.linalg.norm(np.diff(np.vstack([last, out]), axis=0), axis=1)
    # steps of at most 90 % of the limit (float32 storage must not round one over it): 4 of 1.75 mm
    assert len(out) == 5 and steps.max() <= 0.9 * 0.0025 and np.allclose(steps[:4], 0.007 / 4)
    assert len(bridged(last, targets - [0, 0, 0.0046], 0.0025)) == 3  # 2.4 mm: within, but not by 10 %
    assert bridged(last, targets, 0.01) is targets and bridged(last, targets, None) is targets

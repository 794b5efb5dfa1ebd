"""The PyBullet scene and the `pybullet_iiwa` LeRobot robot: real simulation, no mocks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pybullet as p
import pytest
from lerobot.robots.config import RobotConfig
from lerobot.robots.utils import make_robot_from_config

from hapticlog.errors import HapticlogError
from hapticlog.robots import PyBulletIiwa, PyBulletIiwaConfig, make_robot
from hapticlog.robots.sim import WipingScene
from hapticlog.sponges import GRID, Sponge


@pytest.fixture(scope="module")
def scene():
    s = WipingScene()
    yield s
    s.close()


def _press(scene: WipingScene, frames: int, dz: float = 1e-4) -> np.ndarray:
    target = scene.home_position.copy()
    for _ in range(frames):
        target[2] -= dz
        scene.step(target)
    return target


def test_sim_package_does_not_import_torch_or_lerobot():
    code = "import sys, hapticlog.robots.sim; bad = [m for m in ('torch', 'lerobot') if m in sys.modules]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_rates_are_validated():
    with pytest.raises(ValueError):
        WipingScene(physics_hz=240)
    with pytest.raises(ValueError):
        WipingScene(physics_hz=350)


def test_home_is_tared_free_air_and_at_the_documented_height(scene):
    scene.reset_to_home()
    assert np.allclose(scene.wrench(), 0.0, atol=1e-9)
    tcp = scene.tcp_position()
    assert tcp[2] - scene.table_height == pytest.approx(0.003, abs=2e-4)
    assert np.allclose(tcp[:2], (0.55, 0.0), atol=2e-4)
    assert not p.getContactPoints(scene.robot, scene.table, physicsClientId=scene.client)


def test_wrench_sign_frame_and_agreement_with_contact_points(scene):
    scene.set_sponge(400.0, 1.0, 0.25)
    scene.reset_to_home()
    target = _press(scene, 200)
    w = scene.wrench()
    assert w[2] > 10.0  # the table pushes the sponge up: +z
    for _ in range(60):
        target[0] += 5e-4
        scene.step(target)
    w, truth = scene.wrench(), scene.contact_wrench_truth()
    assert w[0] < -0.8 * w[2]  # sliding +x at mu = 1: friction on the sponge points -x, |fx| ~ fz
    np.testing.assert_allclose(w[:3], truth[:3], atol=0.5, rtol=0.02)
    # Torque about the flange face; tz also carries spinning friction, which contact points omit.
    np.testing.assert_allclose(w[3:5], truth[3:5], atol=0.05, rtol=0.05)
    assert w[4] > 0.5  # friction -x acting 4 cm below the flange: +y moment


@pytest.mark.parametrize("k", [100.0, 800.0])
def test_effective_stiffness_is_four_contact_points(scene, k):
    scene.set_sponge(k, 0.4, 0.1)
    scene.reset_to_home()
    _press(scene, 250)
    for _ in range(30):  # hold: no damping force
        scene.step(scene.target)
    depth = scene.table_height - scene.tcp_position()[2]
    k_eff = scene.wrench()[2] / depth
    assert len(p.getContactPoints(scene.robot, scene.table, physicsClientId=scene.client)) == 4
    assert k_eff == pytest.approx(4 * k, rel=0.06)


def test_reset_restores_identical_state(scene):
    scene.set_sponge(800.0, 3.6, 0.9)
    scene.reset_to_home()
    q0 = [p.getJointState(scene.robot, i, physicsClientId=scene.client)[:2] for i in range(7)]
    obs0 = np.concatenate([scene.tcp_position(), scene.wrench()])
    target = _press(scene, 230)
    for _ in range(40):
        target[1] += 5e-4
        scene.step(target)
    scene.reset_to_home()
    q1 = [p.getJointState(scene.robot, i, physicsClientId=scene.client)[:2] for i in range(7)]
    assert q0 == q1
    np.testing.assert_array_equal(obs0, np.concatenate([scene.tcp_position(), scene.wrench()]))


def test_config_is_registered_and_lerobot_factory_builds_it():
    cls = RobotConfig.get_choice_class("pybullet_iiwa")
    assert cls is PyBulletIiwaConfig
    cfg = cls(stiffness=GRID["k3-f1"].stiffness)
    assert cfg.type == "pybullet_iiwa"
    assert type(make_robot_from_config(cfg)) is PyBulletIiwa
    assert type(make_robot(cfg)) is PyBulletIiwa
    with pytest.raises(ValueError):
        PyBulletIiwa(PyBulletIiwaConfig(stiffness=5000.0))
    for bad in (0.0, -0.001, 0.05, float("nan")):  # the step limit: in (0, 20 mm], the iiwa's hard speed
        with pytest.raises(HapticlogError, match="max_relative_target"):
            PyBulletIiwaConfig(max_relative_target=bad)
    assert PyBulletIiwaConfig(max_relative_target=None).max_relative_target is None  # no limit (the study's)


def test_robot_io(robot):
    assert set(robot.action_features) == {"x", "y", "z"}
    # the measurement, then the sponge label LeRobot records with it (hapticlog.robots.pybullet_iiwa)
    assert list(robot.observation_features) == [
        "x",
        "y",
        "z",
        "fx",
        "fy",
        "fz",
        "tx",
        "ty",
        "tz",
        "stiffness",
        "lateral_friction",
        "spinning_friction",
    ]
    assert robot.is_calibrated
    robot.reset_to_home()
    a, b = robot.get_observation(), robot.get_observation()
    assert a == b  # reading does not advance time
    home = robot.home_position
    goal = {"x": home[0], "y": home[1], "z": home[2] + 0.01}
    # 10 mm in one action is longer than the arm's declared step limit (--robot.max_relative_target,
    # 2.5 mm): clipped to it, from the home position after the reset, and the clipped action returned
    step = robot.config.max_relative_target
    assert step == 0.0025
    sent = robot.send_action(goal)
    assert sent == pytest.approx({"x": home[0], "y": home[1], "z": home[2] + step})
    assert robot.send_action(goal)["z"] == pytest.approx(sent["z"] + step)  # then from the last target
    for _ in range(20):
        sent = robot.send_action(goal)
    assert sent == pytest.approx(goal)
    assert robot.get_observation()["z"] == pytest.approx(home[2] + 0.01, abs=2e-4)
    with pytest.raises(HapticlogError):
        robot.send_action({"x": 0.5, "y": 0.0})


def test_kinaesthetic_mode_follows_the_hand_one_period_per_read(robot):
    robot.reset_to_home()
    home = robot.home_position
    seen = []

    def hand(obs):
        seen.append(obs["z"])
        return (home[0], home[1], home[2] + 0.0005 * len(seen))

    robot.start_kinaesthetic(hand)
    with pytest.raises(HapticlogError):
        robot.send_action({"x": home[0], "y": home[1], "z": home[2]})
    zs = [robot.get_observation()["z"] for _ in range(50)]
    robot.stop_kinaesthetic()
    assert len(seen) == 50
    assert zs[-1] > zs[0] + 0.02  # the arm rose with the hand
    z_after = robot.get_observation()["z"]
    assert robot.get_observation()["z"] == z_after  # back to passive reads


def test_set_sponge_changes_contact_parameters(robot):
    robot.set_sponge(Sponge(250.0, 2.0, 0.5))
    dyn = p.getDynamicsInfo(robot.scene.robot, 7, physicsClientId=robot.scene.client)
    assert dyn[1] == pytest.approx(2.0)  # lateral friction
    assert dyn[9] == pytest.approx(250.0)  # contact stiffness


def test_ik_memo_does_not_change_results(monkeypatch):
    import hapticlog.robots.sim.scene as scene_mod
    from hapticlog.record.exploration import explore

    r = PyBulletIiwa(PyBulletIiwaConfig())
    r.connect()
    try:
        r.set_sponge(GRID["k2-f3"])
        cold = explore(r)  # every IK solved
        warm = explore(r)  # every IK a memo hit
        monkeypatch.setattr(scene_mod, "IK_CACHE_SIZE", 50)  # memo cleared many times mid-path
        r.scene._clear_ik_cache()
        churn = explore(r)
        for ep in (warm, churn):
            for field in ("force", "state", "action"):
                np.testing.assert_array_equal(getattr(cold, field), getattr(ep, field))
        assert len(r.scene._ik_q) <= 50
    finally:
        r.disconnect()

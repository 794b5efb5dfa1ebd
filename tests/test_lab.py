"""The lab domain (docs/lab.md): sensor and material models against their equations, the bench's
variability, and the `lab_iiwa` robot through the existing explorer and recorder."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit
from typer.testing import CliRunner

from hapticlog.episode import LIFT_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.record.exploration import explore
from hapticlog.robots.lab import bench
from hapticlog.robots.lab.material import STICK_SPEED, ContactModel, LabSponge
from hapticlog.robots.lab.sensor import LAB_GRADE, LOW_COST, SAMPLE_HZ, FTSensor, coupling_matrix
from hapticlog.sponges import GRID, LATERAL_FRICTION_LEVELS, STIFFNESS_LEVELS

# -- sensor ------------------------------------------------------------------------------------


@pytest.mark.parametrize("spec", [LAB_GRADE, LOW_COST], ids=lambda s: s.name)
def test_sensor_noise_at_rest_matches_its_configuration(spec):
    sensor = FTSensor(spec)  # identity coupling: at rest the true wrench is zero anyway
    sensor.start_episode(np.random.default_rng(1))
    n = 40_000 * (SAMPLE_HZ // spec.rate_hz)
    raw = sensor.raw(np.zeros((n, 6)))
    q, sigma = np.asarray(spec.quantum), np.asarray(spec.noise_std)
    # quantised to the configured step
    steps = raw / q
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    # std: white noise plus uniform quantisation noise (sigma >= q here, so the additive model holds)
    t = (np.arange(1, len(raw) + 1) * (SAMPLE_HZ // spec.rate_hz)) / SAMPLE_HZ
    resid = raw - (sensor.bias + np.outer(t, sensor.drift))
    np.testing.assert_allclose(resid.std(axis=0), np.sqrt(sigma**2 + q**2 / 12), rtol=0.03)
    # mean: the episode's bias plus its drift, within 5 standard errors
    np.testing.assert_allclose(resid.mean(axis=0), 0.0, atol=5 * float(np.max(sigma)) / math.sqrt(len(raw)))
    fit = np.polyfit(t, raw, 1)  # slope = drift rate, intercept = bias
    np.testing.assert_allclose(fit[0], sensor.drift, atol=5 * float(np.max(sigma)) / (t.std() * math.sqrt(len(t))))


def test_lab_grade_reading_is_filtered_and_decimated_to_100_hz():
    sensor = FTSensor(LAB_GRADE)
    sensor.start_episode(np.random.default_rng(2))
    per = SAMPLE_HZ // 100
    frames = np.array([sensor.frame(np.zeros((per, 6))) for _ in range(20_000)])
    expected = sensor.output_noise_std() * np.sqrt(
        1 + (np.asarray(LAB_GRADE.quantum) / np.asarray(LAB_GRADE.noise_std)) ** 2 / 12
    )
    detrended = frames[200:] - np.polyval(
        np.polyfit(np.arange(len(frames) - 200), frames[200:], 1), np.arange(len(frames) - 200)[:, None]
    )
    np.testing.assert_allclose(detrended.std(axis=0), expected, rtol=0.05)
    assert (expected < 0.5 * np.asarray(LAB_GRADE.noise_std)).all()  # the 40 Hz low-pass removes most of it
    # a constant load passes the filter unchanged (unit DC gain), through the coupling matrix
    c = coupling_matrix(LAB_GRADE, np.random.default_rng(3))
    loaded = FTSensor(LAB_GRADE, c)
    loaded.start_episode(np.random.default_rng(4))
    w = np.array([1.0, -2.0, 30.0, 0.1, -0.2, 0.0])
    out = np.array([loaded.frame(np.tile(w, (per, 1))) for _ in range(400)])
    t = np.arange(1, 401) * per / SAMPLE_HZ
    np.testing.assert_allclose((out - loaded.bias - np.outer(t, loaded.drift))[100:].mean(axis=0), c @ w, atol=0.01)
    off = c - np.eye(6)
    assert 0 < np.abs(off).max() <= LAB_GRADE.coupling and (off[:3, 3:] == 0).all()


def test_low_cost_reading_is_its_own_100_hz_sample_on_its_quantum():
    sensor = FTSensor(LOW_COST)
    sensor.start_episode(np.random.default_rng(5))
    frames = np.array([sensor.frame(np.zeros((SAMPLE_HZ // 100, 6))) for _ in range(2000)])
    steps = frames / np.asarray(LOW_COST.quantum)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    t = np.arange(len(frames))[:, None]
    detrended = frames - np.polyval(np.polyfit(t[:, 0], frames, 1), t)  # drift removed
    np.testing.assert_allclose(detrended.std(axis=0), LOW_COST.noise_std, rtol=0.1)


def test_unknown_sensor_level_is_one_clear_error():
    from hapticlog.robots import LabIiwaConfig

    with pytest.raises(HapticlogError, match="unknown sensor level 'cheap'"):
        LabIiwaConfig(sensor="cheap")


# -- material ----------------------------------------------------------------------------------


def _press(model: ContactModel, depth: float) -> float:
    return float(model.normal_forces(np.full(model.n_points, depth)).sum())


def test_step_indentation_relaxes_with_the_configured_time_constant():
    sponge = LabSponge.from_sponge(GRID["k2-f2"])
    dt = 1e-3
    model = ContactModel(sponge, 4, dt)
    d0 = 0.012
    f = np.array([_press(model, d0) for _ in range(6000)])
    t = np.arange(1, len(f) + 1) * dt
    keep = t > 0.005  # the Hunt-Crossley term acts only in the step's own sample

    def sls(t, a, g, tau):
        return a * (g + (1 - g) * np.exp(-t / tau))

    (a, g, tau), _ = curve_fit(sls, t[keep], f[keep], p0=(f[1], 0.5, 0.3))
    assert tau == pytest.approx(sponge.tau, rel=0.01)
    assert g == pytest.approx(sponge.g, rel=0.01)
    assert a == pytest.approx(float(sponge.instant_force(d0)), rel=0.01)
    assert f[-1] == pytest.approx(float(sponge.relaxed_force(d0)), rel=0.01)


def test_quasi_static_press_follows_the_force_depth_power_law():
    sponge = LabSponge.from_sponge(GRID["k3-f1"])
    dt = 0.01
    model = ContactModel(sponge, 4, dt)
    depth = np.arange(1, 20_001) * (1e-4 * dt)  # 0.1 mm/s, far slower than the 1 s relaxation
    f = np.array([_press(model, d) for d in depth])
    keep = depth > 0.005
    n, log_a = np.polyfit(np.log(depth[keep]), np.log(f[keep]), 1)
    assert n == pytest.approx(sponge.n, abs=0.03)
    assert math.exp(log_a) * sponge.d_ref**n == pytest.approx(sponge.f_ref, rel=0.05)
    # a fast press shows the instantaneous, stiffer response; out of contact nothing pulls
    fast = ContactModel(sponge, 4, dt)
    f_fast = [_press(fast, d) for d in np.linspace(0, 0.01, 10)]
    assert f_fast[-1] > 1.2 * float(sponge.relaxed_force(0.01))
    assert _press(fast, -0.001) == 0.0


def test_friction_sticks_then_slips_with_static_above_kinetic():
    sponge = LabSponge.from_sponge(GRID["k2-f2"])
    dt = 1e-3
    model = ContactModel(sponge, 4, dt)
    for _ in range(5000):  # press and let it relax
        _press(model, 0.01)
    fn = _press(model, 0.01)
    ratios = [float(np.linalg.norm(model.friction(fn, np.array([v, 0.0])))) / fn for v in [0.05] * 400 + [-0.05] * 400]
    ratios = np.array(ratios)
    # stick: elastic rise up to the breakaway deflection, then the peak is static friction
    assert ratios.max() == pytest.approx(sponge.mu_s, rel=0.01)
    assert abs(int(np.argmax(ratios[:400])) + 1 - sponge.delta / (0.05 * dt)) <= 1  # breaks away at delta
    # slip: kinetic friction at this speed, below static
    assert ratios[300:400].mean() == pytest.approx(sponge.mu(0.05), rel=1e-6)
    assert sponge.mu(0.05) < sponge.mu_s and sponge.mu(0.05) == pytest.approx(sponge.mu_k, rel=1e-6)
    # the reversal sticks again (force through zero) and breaks away again at static friction
    assert ratios[400:440].min() < 0.1 * sponge.mu_k
    assert ratios[400:].max() == pytest.approx(sponge.mu_s, rel=0.01)
    # velocity dependence (Stribeck): slower sliding feels more friction
    assert sponge.mu_k < sponge.mu(sponge.v_stribeck) < sponge.mu(STICK_SPEED) < sponge.mu_s


def test_grid_order_is_kept_in_every_trial():
    for seed in range(3):
        draws = {name: [] for name in GRID}
        for name, s in GRID.items():
            for trial in range(30):
                rng = np.random.default_rng(bench.trial_seed(seed, s, trial))
                draws[name].append(LabSponge.from_sponge(s, bench.draw_trial(rng).friction_scale))
        for f in range(1, len(LATERAL_FRICTION_LEVELS) + 1):
            for k in range(1, len(STIFFNESS_LEVELS)):
                lo, hi = draws[f"k{k}-f{f}"], draws[f"k{k + 1}-f{f}"]
                assert max(m.f_ref for m in lo) < min(m.f_ref for m in hi)
        for k in range(1, len(STIFFNESS_LEVELS) + 1):
            for f in range(1, len(LATERAL_FRICTION_LEVELS)):
                lo, hi = draws[f"k{k}-f{f}"], draws[f"k{k}-f{f + 1}"]
                assert max(m.mu_s for m in lo) < min(m.mu_k for m in hi)
        scales = [m.mu_k / GRID[name].lateral_friction for name, ms in draws.items() for m in ms]
        assert 0.05 < np.std(np.log(scales)) < 0.15  # the friction does vary from trial to trial


# -- the robot ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lab():
    from hapticlog.robots import LabIiwa, LabIiwaConfig

    r = LabIiwa(LabIiwaConfig(seed=3, sensor="lab_grade"))
    r.connect()
    yield r
    r.disconnect()


def _explore(robot, sponge, trial):
    robot.set_sponge(sponge)
    robot.set_trial(trial)
    return explore(robot)


def test_lab_exploration_is_deterministic_per_seed_sponge_and_trial(lab):
    from hapticlog.robots import LabIiwa, LabIiwaConfig

    a = _explore(lab, GRID["k4-f3"], 0)
    _explore(lab, GRID["k1-f1"], 0)  # history does not leak
    b = _explore(lab, GRID["k4-f3"], 0)
    c = _explore(lab, GRID["k4-f3"], 1)
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.state, b.state)
    assert np.abs(a.force - c.force).max() > 0.1
    other = LabIiwa(LabIiwaConfig(seed=4, sensor="lab_grade"))
    other.connect()
    try:
        d = _explore(other, GRID["k4-f3"], 0)
    finally:
        other.disconnect()
    assert np.abs(a.force - d.force).max() > 0.1


def test_lab_exploration_starts_at_the_approach_height_in_free_air(lab):
    eps = [_explore(lab, GRID["k2-f2"], trial) for trial in range(4)]
    home_z = lab.home_position[2]
    assert home_z == pytest.approx(lab.table_height + bench.APPROACH_CLEARANCE)
    onsets = []
    for ep in eps:
        assert len(ep) == 400 and np.isfinite(ep.force).all()
        assert ep.action[0, 2] == pytest.approx(home_z - 1e-4, abs=1e-4)  # the press starts where the arm is
        assert abs(ep.force[0, 2]) < 0.5  # free air
        assert ep.force[199, 2] > 5.0  # pressed by the end of the press
        onsets.append(int(np.argmax(ep.force[:, 2] > 1.0)))
    assert len(set(onsets)) > 1  # contact comes at a different frame as the table height varies


def test_recorder_records_lab_explorations_and_lab_demonstrations(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.cli import app
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.lab_demonstrator import lab_demonstrator_options

    root = tmp_path / "lab_demos"
    args = [
        "record",
        "demo",
        "--root",
        str(root),
        "--sponges",
        "k1-f1,k4-f3",
        "--robot",
        "lab_iiwa",
        "--robot-option",
        "sensor=low_cost",
        "--robot-option",
        "seed=7",
    ]
    for key, value in lab_demonstrator_options().items():
        args += ["--demonstrator-option", f"{key}={value}"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    ds = LeRobotDataset("hapticlog/lab_demos", root=root)
    assert ds.num_episodes == 2 and ds.num_frames == 2 * (2400 + LIFT_FRAMES)  # the lift recorded
    demos = HapticDataset.open(root, kind="demo")
    assert demos.meta["recording"]["robot"] == "lab_iiwa"
    soft, stiff = demos.episode(0), demos.episode(1)
    for ep in (soft, stiff):
        assert np.isfinite(ep.force).all() and np.isfinite(ep.state).all()
        assert ep.tasks[:400] == ["press"] * 200 + ["lateral"] * 200
    fz = soft.force[700:, 2].mean(), stiff.force[700:, 2].mean()
    assert fz[0] > 10.0, "forces of the paper's order (tens of newtons) where the sponge allows"
    assert fz[0] > fz[1] > 0, "less force on a stiff rough sponge"

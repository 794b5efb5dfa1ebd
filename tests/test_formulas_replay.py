"""The replay formulas the results rest on, each pinned to a value worked by hand (issue 24, item 2):
the workspace box at its bounds, speed and acceleration at their limits (finite differences at
100 Hz, the norm of the 3-vector, the current position prepended), the force monitor's two limits,
the approach's minimum-jerk bounds, every RMS difference of hapticlog.replay.metrics and the
registered study's three endpoints (hapticlog.study.registered.replicate.endpoints).

Numbers are chosen so the answer is exact or nearly so on paper; scripts/mutation_check.py applies
one-line bugs to these formulas and expects this module to fail on each."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hapticlog.episode import WRENCH_NAMES, Episode
from hapticlog.replay.metrics import episode_metrics, rmse, tracking_error
from hapticlog.replay.safety import ForceMonitor, SafetyError, SafetyLimits, approach_path, check_trajectory

# a box in binary-exact numbers: the bounds and the 5 mm / 1 um steps around them are what is tested
LO, HI = (0.25, -0.5, 0.125), (0.875, 0.5, 0.5)
CENTRE = np.array([0.5, 0.0, 0.25])


def _limits(**kw) -> SafetyLimits:
    return SafetyLimits(LO, HI, **kw)


def _still(frames: int = 5, at=CENTRE) -> np.ndarray:
    return np.tile(np.asarray(at, dtype=float), (frames, 1))


# -- the workspace box ---------------------------------------------------------------------------


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("side", ["min", "max"])
def test_a_point_exactly_on_the_box_is_accepted_and_one_outside_refused(axis, side):
    limits = _limits()
    bound = (LO if side == "min" else HI)[axis]
    outward = -1.0 if side == "min" else 1.0
    name = "xyz"[axis]
    words = "below the minimum" if side == "min" else "above the maximum"

    def at(offset: float) -> np.ndarray:  # still, the one coordinate `offset` outside the bound
        point = CENTRE.copy()
        point[axis] = bound + outward * offset
        return _still(3, point)

    check_trajectory(at(0.0), limits)  # exactly on the bound: inside (the box is closed)
    for offset in (0.005, 1e-6):  # 5 mm out, and 1 um out: both refused
        with pytest.raises(SafetyError, match=rf"leaves the workspace box at frame 0: {name} = .* m is {words}"):
            check_trajectory(at(offset), limits)


def test_the_default_table_box_floor_and_ceiling():
    """The box the study plays in (SafetyLimits.for_table): z from 4 cm below a 0.2 m table top to
    30 cm above it; x and y the table's footprint (hapticlog.workspace)."""
    from hapticlog.workspace import TABLE_CENTRE_XY, TABLE_HALF_EXTENTS

    limits = SafetyLimits.for_table(0.2)
    assert limits.box_min[2] == pytest.approx(0.16, abs=1e-15) and limits.box_max[2] == pytest.approx(0.5, abs=1e-15)
    (cx, cy), (hx, hy) = TABLE_CENTRE_XY, TABLE_HALF_EXTENTS
    assert limits.box_min[:2] == pytest.approx((cx - hx, cy - hy)) and limits.box_max[:2] == pytest.approx(
        (cx + hx, cy + hy)
    )
    floor = np.array([cx, cy, limits.box_min[2]])
    check_trajectory(_still(3, floor), limits)
    with pytest.raises(SafetyError, match=r"frame 0: z = 0\.1550 m is below the minimum 0\.1600 m"):
        check_trajectory(_still(3, floor - [0, 0, 0.005]), limits)
    assert limits.in_box(floor) and not limits.in_box(floor - [0, 0, 0.005]) and not limits.in_box(floor - [0, 0, 1e-6])


def test_the_first_frame_outside_on_an_axis_is_named_whichever_side_it_is_on():
    traj = _still(10)
    traj[6, 2] = HI[2] + 0.01  # z above at frame 6 ...
    traj[4, 2] = LO[2] - 0.01  # ... and below earlier, at frame 4: that one is reported
    with pytest.raises(SafetyError, match=r"at frame 4: z = 0\.1150 m is below the minimum 0\.1250 m"):
        check_trajectory(traj, _limits(max_speed=100.0, max_acceleration=1e6))


# -- speed and acceleration ----------------------------------------------------------------------


def _steps(step, frames: int = 6) -> np.ndarray:
    """A straight line from the centre moving `step` metres per frame from frame 1 on."""
    return CENTRE + np.arange(frames)[:, None] * np.asarray(step, dtype=float)[None]


def test_speed_is_the_norm_of_the_step_times_100_hz():
    # a 3-4-5 step: 3 mm per frame diagonally = 0.3 m/s (each axis alone: 0.18 and 0.24 m/s)
    lim = _limits(max_acceleration=1e6)
    with pytest.raises(SafetyError, match=r"too fast at frame 1: 0\.300 m/s exceeds the 0\.250 m/s limit"):
        check_trajectory(_steps([0.0018, 0.0024, 0.0]), lim)
    check_trajectory(_steps([0.0012, 0.0016, 0.0]), lim)  # 2 mm per frame: 0.2 m/s


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, 0.6, 0.8), (2 / 3, -1 / 3, 2 / 3)])
def test_speed_at_the_limit_is_accepted_and_just_above_refused(direction):
    lim = _limits(max_acceleration=1e6)  # 0.25 m/s: 2.5 mm per frame
    u = np.asarray(direction)
    check_trajectory(_steps(0.0025 * (1 - 1e-6) * u), lim)
    with pytest.raises(SafetyError, match=r"too fast at frame 1: 0\.250 m/s"):
        check_trajectory(_steps(0.0025 * (1 + 1e-6) * u), lim)
    # a limit equal to the plan's own peak speed (the same float sum, so exactly equal): accepted
    traj = _steps(0.0025 * u)
    peak = float(np.max(np.linalg.norm(np.diff(traj, axis=0), axis=1) / 0.01))
    assert peak == pytest.approx(0.25, rel=1e-12)
    check_trajectory(traj, _limits(max_acceleration=1e6, max_speed=peak))


def test_the_first_too_fast_frame_and_the_peak_are_both_named():
    traj = _still(8)
    traj[3:, 0] += 0.003  # frame 3 jumps 3 mm: 0.3 m/s
    traj[6:, 0] += 0.004  # frame 6 jumps 4 mm: 0.4 m/s, the peak
    with pytest.raises(SafetyError, match=r"too fast at frame 3: 0\.300 m/s .* \(peak 0\.400 m/s at frame 6\)"):
        check_trajectory(traj, _limits(max_acceleration=1e6))


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, 0.6, 0.8)])
def test_acceleration_is_the_second_difference_times_100_hz_squared(direction):
    """At rest to frame 2, then moving at v: the velocity changes by v in frame 2 (the middle frame
    of the second difference), an acceleration of v / 10 ms. The 6 m/s^2 limit is a jump from rest
    to 6 cm/s (0.6 mm per frame); second differences are taken on the 3-vector."""
    u = np.asarray(direction)
    lim = _limits()  # 0.25 m/s, 6 m/s^2

    def plan(v: float) -> np.ndarray:
        traj = _still(8)
        traj[3:] += (np.arange(1, 6) * v * 0.01)[:, None] * u
        return traj

    check_trajectory(plan(0.06 * (1 - 1e-6)), lim)
    with pytest.raises(SafetyError, match=r"accelerates too hard at frame 2: 6\.00 m/s\^2 exceeds the 6\.00 m/s\^2"):
        check_trajectory(plan(0.06 * (1 + 1e-6)), lim)
    with pytest.raises(SafetyError, match=r"accelerates too hard at frame 2: 10\.00 m/s\^2 .* \(peak 10\.00"):
        check_trajectory(plan(0.1), lim)


def test_the_current_position_is_prepended_so_the_first_step_counts():
    """From rest at `start`, a plan whose frame 0 is 1.5 mm away (within the 2 mm start jump) and
    then stays: 0.15 m/s for one frame, 15 m/s^2 into it and out of it. Without `start_xyz` the
    same plan is still."""
    lim = _limits()
    start = CENTRE.copy()
    traj = _still(5, CENTRE + np.array([0.0015, 0.0, 0.0]))
    check_trajectory(traj, lim)
    with pytest.raises(SafetyError, match=r"accelerates too hard at frame 0: 15\.00 m/s\^2"):
        check_trajectory(traj, lim, start_xyz=start)
    fast = _still(5, CENTRE + np.array([0.0, 0.0, 0.0019]))  # 1.9 mm: inside the start jump, 0.19 m/s
    with pytest.raises(SafetyError, match=r"too fast at frame 0: 0\.190 m/s exceeds the 0\.100 m/s"):
        check_trajectory(fast, _limits(max_speed=0.1, max_acceleration=1e6), start_xyz=start)


def test_the_start_jump_at_its_limit():
    lim = _limits(max_speed=100.0, max_acceleration=1e6)  # the 2 mm jump alone
    check_trajectory(_still(3, CENTRE + np.array([0.0012, 0.0016, 0.0]) * (1 - 1e-6)), lim, start_xyz=CENTRE)
    with pytest.raises(SafetyError, match=r"is 2\.0 mm from the current position"):
        check_trajectory(_still(3, CENTRE + np.array([0.0012, 0.0016, 0.0]) * (1 + 1e-6)), lim, start_xyz=CENTRE)
    with pytest.raises(SafetyError, match=r"frame 0 .* is 2\.1 mm from the current position .* the limit is 2\.0 mm"):
        check_trajectory(_still(3, CENTRE + np.array([0.00126, 0.00168, 0.0])), lim, start_xyz=CENTRE)


@pytest.mark.parametrize("distance", [0.001, 0.05, 0.3])
def test_the_approach_stays_within_half_the_limits_and_ends_on_the_goal(distance):
    """Minimum jerk over T: peak speed 1.875 D/T and peak acceleration 5.774 D/T^2 (10/sqrt(3)), so
    T is chosen to keep both at half the limits: measured on the sampled path, from rest."""
    lim = _limits()
    goal = CENTRE + distance * np.array([0.0, -0.6, 0.8])
    path = approach_path(CENTRE, goal, lim)
    assert np.array_equal(path[-1], goal) and len(path) >= 10
    full = np.concatenate([CENTRE[None], path, path[-1:]])  # from rest, back to rest
    v = np.linalg.norm(np.diff(full, axis=0), axis=1) * 100
    a = np.linalg.norm(np.diff(full, n=2, axis=0), axis=1) * 100**2
    assert v.max() <= 0.5 * lim.max_speed + 1e-12 and a.max() <= 0.5 * lim.max_acceleration + 1e-9
    if distance > 0.01:  # not needlessly slow where the 10-frame minimum does not bind
        assert max(v.max() / (0.5 * lim.max_speed), a.max() / (0.5 * lim.max_acceleration)) > 0.95
    check_trajectory(np.concatenate([path, _still(3, goal)]), lim, start_xyz=CENTRE)


# -- the force monitor ----------------------------------------------------------------------------


def _obs(fx=0.0, fy=0.0, fz=0.0, tx=0.0, ty=0.0, tz=0.0) -> dict:
    return dict(zip(WRENCH_NAMES, (fx, fy, fz, tx, ty, tz), strict=True))


def test_the_normal_force_limit_is_on_fz_alone():
    mon = ForceMonitor(_limits(max_normal_force=50.0, max_force=1000.0))
    assert mon.check(_obs(fx=59.0, fy=-59.0, fz=-50.0, tx=80.0), 0, "playback") is None  # |fz| = 50: at the limit
    stop = mon.check(_obs(fz=-50.5), 7, "playback")
    assert stop is not None and stop.frame == 7 and "normal force |fz| = 50.5 N exceeds the 50.0 N limit" in stop.reason
    assert mon.peak_normal == 50.5


def test_the_force_limit_is_the_norm_of_fx_fy_fz_without_the_torques():
    mon = ForceMonitor(_limits(max_normal_force=1000.0, max_force=60.0))
    # (40, 40, 20): |f| = 60 exactly, with torques that would push a 6-vector norm far above it
    assert mon.check(_obs(fx=40.0, fy=-40.0, fz=20.0, tx=30.0, ty=30.0, tz=30.0), 0, "playback") is None
    assert mon.peak_force == 60.0
    stop = mon.check(_obs(fx=40.0, fy=-40.0, fz=20.5), 3, "approach")
    assert (
        stop is not None and stop.phase == "approach" and "force |f| = 60.2 N exceeds the 60.0 N limit" in stop.reason
    )
    assert mon.check(_obs(fz=math.nan), 4, "playback").reason == "the F/T reading is not finite"


# -- RMS differences (hapticlog.replay.metrics) --------------------------------------------------


def test_rmse_is_the_root_of_the_mean_over_frames_of_the_squared_vector_distance():
    a = np.array([[3.0, 4.0], [0.0, 0.0], [1.0, 1.0], [6.0, 8.0]])
    b = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [9.0, 9.0]])  # one frame more: ignored
    # distances 5, 0, 0, 10: sqrt((25 + 0 + 0 + 100) / 4)
    assert rmse(a, b) == pytest.approx(math.sqrt(125 / 4), rel=1e-15)
    assert rmse(a[:, :1], b[:, :1]) == pytest.approx(math.sqrt((9 + 36) / 4), rel=1e-15)


def _episode(force, state) -> Episode:
    n = len(force)
    return Episode(np.asarray(force), np.asarray(state), np.asarray(state), np.full(n, 2))


def test_episode_metrics_by_hand():
    """Four frames compared (the played episode has a fifth). Per frame, played - reference:
    force (0, 3, fz) with fz = 1, -2, 2, 4 and torques (1, 1, 1) ... (-1, 1, 1); position
    (3, 4, 0) mm, then (0, 0, 0) mm."""
    ref_f = np.zeros((4, 6))
    ref_f[:, 2] = [-10.0, -20.0, -30.0, -40.0]
    ref_s = np.tile([0.5, 0.0, 0.25], (4, 1))
    df = np.array(
        [
            [0.0, 3.0, 1.0, 1.0, 1.0, 1.0],
            [0.0, 3.0, -2.0, -1.0, 1.0, 1.0],
            [0.0, 3.0, 2.0, 1.0, 1.0, 1.0],
            [0.0, 3.0, 4.0, -1.0, 1.0, 1.0],
        ]
    )
    ds = np.array([[0.003, 0.004, 0.0], [0.0, 0.0, 0.0], [0.003, 0.004, 0.0], [0.0, 0.0, 0.0]])
    played = _episode(np.concatenate([ref_f + df, [[0, 0, -50, 0, 0, 0]]]), np.concatenate([ref_s + ds, ref_s[:1]]))
    m = episode_metrics(played, _episode(ref_f, ref_s))
    assert m["frames_compared"] == 4
    # fz: sqrt((1 + 4 + 4 + 16) / 4) = 2.5 N; fy is 3 N everywhere and must not enter it
    assert m["normal_force_rmse_n"] == pytest.approx(2.5, rel=1e-6)
    # (fx, fy, fz): sqrt((9*4 + 25) / 4)
    assert m["force_rmse_n"] == pytest.approx(math.sqrt(61 / 4), rel=1e-6)
    # six channels, per channel: sqrt((36 + 25 + 3*4) / (4*6))
    assert m["wrench_rmse"] == pytest.approx(math.sqrt(73 / 24), rel=1e-6)
    # 5 mm on two frames of four: sqrt(2 * 25 / 4) mm
    assert m["motion_rmse_m"] == pytest.approx(math.sqrt(12.5) / 1000, rel=1e-4)  # float32 positions


def test_tracking_error_by_hand():
    """Commanded vs measured in the same frame: distances 0, 1, ..., 100 mm over 101 frames; mean 50
    mm, 99th percentile 99 mm (linear interpolation), max 100 mm."""
    action = np.tile([0.5, 0.0, 0.25], (101, 1))
    state = action + (np.arange(101) / 1000.0)[:, None] * [0.0, 0.6, 0.8]
    ep = Episode(np.zeros((101, 6)), state, action, np.full(101, 2))
    t = tracking_error(ep)
    assert t["mean_m"] == pytest.approx(0.050, rel=1e-4)  # float32 positions
    assert t["p99_m"] == pytest.approx(0.099, rel=1e-4)
    assert t["max_m"] == pytest.approx(0.100, rel=1e-4)


# -- the registered study's endpoints (replicate.endpoints) --------------------------------------


def test_study_endpoints_by_hand():
    """Over the wipe frames from wipe_start (here 2 of 6 frames are left out): normal force (fz, N),
    z and xyz motion (mm) of the generated motion against the demonstration."""
    from hapticlog.study.registered.cells import PRIMARY
    from hapticlog.study.registered.replicate import endpoints

    cell = dataclasses.replace(PRIMARY, wipe_start=2)
    demo_state = np.tile([0.5, 0.0, 0.2], (6, 1))
    motion = demo_state.copy()
    motion[:2] += [0.5, 0.5, 0.5]  # before wipe_start: must not count
    motion[2:] += np.array([[0.0, 0.004, 0.003], [0.0, 0.0, -0.001], [0.0, 0.0, 0.001], [0.0, 0.0, -0.003]])
    demo_fz = np.array([-99.0, 99.0, -10.0, -20.0, -30.0, -40.0])
    played_fz = demo_fz + np.array([50.0, 50.0, 1.0, -1.0, 3.0, -3.0])
    e = endpoints(cell, motion, demo_state, demo_fz, {"completed": True, "failure": None, "fz": played_fz})
    assert e["force_rmse"] == pytest.approx(math.sqrt((1 + 1 + 9 + 9) / 4), rel=1e-12)  # sqrt(5) N
    assert e["z_rmse"] == pytest.approx(math.sqrt((9 + 1 + 1 + 9) / 4), rel=1e-9)  # sqrt(5) mm
    assert e["xyz_rmse"] == pytest.approx(math.sqrt((25 + 1 + 1 + 9) / 4), rel=1e-9)  # 3 mm
    assert not e["failed"] and e["failure"] is None
    failed = endpoints(cell, motion, demo_state, demo_fz, {"completed": False, "failure": "refused: x"})
    assert failed == {"force_rmse": None, "z_rmse": None, "xyz_rmse": None, "failed": True, "failure": "refused: x"}

"""The paper's pre-defined exploratory actions (Sec. IV-C-1), on any robot with the hapticlog API.

`explore(robot)` returns a 400-frame, 100 Hz `Episode`:

1. Reset. If the robot has `reset_to_home()` (the simulated arm), it is called first: joints to the
   precomputed home configuration (sponge face `HOME_CLEARANCE` = 3 mm above the table), zero
   velocities, contact caches flushed, F/T sensor tared in free air. Every episode therefore starts
   from the identical state. A real arm whose driver can (`go_home()` and `tare()`, as franka_fr3's)
   is sent to its start pose over the sponge and tared there; any other real arm is expected to be
   brought there and tared before the call.
2. First contact (not recorded; skipped when the robot's `exploration_start` is "approach", as
   the lab arm's is: then the press starts at the start pose, a fixed approach height). From the
   measured start position the end-effector target descends at the press speed (0.01 m/s, 0.1 mm per frame) until the tared normal force `fz` exceeds
   `CONTACT_THRESHOLD_N` (0.2 N). If no contact is felt within `MAX_SEARCH_M` (20 mm) of descent a
   `HapticlogError` is raised.
3. Press, 200 frames, phase `press`: the target keeps descending at 0.01 m/s (normal direction, -z)
   from the contact frame's target, for 2 s (2 cm).
4. Lateral, 200 frames, phase `lateral`: holding the target depth reached at the end of the press,
   the target moves along +x at 0.05 m/s for 1 s, then -0.05 m/s for 1 s (back to the start x).
5. Lift: the target rises (smoothstep profile) in `LIFT_FRAMES` frames (hapticlog.episode: 40,
   every step under 1.9 mm, within the arms' 2.5 mm step limit) to `LIFT_CLEARANCE_M` above the
   contact height, clear of the table, so a demonstration can follow. With `record_lift` the
   returned episode ends with these frames, phase `transit` (what a demonstration recording stores,
   so that its actions are the whole command history). The servo lags the target by ~33 ms; the next
   `reset_to_home()` or the demonstrator's settle time absorbs what is left of the rise.
   `lift_frames` is for the registered study only, which ran with a 10-frame lift (7.5 mm steps)
   before recordings kept their lift (hapticlog.study.config.STUDY_LIFT_FRAMES).

Each recorded frame: action = the commanded target sent in that period, then the observation
measured at the end of the period: force = tared wrench (fx, fy, fz, tx, ty, tz), state = measured
end-effector xyz. Only `send_action` / `get_observation` (and `reset_to_home`) are used, or the
equivalent `frame` a caller passes (the simulated arm's `control_frame`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hapticlog.episode import (
    FPS,
    LATERAL_FRAMES,
    LIFT_FRAMES,
    PRESS_FRAMES,
    TRANSIT,
    Episode,
    exploration_phases,
    xyz_action,
)
from hapticlog.robots.contact import F64, PRESS_SPEED, Frame, robot_frame, start_exploration
from hapticlog.robots.protocol import ArmRobot

LATERAL_SPEED = 0.05  # m/s, along x
LIFT_CLEARANCE_M = 0.03

_DT = 1.0 / FPS


def advance_exploration(target: F64, i: int) -> None:
    """Move `target` (in place) to frame i's commanded position (steps 3-4)."""
    if i < PRESS_FRAMES:
        target[2] -= PRESS_SPEED * _DT
    elif i < PRESS_FRAMES + LATERAL_FRAMES // 2:
        target[0] += LATERAL_SPEED * _DT
    else:
        target[0] -= LATERAL_SPEED * _DT


def lift_targets(target: F64, z_contact: float, frames: int = LIFT_FRAMES) -> list[F64]:
    """Step 5: the targets that lift the sponge clear after the exploration."""
    z0, z1 = target[2], z_contact + LIFT_CLEARANCE_M
    out: list[F64] = []
    for j in range(1, frames + 1):
        u = j / frames
        # smoothstep: no velocity jump at the end
        out.append(np.array([target[0], target[1], z0 + (z1 - z0) * u * u * (3.0 - 2.0 * u)]))
    return out


def explore(
    robot: ArmRobot, frame: Frame | None = None, *, record_lift: bool = False, lift_frames: int = LIFT_FRAMES
) -> Episode:
    """Steps 1-5 on `robot`; `frame` is its control period (hapticlog.robots.contact.Frame), by
    default `send_action` then `get_observation`. The recorder's workers pass the simulated arm's
    `control_frame`: the same values without a dict per call (docs/benchmarks.md). The episode is
    the 400 exploration frames, then with `record_lift` the lift's (phase `transit`)."""
    frame = frame or robot_frame(robot)
    target, z_contact = start_exploration(robot, frame)
    sent: list[Sequence[float]] = []
    measured: list[Sequence[float]] = []
    for i in range(PRESS_FRAMES + LATERAL_FRAMES):
        advance_exploration(target, i)
        a, o = frame(target)
        sent.append(a)
        measured.append(o)
    phases = exploration_phases()
    for lift in lift_targets(target, z_contact, lift_frames):
        if record_lift:
            a, o = frame(lift)
            sent.append(a)
            measured.append(o)
        else:  # no measurement: a lab sensor's noise draws stay the ones the study's runs drew
            robot.send_action(xyz_action(lift))
    if record_lift:
        phases = np.r_[phases, np.full(lift_frames, TRANSIT)]
    # One conversion per episode, not one row assignment per frame; float64 as the rows were.
    obs = np.array(measured, dtype=float)
    return Episode(obs[:, 3:], obs[:, :3], np.array(sent, dtype=float), phases)

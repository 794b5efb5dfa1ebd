"""The simulated KUKA iiwa wiping arm, with the interface of a LeRobot `Robot` but no lerobot import.

`hapticlog.robots.PyBulletIiwa` is this arm registered as LeRobot robot type `pybullet_iiwa`. The
recorder's own simulation workers use `SimArm` directly: importing lerobot.robots imports torch
(~3-6 s here), which simulating and recording do not use.

Actions and observations are flat dicts of floats:

* action `{"x", "y", "z"}`: end-effector (sponge contact-face centre) target, m, world frame; the
  sponge orientation is fixed (face down). `send_action` sets the target and advances one 10 ms
  control period (physics substeps) and returns the action sent.
* observation `{"x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"}`: measured end-effector
  position and the tared wrist wrench applied by the environment on the sponge, in world-aligned
  axes (+z = table normal, up; torque about the flange face). `get_observation` reads the current
  measurement without advancing time (except in kinaesthetic mode, below).

Kinaesthetic mode (the paper's gravity-compensation demonstrations). On a real arm this is a driver
flag: the arm goes compliant, a person moves it, and the recorder only calls `get_observation` at
100 Hz. The simulated arm has no person, so `start_kinaesthetic(follower)` takes the person as a
callable: `follower(observation) -> {"x", "y", "z"}` (or a 3-sequence), the position the hand moves
the flange to next. While the mode is on, every `get_observation()` call asks the follower for the
hand's next position given the latest measurement, lets the arm follow it for one control period
(the hand holding the flange is modelled as a stiff position source acting through the same
servo), and returns the new measurement; `send_action` is refused (a compliant arm takes no
commands). `stop_kinaesthetic()` returns to position control, holding the current target. The last
hand position is available as `last_kinaesthetic_target`.

Sim-only extras: `set_sponge(sponge)`, `reset_to_home()` (exact, deterministic reset and tare),
`table_height`, `home_position`, `scene`. Like any robot may, it declares `hard_limits`
(`IIWA_HARD_LIMITS`), the ceiling of every replay's safety limits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hapticlog.episode import POSITION_NAMES
from hapticlog.errors import HapticlogError
from hapticlog.limits import HardLimits
from hapticlog.robots.protocol import OBSERVATION_NAMES, ArmFeatures, NeedsNoCalibration, action_xyz
from hapticlog.robots.sim.scene import DEFAULT_PHYSICS_HZ, DEFAULT_TABLE_HEIGHT, WipingScene
from hapticlog.sponges import GRID, Sponge
from hapticlog.workspace import check_table_height

F64 = npt.NDArray[np.float64]

DEFAULT_SPONGE = GRID["k2-f2"]
_DEFAULT = DEFAULT_SPONGE
_POS = POSITION_NAMES
_OBS = OBSERVATION_NAMES

Follower = Callable[[dict[str, float]], Any]

# The arm's and the sensor's own limits. KUKA publishes joint limits only, so the Cartesian ones are
# derived: pybullet_data's kuka_iiwa model has the LBR iiwa 14 R820's geometry, whose axis speeds are
# 85/85/100/75/130/135/135 deg/s (KUKA LBR iiwa brochure, p. 30) and axis accelerations
# 8.57/8.57/8.74/11.36/12.23/15.72/15.72 rad/s^2 (measured, C. Larsen, Chalmers 2019; both as in
# Drake's iiwa model). The end effector's speed at joints q is at most sum_i limit_i |J_i(q)| (J_i:
# linear Jacobian columns at the sponge face); at IK solutions over the default workspace box (sponge
# face down, 3-7 points per axis) that bound is at least 2.37 m/s and 14.9 m/s^2 (at rest), rounded
# down to 2.0 and 12 here, a margin for the other joint solutions of the redundant arm
# (tests/test_replay_safety.py recomputes it). The simulated wrist sensor is declared with an ATI
# Axia80-M20's rated range (calibration SI-500-20: Fx, Fy 500 N, Fz 900 N; the smaller is the ceiling).
# The box and the start jump (the lab iiwa inherits all of these):
# * below the table: 0.08 m = the sponge's thickness (0.04 m, SPONGE_SIZE) plus a press depth as
#   large again (the exploration's press goes 0.02 m past contact; the study, hapticlog.study.config,
#   plays generated motions with this 0.08 m box). Deeper targets only drive the arm into the table.
# * above the table: 0.75 m. The face-down sponge face is at most 0.166 m below the wrist (A6 to
#   link 7 0.081 m, flange 0.045 m, sponge 0.04 m), the wrist at most 0.82 m (A2-A4-A6, the R820's
#   0.42 + 0.40 m) from the shoulder at 0.36 m over the base at the origin; over the table's nearest
#   point (0.30 m away) that puts the face at most 0.36 + sqrt(0.82^2 - 0.3^2) - 0.166 = 0.957 m,
#   0.757 m above the 0.20 m table top, rounded down: the arm cannot reach higher over the table.
# * start jump: 0.02 m = the hard speed limit (2.0 m/s) for one 100 Hz frame; a bigger first step
#   is faster than the arm can move.
IIWA_JOINT_SPEED_DEG_S = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)
IIWA_JOINT_ACCELERATION_RAD_S2 = (8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72)
IIWA_HARD_LIMITS = HardLimits(
    max_speed=2.0,
    max_acceleration=12.0,
    max_force=500.0,
    max_below_table=0.08,
    max_above_table=0.75,
    max_start_jump=0.02,
    source="KUKA LBR iiwa 14 R820 axis limits through its Jacobian over the workspace and its reach over the "
    "table; F/T sensor rated 500 N; the sponge 0.04 m thick",
)


class ArmScene(Protocol):
    """What SimArm drives: WipingScene, or the lab bench's LabScene wrapping one."""

    @property
    def home_position(self) -> F64: ...
    def set_sponge(self, stiffness: float, lateral_friction: float, spinning_friction: float) -> None: ...
    def reset_to_home(self) -> None: ...
    def step(self, target: F64 | Sequence[float]) -> None: ...
    def tcp_position(self) -> F64: ...
    def wrench(self) -> F64: ...
    def measure(self) -> tuple[float, ...]: ...  # tcp_position() then wrench(), as 9 floats
    def close(self) -> None: ...


@dataclasses.dataclass
class SimArmConfig:
    gui: bool = False
    physics_hz: int = DEFAULT_PHYSICS_HZ
    table_height: float = DEFAULT_TABLE_HEIGHT
    stiffness: float = _DEFAULT.stiffness
    lateral_friction: float = _DEFAULT.lateral_friction
    spinning_friction: float = _DEFAULT.spinning_friction
    # No pacing field: the simulation runs as fast as it can and the recorder or player paces it
    # (`--realtime`, hapticlog.robots.pacing.PacedRobot), as it does a real arm.

    def __post_init__(self) -> None:
        check_table_height(self.table_height)  # at configuration, before any dataset is made


class SimArm(ArmFeatures, NeedsNoCalibration):
    name = "pybullet_iiwa"
    hard_limits = IIWA_HARD_LIMITS  # the ceiling of every replay's safety limits

    def __init__(self, config: SimArmConfig):
        self.config = config
        self.scene: ArmScene | None = None
        self._follower: Follower | None = None
        self.last_kinaesthetic_target: F64 | None = None
        Sponge(config.stiffness, config.lateral_friction, config.spinning_friction)  # validate early

    # -- lifecycle -------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.scene is not None

    def connect(self, calibrate: bool = True) -> None:
        if self.is_connected:
            from lerobot.utils.errors import DeviceAlreadyConnectedError  # LeRobot's, as its robots raise

            raise DeviceAlreadyConnectedError(f"{self} already connected")
        self.scene = self._make_scene()

    def _make_scene(self) -> ArmScene:
        """The scene connect() builds from the config (the lab arm builds its own)."""
        c = self.config
        return WipingScene(
            gui=c.gui,
            physics_hz=c.physics_hz,
            table_height=c.table_height,
            stiffness=c.stiffness,
            lateral_friction=c.lateral_friction,
            spinning_friction=c.spinning_friction,
        )

    def disconnect(self) -> None:
        self._scene().close()
        self.scene = None
        self._follower = None

    def _scene(self) -> ArmScene:
        if self.scene is None:
            from lerobot.utils.errors import DeviceNotConnectedError  # LeRobot's, as its robots raise

            raise DeviceNotConnectedError(f"{self} is not connected. Run `.connect()` first.")
        return self.scene

    # -- I/O -------------------------------------------------------------------------------------
    def _measure(self) -> dict[str, float]:
        return dict(zip(_OBS, self._scene().measure(), strict=True))

    def _felt(self) -> dict[str, float]:
        """What the kinaesthetic hand feels: here the measurement itself (the lab arm overrides it)."""
        return self._measure()

    def get_observation(self) -> dict[str, float]:
        s = self._scene()
        if self._follower is not None:
            target = action_xyz(self._follower(self._felt()))
            self.last_kinaesthetic_target = target
            s.step(target)
        return self._measure()

    def _commandable_scene(self) -> ArmScene:
        """The scene (connected), refusing a command while the arm is in kinaesthetic mode."""
        s = self._scene()
        if self._follower is not None:
            raise HapticlogError("the arm is in kinaesthetic (gravity-compensation) mode and takes no commands")
        return s

    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        s = self._commandable_scene()
        target = action_xyz(action)
        s.step(target)
        return dict(zip(_POS, target.tolist(), strict=True))

    def control_frame(self, target: F64 | Sequence[float]) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """`send_action` of the position `target` (a 3-sequence, m) then `get_observation`, as the
        values sent (x, y, z) and measured (OBSERVATION_NAMES' order), without building either dict:
        the recorder's exploration loop (hapticlog.record.exploration) runs on it. Position control only."""
        s = self._commandable_scene()
        sent = (float(target[0]), float(target[1]), float(target[2]))
        if not all(map(math.isfinite, sent)):
            raise HapticlogError(f"action {list(sent)} is not finite")
        s.step(sent)
        return sent, s.measure()

    # -- sim-only extras -------------------------------------------------------------------------
    def set_sponge(self, sponge: Sponge) -> None:
        self._scene().set_sponge(sponge.stiffness, sponge.lateral_friction, sponge.spinning_friction)

    def reset_to_home(self) -> None:
        self._follower = None
        self._scene().reset_to_home()

    @property
    def table_height(self) -> float:
        return self.config.table_height

    @property
    def home_position(self) -> F64:
        return self._scene().home_position.copy()

    def start_kinaesthetic(self, follower: Follower) -> None:
        self._scene()
        self._follower = follower

    def stop_kinaesthetic(self) -> None:
        self._follower = None

    @property
    def kinaesthetic(self) -> bool:
        return self._follower is not None

"""A Franka Research 3 arm driven through franky (libfranka's Python client), registered as the LeRobot
robot type `franka_fr3` (docs/robots.md).

What hapticlog needs of an arm (hapticlog.robots.protocol) over libfranka's own network protocol, so the
driver is tested against `franky-sim` (a MuJoCo server speaking that protocol on loopback) exactly as it
talks to a real arm:

* action `{"x", "y", "z"}`: the sponge's contact-face centre, m, in the arm's base frame (hapticlog's
  world: +z up, the table top at `table_height`). The face is `tool_offset` beyond franky's end-effector
  frame along its z axis; the orientation is held face down. A target is handed to a streaming Cartesian
  impedance controller (franky's `CartesianImpedanceTracker`, 1 kHz inside libfranka) with the velocity
  of the last step as feed-forward; `send_action` never blocks. A target outside the workspace box is
  refused before anything is sent; a step longer than `max_relative_target` is clipped to it (as LeRobot's
  own arms do) and the clipped action is returned.
* observation `{"x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"}`: the measured face position and the
  wrench the environment applies on the sponge, world-aligned (pressing on the table gives fz > 0). The
  wrench is a wrist F/T sensor's when `ft_sensor=netft:HOST` is given (hapticlog.robots.netft; its frame
  rotated into the base frame through the measured end-effector orientation, torques about the sensor
  origin), else libfranka's estimate `O_F_ext_hat_K` negated (libfranka reports the wrench the arm
  exerts, libfranka issue #26), with torques about the stiffness frame K, which is the end-effector frame
  by default: set that frame at the sponge mount (the flange face of hapticlog's convention). Read at
  the moment of the call; tared by `tare()` (which `connect()` runs in free air).
* `execute=False` (the default) is a dry run: the arm is connected and read, and `send_action` and the
  guiding mode are refused in one line naming `--robot.execute=true`. `hapticlog replay --execute` and
  `record demo --execute` set it; LeRobot's CLIs take `--robot.execute=true`.
* Safety: franky's collision thresholds (the arm's own reflex, checked at 1 kHz) are set from
  `force_limit` at connect, and from the replay's force limit (`set_force_reflex`, `REFLEX_MARGIN` above
  it so hapticlog's soft stop acts first); a reflex, a controller error or a lost connection raises
  `ArmFault`, one line, on the next call. libfranka's real-time requirement is enforced (`realtime=auto`)
  unless the host is a loopback address, where only a simulator can be.
* Kinaesthetic demonstrations (`start_kinaesthetic`): the translational stiffness goes to zero and the
  orientation stays held, so a person guides the sponge by hand in x, y, z against a little damping while
  libfranka compensates gravity; every `get_observation` is then the measurement of where they moved it.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import os
import socket
import time
from typing import Any

import numpy as np
from lerobot.robots.config import RobotConfig
from lerobot.robots.robot import Robot

from hapticlog.episode import POSITION_NAMES
from hapticlog.errors import HapticlogError
from hapticlog.limits import UNDECLARED_HARD_LIMITS, SafetyLimits
from hapticlog.robots.netft import NetFT, parse_address
from hapticlog.robots.protocol import OBSERVATION_NAMES, ArmFeatures, NeedsNoCalibration, action_xyz

_POS = POSITION_NAMES
_OBS = OBSERVATION_NAMES
PERIOD = 0.01  # s, hapticlog's control period (100 Hz)
# The face-down orientation: 180 degrees about x (franky's quaternions are x, y, z, w), the pose
# franky-sim's FR3 starts in, with the hand's z axis pointing at the table.
FACE_DOWN = (1.0, 0.0, 0.0, 0.0)
# Collision thresholds above the replay's force limit: hapticlog's monitor (hold, then lift clear) acts
# first; the arm's reflex (a hard stop) only if the force overshoots between two 10 ms checks.
REFLEX_MARGIN = 1.25
# m, base-frame z of a table the FR3 can wipe face down: an arm on the table itself has it near 0,
# one on a pedestal below 0 (its reach is 855 mm, Franka's FR3 datasheet)
TABLE_RANGE = (-0.5, 0.7)
# libfranka's documented ranges for Cartesian impedance (franka::Robot::setCartesianImpedance):
# translation 10-3000 N/m, rotation 1-300 N m/rad
MAX_STIFFNESS, MAX_ROTATIONAL_STIFFNESS = 3000.0, 300.0
# FR3 joint torque limits, N m (Franka's FR3 robot and interface specifications): no collision
# threshold above them
JOINT_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
# hapticlog's ceiling on the force reflex: the paper's demonstrations press tens of newtons, and a
# sponge pressed past 100 N is a collision, not a wipe
MAX_FORCE_LIMIT = 100.0
FCI_COMMAND_PORT = 1337  # libfranka's TCP command port on the control box
CONNECT_TIMEOUT = 3.0  # s, the reachability check before libfranka's own (which waits about a minute)
SETTLED_JOINT_SPEED = 1e-3  # rad/s: the arm is at rest after the move home
SETTLE_TIMEOUT = 3.0  # s
GUIDING_DAMPING = 20.0  # N s/m, translational, while a person guides the arm (no stiffness)


class ArmFault(HapticlogError):
    """The arm stopped on its own (a reflex, a controller error) or the connection to it was lost."""


@RobotConfig.register_subclass("franka_fr3")
@dataclasses.dataclass
class FrankaFR3Config(RobotConfig):
    host: str = "172.16.0.2"  # the arm's FCI address (Franka's default for the control box)
    execute: bool = False  # dry run unless true: connected and read, never moved
    # m, base-frame z of the table top: required (no default a real table could silently disagree with);
    # measure it by touching the table with the sponge face
    table_height: float | None = None
    # the workspace box (m, base frame); None: the table footprint, 4 cm below to 30 cm above its top
    box_min: tuple[float, float, float] | None = None
    box_max: tuple[float, float, float] | None = None
    tool_offset: float = 0.04  # m from franky's end-effector frame to the sponge face (the sponge's thickness)
    home_x: float = 0.55  # m, where connect() puts the face (execute only): over the table, like the sim's home
    home_y: float = 0.0
    home_clearance: float = 0.01  # m above the table top at home (the exploration descends at most 20 mm)
    # N, franky's force collision threshold (the arm's reflex); a replay's force limit may be at most
    # force_limit / REFLEX_MARGIN (60 N: hapticlog's default), so hapticlog's soft stop comes first
    force_limit: float = 75.0
    torque_limit: float = 20.0  # N m, franky's joint-torque collision threshold
    stiffness: float = 3000.0  # N/m, translational impedance while tracking (Franka's recommended maximum)
    rotational_stiffness: float = 150.0  # N m/rad, holds the face down
    max_relative_target: float = (
        0.0025  # m per 10 ms step (0.25 m/s, hapticlog's speed limit): longer steps are clipped
    )
    realtime: str = (
        "auto"  # auto: enforce libfranka's real-time requirement unless the host is loopback; enforce; ignore
    )
    home_dynamics: float = 0.1  # franky's relative dynamics factor for the motion home
    # a wrist F/T sensor instead of libfranka's estimate: netft:HOST[:PORT] (ATI Net F/T, RDT over UDP)
    ft_sensor: str | None = None
    ft_counts_per_force: float = 1e6  # the sensor's calibration (its web page: "counts per force")
    ft_counts_per_torque: float = 1e6
    ft_yaw_deg: float = 0.0  # the sensor frame's rotation about the end-effector z axis, degrees

    @property
    def enforces_realtime(self) -> bool:
        """libfranka's real-time requirement is enforced: `enforce`, or `auto` on a real arm (not
        loopback). Where it is not (a simulator), the caller's thread scheduling is also kept."""
        return self.realtime == "enforce" or (self.realtime == "auto" and not _is_loopback(self.host))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.table_height is None:
            raise ValueError(
                "table_height is required for a real arm: the base-frame z of the table top in metres "
                "(touch the table with the sponge face and read z)"
            )
        if not (math.isfinite(self.table_height) and TABLE_RANGE[0] <= self.table_height <= TABLE_RANGE[1]):
            raise ValueError(
                f"table_height must be within {TABLE_RANGE[0]} .. {TABLE_RANGE[1]} m of the arm's base "
                f"(the FR3's face-down reach), got {self.table_height}"
            )
        if self.realtime not in ("auto", "enforce", "ignore"):
            raise ValueError(f"realtime={self.realtime!r}: use auto, enforce or ignore")
        if self.realtime == "ignore" and not _is_loopback(self.host):
            raise ValueError(
                f"realtime=ignore is only for a simulator on a loopback address; {self.host} is a real arm, "
                "which libfranka must drive from a real-time kernel (docs/robots.md)"
            )
        for name, ceiling in (
            ("tool_offset", 0.3),
            ("force_limit", MAX_FORCE_LIMIT),
            ("torque_limit", max(JOINT_TORQUE_LIMITS)),
            ("stiffness", MAX_STIFFNESS),
            ("rotational_stiffness", MAX_ROTATIONAL_STIFFNESS),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= ceiling):
                raise ValueError(f"{name} must be a positive number at most {ceiling:g}, got {value}")
        if not (0 < self.max_relative_target <= 0.0025):
            raise ValueError(f"max_relative_target must be in (0, 0.0025] m per step, got {self.max_relative_target}")
        if not (0 < self.home_dynamics <= 1):
            raise ValueError(f"home_dynamics must be in (0, 1], got {self.home_dynamics}")
        if not (0 < self.home_clearance <= 0.02):
            raise ValueError(
                f"home_clearance must be in (0, 0.02] m (the exploration descends at most 20 mm), got {self.home_clearance}"
            )
        if self.ft_sensor is not None:
            parse_address(self.ft_sensor)
        for name in ("ft_counts_per_force", "ft_counts_per_torque"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive finite number, got {getattr(self, name)}")
        box = self.limits()  # the box: refused here, before anything connects
        home = (self.home_x, self.home_y, self.table_height + self.home_clearance)
        if not box.in_box(home):
            raise ValueError(
                f"the home position {[round(v, 4) for v in home]} m is outside the workspace box "
                f"{_rounded(box.box_min)} .. {_rounded(box.box_max)} m; move home_x/home_y or the box"
            )

    def limits(self) -> SafetyLimits:
        """The driver's own box (its default as hapticlog's replay box on this table)."""
        assert self.table_height is not None  # required (__post_init__)
        table = SafetyLimits.for_table(self.table_height)
        lo = table.box_min if self.box_min is None else self.box_min
        hi = table.box_max if self.box_max is None else self.box_max
        try:
            return dataclasses.replace(table, box_min=lo, box_max=hi)
        except HapticlogError as err:
            raise ValueError(str(err)) from None


def _rounded(v) -> list[float]:
    return [round(float(x), 4) for x in v]


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


class FrankaFR3(ArmFeatures, NeedsNoCalibration, Robot):  # the wrench is tared at connect
    config_class = FrankaFR3Config
    name = "franka_fr3"

    def __init__(self, config: FrankaFR3Config):
        super().__init__(config)
        self.config = config
        self.cameras: dict = {}  # LeRobot's loops size their image writers by len(robot.cameras)
        self._box = config.limits()
        self._arm: Any = None  # franky.Robot once connected
        self._tracker: Any = None  # the streaming impedance controller, started by the first command
        self._target: np.ndarray | None = None  # last commanded face position
        self._tare = np.zeros(6)
        self._kinaesthetic = False
        self._reflex_force = config.force_limit
        self._ft: NetFT | None = None
        self.hard_limits = dataclasses.replace(
            UNDECLARED_HARD_LIMITS,
            max_force=config.force_limit / REFLEX_MARGIN,
            source="franka_fr3: hapticlog's default speed and box limits; force at the robot option force_limit / 1.25 (the arm's reflex)",
        )

    # -- LeRobot's Robot interface ------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return self._arm is not None

    @property
    def table_height(self) -> float:
        assert self.config.table_height is not None  # required (FrankaFR3Config.__post_init__)
        return self.config.table_height

    @property
    def home_position(self) -> np.ndarray:
        c = self.config
        return np.array([c.home_x, c.home_y, self.table_height + c.home_clearance])

    @property
    def workspace_box(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The driver's own box (options box_min/box_max): replays plan inside it (player.default_limits)."""
        return self._box.box_min, self._box.box_max

    @property
    def start_on_execute(self) -> np.ndarray | None:
        """Where a replay starts when executing: connect() moves home first (the dry run plans from here)."""
        return self.home_position

    def connect(self, calibrate: bool = True) -> None:
        if self._arm is not None:
            from lerobot.utils.errors import DeviceAlreadyConnectedError

            raise DeviceAlreadyConnectedError(f"{self} already connected")
        try:
            import franky
        except ImportError as err:
            raise HapticlogError(f"franka_fr3 needs franky-control (pip install franky-control): {err}") from None
        c = self.config
        realtime = franky.RealtimeConfig.Enforce if c.enforces_realtime else franky.RealtimeConfig.Ignore
        _check_reachable(c.host)
        with self._faults("connecting"):
            arm = franky.Robot(c.host, realtime_config=realtime, relative_dynamics_factor=c.home_dynamics)
        self._arm = arm
        try:
            if c.ft_sensor is not None:
                host, port = parse_address(c.ft_sensor)
                self._ft = NetFT(host, port, c.ft_counts_per_force, c.ft_counts_per_torque)
                self._ft.start()  # before anything moves: a sensor that does not answer stops us here
            if c.execute:  # a dry run only reads: no error recovery, no thresholds, no motion
                with self._faults("recovering from the arm's last error"):
                    arm.recover_from_errors()
                self._set_collision_thresholds(c.force_limit)
                self.go_home()
            self.tare()
        except BaseException:
            self._arm = None
            self._stop_sensor()
            del arm  # this frame outlives the call in the traceback: it must not hold the connection
            raise

    def disconnect(self) -> None:
        """Stop the controller (the arm holds still under libfranka's own brakes/idle), then let go."""
        if self._arm is None:
            return
        try:
            self._stop_tracker()
        finally:
            arm, self._arm = self._arm, None
            self._kinaesthetic = False
            self._stop_sensor()
            _release(arm)

    def get_observation(self) -> dict[str, float]:
        self._connected()
        with self._faults("reading the arm"):
            state = self._arm.state
            pose = self._arm.current_pose.end_effector_pose
        wrench = self._wrench(state, pose.quaternion) - self._tare
        if self._tracker is not None and not self._arm.is_in_control:
            self._raise_fault()
        face = self._face(np.asarray(pose.translation, dtype=float), pose.quaternion)
        return dict(zip(_OBS, [*face.tolist(), *wrench.tolist()], strict=True))

    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        self._connected()
        if self._kinaesthetic:
            raise HapticlogError("the arm is in kinaesthetic (guiding) mode and takes no commands")
        target = action_xyz(action)
        if not self._box.in_box(target):
            raise HapticlogError(
                f"franka_fr3: target {np.round(target, 4).tolist()} m is outside the workspace box "
                f"{np.round(self._box.box_min, 4).tolist()} .. {np.round(self._box.box_max, 4).tolist()} m "
                "(robot options box_min/box_max); nothing was sent"
            )
        if not self.config.execute:
            raise HapticlogError(
                "franka_fr3 is in dry run (execute=false): nothing was moved; pass --robot.execute=true "
                "(hapticlog: --execute) to move the arm"
            )
        previous = self._target if self._target is not None else self._measured_face()
        step = target - previous
        length = float(np.linalg.norm(step))
        if length > self.config.max_relative_target:
            target = previous + step * (self.config.max_relative_target / length)
        self._ensure_tracker()
        import franky

        with self._faults("commanding the arm"):
            if not self._arm.is_in_control:
                self._raise_fault()
            velocity = (target - previous) / PERIOD
            self._tracker.set_target(self._ee_pose(target), franky.Twist(velocity, [0.0, 0.0, 0.0]))
        self._target = target
        return dict(zip(_POS, target.tolist(), strict=True))

    # -- hapticlog's extras -------------------------------------------------------------------

    def tare(self) -> None:
        """Zero the wrench where the arm is now (in free air, before an exploration)."""
        self._connected()
        samples = []
        for _ in range(10):
            with self._faults("reading the arm"):
                state = self._arm.state
                quaternion = self._arm.current_pose.end_effector_pose.quaternion
            samples.append(self._wrench(state, quaternion))
            time.sleep(0.002)
        self._tare = np.mean(samples, axis=0)

    def set_force_reflex(self, max_force: float) -> None:
        """franky's collision thresholds from a replay's force limit: REFLEX_MARGIN above it, never above
        force_limit; joint torques at torque_limit."""
        self._set_collision_thresholds(min(max_force * REFLEX_MARGIN, self.config.force_limit))

    def _set_collision_thresholds(self, force: float) -> None:
        self._connected()
        torque = self.config.torque_limit
        joints = [min(torque, limit) for limit in JOINT_TORQUE_LIMITS]
        with self._faults("setting the collision thresholds"):
            self._arm.set_collision_behavior(joints, [force, force, force, torque, torque, torque])
        self._reflex_force = force

    @property
    def reflex_force(self) -> float:
        return self._reflex_force

    @property
    def kinaesthetic(self) -> bool:
        return self._kinaesthetic

    def start_kinaesthetic(self, follower=None) -> None:
        """Guiding mode: no translational stiffness (a person moves the sponge), the face held down."""
        if follower is not None:
            raise HapticlogError("franka_fr3 is a real arm: a person guides it, there is no simulated follower")
        self._connected()
        if not self.config.execute:
            raise HapticlogError(
                "franka_fr3 is in dry run (execute=false): the guiding mode drives the arm's torques; pass "
                "--robot.execute=true (hapticlog: --execute)"
            )
        self._ensure_tracker()
        with self._faults("starting the guiding mode"):
            self._tracker.set_target(self._ee_pose(self._measured_face()))
            d = GUIDING_DAMPING
            self._tracker.set_gains(
                translational_stiffness=0.0, damping=[d, d, d, *[2 * math.sqrt(self.config.rotational_stiffness)] * 3]
            )
        self._kinaesthetic = True

    def stop_kinaesthetic(self) -> None:
        """Back to tracking, holding where the person left the sponge."""
        if not self._kinaesthetic:
            return
        self._kinaesthetic = False
        face = self._measured_face()
        with self._faults("ending the guiding mode"):
            from franky import CRITICAL

            self._tracker.set_target(self._ee_pose(face))
            self._tracker.set_gains(translational_stiffness=self.config.stiffness, damping=CRITICAL)
        self._target = face

    # -- internals ----------------------------------------------------------------------------

    def _connected(self) -> None:
        """Refuse when not connected. Methods use self._arm, never a local copy of it: a frame kept by an
        exception's traceback would otherwise keep the connection open after disconnect() (_release)."""
        if self._arm is None:
            from lerobot.utils.errors import DeviceNotConnectedError

            raise DeviceNotConnectedError(f"{self} is not connected. Run `.connect()` first.")

    def _face(self, ee_translation: np.ndarray, quaternion) -> np.ndarray:
        # the end-effector frame's z axis in the base frame, times the offset to the sponge face
        return ee_translation + self.config.tool_offset * _rotation(quaternion)[:, 2]

    def _wrench(self, state, quaternion) -> np.ndarray:
        """Untared, world-aligned wrench on the sponge: the wrist sensor's, or libfranka's estimate."""
        if self._ft is None:
            return 0.0 - np.asarray(state.O_F_ext_hat_K, dtype=float)  # 0.0 -: no -0.0
        yaw = math.radians(self.config.ft_yaw_deg)
        sensor_to_ee = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]])
        rotation = _rotation(quaternion) @ sensor_to_ee
        reading = self._ft.read()
        return np.concatenate([rotation @ reading[:3], rotation @ reading[3:]])

    def _stop_sensor(self) -> None:
        sensor, self._ft = self._ft, None
        if sensor is not None:
            sensor.stop()

    def _ee_pose(self, face: np.ndarray):
        import franky

        down = np.array([0.0, 0.0, -1.0])  # FACE_DOWN's z axis
        return franky.Affine((face - self.config.tool_offset * down).tolist(), list(FACE_DOWN))

    def _measured_face(self) -> np.ndarray:
        return np.array([self.get_observation()[k] for k in _POS])

    def go_home(self) -> None:
        """The planned motion to the home pose (face down over the table), then wait until the arm is at
        rest; before each exploration on a real arm (hapticlog.record.exploration), then tare."""
        import franky

        self._connected()
        if not self.config.execute:
            raise HapticlogError(
                "franka_fr3 is in dry run (execute=false): going home moves the arm; pass "
                "--robot.execute=true (hapticlog: --execute)"
            )
        if self._kinaesthetic:
            self.stop_kinaesthetic()
        self._stop_tracker()  # the planned motion would preempt the streaming controller
        with self._faults("moving home"):
            self._arm.move(franky.CartesianMotion(self._ee_pose(self.home_position)))
            # The planned motion ends on its reference, not with the arm at rest: a controller started
            # while it still moves takes over that motion (measured on franky-sim: a 6-8 mm kick when the
            # impedance controller starts right after the move, under 0.1 mm once settled).
            deadline = time.monotonic() + SETTLE_TIMEOUT
            while np.abs(np.asarray(self._arm.state.dq)).max() > SETTLED_JOINT_SPEED and time.monotonic() < deadline:
                time.sleep(0.01)
        self._target = None

    def _ensure_tracker(self) -> None:
        if self._tracker is not None and self._arm.is_in_control:
            return
        if self._tracker is not None:
            self._raise_fault()
        import franky

        c = self.config
        with self._faults("starting the impedance controller"):
            self._tracker = franky.CartesianImpedanceTracker(
                self._arm, translational_stiffness=c.stiffness, rotational_stiffness=c.rotational_stiffness
            )

    def _stop_tracker(self) -> None:
        tracker, self._tracker = self._tracker, None
        if tracker is None:
            return
        with self._faults("stopping the controller"):
            tracker.stop()

    def _raise_fault(self):
        """The controller ended on its own: libfranka's stored error (a reflex, a limit) as one line."""
        self._tracker = None
        reason = "the controller stopped"
        try:
            self._arm.join_motion(timeout=0.5)
        except Exception as err:  # franky's ControlException carries libfranka's reason
            reason = _one_line(err)
        what = "lost the connection to the arm" if _is_connection_loss(reason) else "the arm stopped"
        raise ArmFault(f"franka_fr3 at {self.config.host}: {what}: {reason}; the motion was aborted")

    def _faults(self, doing: str):
        return _FrankyFaults(self.config.host, doing, keep_scheduling=not self.config.enforces_realtime)


class _FrankyFaults:
    """franky's exceptions (network, control, realtime, command) inside a block as one ArmFault line.

    With real-time relaxed (a simulator on loopback), also the calling thread's scheduling: libfranka
    puts the thread that calls it under SCHED_FIFO 99 whenever it can (as root it can), and that
    thread, and every thread and process it starts afterwards, then runs ahead of everything else on
    the machine (in the test suite: the whole pytest worker, starving the other one). A real arm
    keeps what libfranka sets."""

    def __init__(self, host: str, doing: str, keep_scheduling: bool = False) -> None:
        self.host, self.doing = host, doing
        self._scheduling = (os.sched_getscheduler(0), os.sched_getparam(0)) if keep_scheduling else None

    def __enter__(self):
        return self

    def __exit__(self, kind, err, tb):
        if self._scheduling is not None and os.sched_getscheduler(0) != self._scheduling[0]:
            os.sched_setscheduler(0, *self._scheduling)
        if err is None or isinstance(err, HapticlogError) or not isinstance(err, Exception):
            return False
        import franky

        franky_errors = (franky.Exception, franky.NetworkException, franky.ControlException, RuntimeError)
        if not isinstance(err, franky_errors):
            return False
        lost = isinstance(err, franky.NetworkException) or _is_connection_loss(str(err))
        if self.doing == "connecting":
            raise ArmFault(f"franka_fr3 at {self.host}: cannot connect: {_one_line(err)}") from None
        what = "lost the connection" if lost else "failed"
        hint = ""
        if isinstance(err, franky.RealtimeException) or "realtime" in str(err).lower():
            hint = " (libfranka needs a real-time kernel on a real arm: docs/robots.md)"
        raise ArmFault(f"franka_fr3 at {self.host}: {self.doing} {what}: {_one_line(err)}{hint}") from None


def _release(arm) -> None:
    """Close the connection now: libfranka closes it only when its Robot is destroyed, and a frame kept
    by an exception's traceback (a refused command, say) can keep it alive until the cyclic garbage
    collector runs. Until then the control box (and franky-sim) serves no other client."""
    import gc
    import sys

    if sys.getrefcount(arm) > 2:  # this function's argument and getrefcount's own
        del arm
        gc.collect()


def _check_reachable(host: str) -> None:
    """A TCP connection to the control box's command port, within CONNECT_TIMEOUT: a wrong address
    fails here in seconds, where libfranka would wait about a minute and blame the network."""
    try:
        with socket.create_connection((host, FCI_COMMAND_PORT), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as err:
        reason = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ArmFault(
            f"franka_fr3: cannot reach {host}:{FCI_COMMAND_PORT} within {CONNECT_TIMEOUT:g} s ({reason}); "
            "is host the control box's FCI address, the workstation on its network, FCI active in Desk?"
        ) from None


def _rotation(quaternion) -> np.ndarray:
    """The rotation matrix of a unit quaternion in franky's order (x, y, z, w: scipy's too)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()


def _is_connection_loss(reason: str) -> bool:
    """libfranka's words for a lost link (its UDP state stream timing out, a closed TCP socket)."""
    return any(w in reason.lower() for w in ("udp receive", "timeout", "network", "net exception", "connection"))


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:300]

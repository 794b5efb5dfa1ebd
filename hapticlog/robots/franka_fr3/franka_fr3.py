"""A Franka Research 3 arm driven through franky (libfranka's Python client), registered as the LeRobot
robot type `franka_fr3` (docs/robots.md): the driver, with its guiding mode. Its configuration and
validation are in config_franka_fr3, franky's exceptions translated to ArmFault in faults, the
frames between franky's end effector, the sponge face and a wrist sensor in frames.

What hapticlog needs of an arm (hapticlog.robots.protocol) over libfranka's own network protocol, so the
driver is tested against `franky-sim` (a MuJoCo server speaking that protocol on loopback) exactly as it
talks to a real arm:

* action `{"x", "y", "z"}`: the sponge's contact-face centre, m, in the arm's base frame (hapticlog's
  world: +z up, the table top at `table_height`). The face is `tool_offset` beyond franky's end-effector
  frame along its z axis; the orientation is held face down. A target is handed to a streaming Cartesian
  impedance controller (franky's `CartesianImpedanceTracker`, 1 kHz inside libfranka) with the velocity
  of the last step as feed-forward; on a real arm `send_action` never blocks (on a simulator it waits
  for the arm's own clock: `_wait_for_a_simulators_clock`). A target outside the workspace box is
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
import math
import time
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
import numpy.typing as npt
from lerobot.robots.robot import Robot

if TYPE_CHECKING:
    import franky

from hapticlog.episode import POSITION_NAMES
from hapticlog.errors import HapticlogError
from hapticlog.limits import UNDECLARED_HARD_LIMITS
from hapticlog.robots.franka_fr3.config_franka_fr3 import JOINT_TORQUE_LIMITS, REFLEX_MARGIN, FrankaFR3Config
from hapticlog.robots.franka_fr3.faults import ArmFault, FrankyFaults, check_reachable, is_connection_loss, one_line
from hapticlog.robots.franka_fr3.frames import ee_pose, face_position, sensor_to_base
from hapticlog.robots.netft import NetFT, parse_address
from hapticlog.robots.protocol import (
    OBSERVATION_NAMES,
    ArmFeatures,
    Follower,
    NeedsNoCalibration,
    action_xyz,
    clip_step,
)

_POS = POSITION_NAMES
_OBS = OBSERVATION_NAMES
PERIOD = 0.01  # s, hapticlog's control period (100 Hz)
SETTLED_JOINT_SPEED = 1e-3  # rad/s: the arm is at rest after the move home
SETTLE_TIMEOUT = 3.0  # s
SIM_CLOCK_STALL = 1.0  # s of wall time a simulator's clock may stand still before a command goes anyway
GUIDING_DAMPING = 20.0  # N s/m, translational, while a person guides the arm (no stiffness)


class FrankaFR3(ArmFeatures, NeedsNoCalibration, Robot):  # type: ignore[misc]  # LeRobot is untyped; the wrench is tared at connect
    config_class = FrankaFR3Config
    name = "franka_fr3"

    def __init__(self, config: FrankaFR3Config) -> None:
        super().__init__(config)
        self.config = config
        self.cameras: dict[str, Any] = {}  # LeRobot's loops size their image writers by len(robot.cameras)
        self._box = config.limits()
        self._arm: Any = None  # franky.Robot once connected
        self._tracker: Any = None  # the streaming impedance controller, started by the first command
        self._target: npt.NDArray[np.float64] | None = None  # last commanded face position
        self._sent_at: float | None = None  # the arm's clock (s) when it was commanded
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
    def home_position(self) -> npt.NDArray[np.float64]:
        c = self.config
        return np.array([c.home_x, c.home_y, self.table_height + c.home_clearance])

    @property
    def workspace_box(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The driver's own box (options box_min/box_max): replays plan inside it (player.default_limits)."""
        return self._box.box_min, self._box.box_max

    @property
    def start_on_execute(self) -> npt.NDArray[np.float64] | None:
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
        check_reachable(c.host)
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
        face = face_position(np.asarray(pose.translation, dtype=float), pose.quaternion, self.config.tool_offset)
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
        target, _ = clip_step(previous, target, self.config.max_relative_target)
        self._ensure_tracker()
        import franky

        with self._faults("commanding the arm"):
            self._wait_for_a_simulators_clock()
            if not self._arm.is_in_control:  # after the wait: the controller may have ended during it
                self._raise_fault()
            velocity = (target - previous) / PERIOD
            self._tracker.set_target(self._ee_pose(target), franky.Twist(velocity, [0.0, 0.0, 0.0]))
            self._sent_at = self._arm.state.time.to_sec()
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

    def start_kinaesthetic(self, follower: Follower | None = None) -> None:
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

    def _wrench(self, state: franky.RobotState, quaternion: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Untared, world-aligned wrench on the sponge: the wrist sensor's, or libfranka's estimate."""
        if self._ft is None:
            return 0.0 - np.asarray(state.O_F_ext_hat_K, dtype=float)  # 0.0 -: no -0.0
        rotation = sensor_to_base(quaternion, self.config.ft_yaw_deg)
        reading = self._ft.read()
        return np.concatenate([rotation @ reading[:3], rotation @ reading[3:]])

    def _stop_sensor(self) -> None:
        sensor, self._ft = self._ft, None
        if sensor is not None:
            sensor.stop()

    def _ee_pose(self, face: npt.NDArray[np.float64]) -> franky.Affine:
        return ee_pose(face, self.config.tool_offset)

    def _measured_face(self) -> npt.NDArray[np.float64]:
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
        self._sent_at = None

    def _wait_for_a_simulators_clock(self) -> None:
        """On a simulator (real time not enforced), until the arm's clock is PERIOD past the previous
        command. franky-sim runs only as fast as the machine lets it (half speed beside two busy
        processes on two cores) while LeRobot's and hapticlog's loops send a target per 10 ms of wall
        time: unpaced, the arm lags its stream by the machine's load. A real arm's clock is the wall's."""
        if self.config.enforces_realtime or self._sent_at is None:
            return
        due = self._sent_at + PERIOD
        stall = time.monotonic() + SIM_CLOCK_STALL
        arm = self._arm
        while arm.is_in_control and arm.state.time.to_sec() < due and time.monotonic() < stall:
            time.sleep(0.0005)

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
        if tracker is None or not self._arm.is_in_control:  # nothing runs that could be stopped
            return
        with self._faults("stopping the controller"):
            tracker.stop()

    def _raise_fault(self) -> NoReturn:
        """The controller ended on its own: libfranka's stored error (a reflex, a limit) as one line."""
        self._tracker = None
        reason = "the controller stopped"
        try:
            self._arm.join_motion(timeout=0.5)
        except Exception as err:  # franky's ControlException carries libfranka's reason
            reason = one_line(err)
        what = "lost the connection to the arm" if is_connection_loss(reason) else "the arm stopped"
        raise ArmFault(f"franka_fr3 at {self.config.host}: {what}: {reason}; the motion was aborted")

    def _faults(self, doing: str) -> FrankyFaults:
        return FrankyFaults(self.config.host, doing, keep_scheduling=not self.config.enforces_realtime)


def _release(arm: franky.Robot) -> None:
    """Close the connection now: libfranka closes it only when its Robot is destroyed, and a frame kept
    by an exception's traceback (a refused command, say) can keep it alive until the cyclic garbage
    collector runs. Until then the control box (and franky-sim) serves no other client."""
    import gc
    import sys

    if sys.getrefcount(arm) > 2:  # this function's argument and getrefcount's own
        del arm
        gc.collect()

"""The PyBullet wiping scene: a KUKA iiwa with a wrist F/T sensor and a sponge, beside a table.

Pure pybullet + numpy (no torch, no lerobot): worker processes import it. See docs/simulation.md.

Geometry (world frame, metres; +z up, the table normal):

* KUKA iiwa 7-DoF with the F/T sensor joint `ft_sensor` on the flange, the sponge (a 0.10 x 0.07 x
  0.04 m box of 0.05 kg) below it and the `tcp` link at the centre of its contact face
  (hapticlog.robots.sim.model: the extended URDF), fixed base at the origin.
* Table: a static box, top face at `table_height` (default 0.20 m), spanning x in [0.30, 0.90],
  y in [-0.40, 0.40].
* Only the sponge collides (arm links and base have their collision masks cleared), so the arm can
  never touch the table and collision detection costs one box-box pair.

Contact model: the sponge's softness and friction are PyBullet's own contact parameters on the
sponge link (`changeDynamics(contactStiffness=k, contactDamping=d, lateralFriction=mu,
spinningFriction=spin)`); the table's lateral/spinning friction are 1 so the combined (product)
coefficients are the sponge's. Damping is d = 2 * zeta * sqrt(k * m_ref) with zeta = 1 and
m_ref = 1 kg (critical damping of a 1 kg effective end-effector mass on one contact point's spring).
PyBullet applies k per contact point; a flat box on a box yields 4 points, so the sponge's measured
force-vs-depth slope is about 4 k (see docs/simulation.md for the measured numbers).

Wrench convention (`wrench()`): the force and torque applied BY the environment ON the sponge,
expressed in world-aligned axes (+z = table normal, up), torque about the sensor origin (flange
face centre); tared (zeroed) in free air by `tare()`, which `reset_to_home()` calls. Pressing on
the table gives fz > 0; sliding in +x gives fx < 0 (friction opposes motion).

Rates: control at 100 Hz (`step` = one 10 ms period), physics at `physics_hz` (an integer multiple
of 100, >= 300; default 300, i.e. 3 substeps per period).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS
from hapticlog.robots.display import require_display
from hapticlog.robots.sim.bullet import pybullet as p  # without its banner
from hapticlog.robots.sim.model import FT_JOINT, N_ARM_JOINTS, SPONGE_SIZE, TCP_LINK, load_robot
from hapticlog.workspace import DEFAULT_TABLE_HEIGHT as DEFAULT_TABLE_HEIGHT  # re-exported: the sim's default
from hapticlog.workspace import TABLE_CENTRE_XY, TABLE_HALF_EXTENTS, check_table_height

F64 = npt.NDArray[np.float64]

CONTROL_HZ = FPS
DEFAULT_PHYSICS_HZ = 300
HOME_XY = (0.55, 0.0)
HOME_CLEARANCE = 0.003  # sponge bottom above the table at home, m
DAMPING_RATIO = 1.0
DAMPING_REF_MASS = 1.0  # kg
MOTOR_MAX_TORQUE = 1000.0  # N m per joint; position servo effort limit (stiff, sim-only)
SOLVER_ITERATIONS = 20  # sequential-impulse iterations (early exit at SOLVER_RESIDUAL); 10 mis-resolved friction
# With more than ~250 N of possible drag (mu * normal force, e.g. k = 1000, mu = 8) 20 iterations
# mis-resolve friction (k=1000, mu=8 read |fx|/fz = 3 with 400 N of spurious fy); 50 get it right
# but cost ~30 % more on every episode, so they are used only while mu * |F_n| exceeds HARD_DRAG_N.
SOLVER_ITERATIONS_HARD = 50
HARD_DRAG_N = 150.0
SOLVER_RESIDUAL = 1e-4  # early exit of the solver; same friction accuracy as 1e-7, ~20% faster
POSITION_GAIN = 0.1  # PyBullet POSITION_CONTROL positionGain (its default; 0.3-1 fights friction rows)
IK_ITERATIONS = 5
IK_CACHE_SIZE = 200_000
DOWN = p.getQuaternionFromEuler([math.pi, 0.0, 0.0])  # sponge face pointing at the table
_ARM_JOINTS = list(range(N_ARM_JOINTS))
_MEASURED_LINKS = (TCP_LINK, FT_JOINT)  # measure(): the end-effector point and the sensor's orientation
_HOME_SEED = (0.0, 0.5, 0.0, -1.6, 0.0, 1.0, 0.0)


def check_gui() -> None:
    """Refuse PyBullet's window where there is no display: `p.connect(p.GUI)` would block in C
    (deaf to SIGTERM) instead of failing."""
    require_display("--gui (PyBullet's 3D window)", "run without --gui, or where there is a screen")


def contact_damping(stiffness: float) -> float:
    """PyBullet contactDamping (N s/m per contact point) used for a given contact stiffness."""
    return 2.0 * DAMPING_RATIO * math.sqrt(stiffness * DAMPING_REF_MASS)


class WipingScene:
    """One PyBullet client holding the arm, sponge and table. Not thread-safe; one per process is fine
    (each instance has its own physics client)."""

    def __init__(
        self,
        *,
        gui: bool = False,
        physics_hz: int = DEFAULT_PHYSICS_HZ,
        table_height: float = DEFAULT_TABLE_HEIGHT,
        stiffness: float = 400.0,
        lateral_friction: float = 1.2,
        spinning_friction: float = 0.3,
        home_clearance: float = HOME_CLEARANCE,
    ) -> None:
        if physics_hz % CONTROL_HZ or physics_hz < 300:
            raise ValueError(f"physics_hz={physics_hz} must be an integer multiple of {CONTROL_HZ}, >= 300")
        self.physics_hz = int(physics_hz)
        self.substeps = self.physics_hz // CONTROL_HZ
        self.table_height = check_table_height(table_height)
        if gui:
            check_gui()
        self.gui = gui
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / self.physics_hz,
            numSubSteps=0,
            numSolverIterations=SOLVER_ITERATIONS,
            solverResidualThreshold=SOLVER_RESIDUAL,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        self._iterations = SOLVER_ITERATIONS
        self.robot = load_robot(c)
        th = self.table_height
        hx, hy = TABLE_HALF_EXTENTS
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, th / 2], physicsClientId=c)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[hx, hy, th / 2], rgbaColor=[0.6, 0.45, 0.3, 1], physicsClientId=c
        )
        self._table_pos = [TABLE_CENTRE_XY[0], TABLE_CENTRE_XY[1], th / 2]
        self.table = p.createMultiBody(0, col, vis, basePosition=self._table_pos, physicsClientId=c)
        p.changeDynamics(
            self.table, -1, lateralFriction=1.0, spinningFriction=1.0, rollingFriction=0.0, physicsClientId=c
        )
        for link in range(-1, N_ARM_JOINTS):
            p.setCollisionFilterGroupMask(self.robot, link, 0, 0, physicsClientId=c)
        for link in range(N_ARM_JOINTS):
            p.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        p.enableJointForceTorqueSensor(self.robot, FT_JOINT, True, physicsClientId=c)
        self._joints = list(range(N_ARM_JOINTS))
        self._forces = [MOTOR_MAX_TORQUE] * N_ARM_JOINTS
        self._kp = [POSITION_GAIN] * N_ARM_JOINTS
        self.set_sponge(stiffness, lateral_friction, spinning_friction)
        self.home_position = np.array([HOME_XY[0], HOME_XY[1], th + home_clearance])
        self.home_q = self._solve_home()
        # Kinematic twin in a second, never-stepped DIRECT client: IK is solved there, seeded by the
        # previous *commanded* joints, so the joint targets form an exact, deflection-free map of the
        # commanded path (PyBullet's IK seeds from the body's current joints; on the dynamic arm
        # those are the loaded, deflected ones, and the error drifted the sponge sideways by ~1 mm,
        # which a sticking high-friction contact turns into tens of newtons).
        self._ik_client = p.connect(p.DIRECT)
        self._ik_robot = load_robot(self._ik_client)
        self._clear_ik_cache()
        self._tare: F64 = np.zeros(6)
        self._com_offset_z = SPONGE_SIZE[2] / 2  # the sponge's COM in the sensor frame: (0, 0, this)
        self._target = tuple(self.home_position.tolist())
        self.reset_to_home()

    def _set_ik_seed(self, q: Sequence[float]) -> None:
        p.resetJointStatesMultiDof(
            self._ik_robot, _ARM_JOINTS, [[float(v)] for v in q[:N_ARM_JOINTS]], physicsClientId=self._ik_client
        )

    # -- setup -----------------------------------------------------------------------------------
    def set_sponge(self, stiffness: float, lateral_friction: float, spinning_friction: float) -> None:
        self.stiffness = float(stiffness)
        self.lateral_friction = float(lateral_friction)
        self.spinning_friction = float(spinning_friction)
        p.changeDynamics(
            self.robot,
            FT_JOINT,
            contactStiffness=self.stiffness,
            contactDamping=contact_damping(self.stiffness),
            lateralFriction=self.lateral_friction,
            spinningFriction=self.spinning_friction,
            rollingFriction=0.0,
            physicsClientId=self.client,
        )

    def _solve_home(self) -> F64:
        c = self.client
        for i, q0 in enumerate(_HOME_SEED):
            p.resetJointState(self.robot, i, q0, 0.0, physicsClientId=c)
        for _ in range(50):
            q = p.calculateInverseKinematics(
                self.robot,
                TCP_LINK,
                self.home_position.tolist(),
                DOWN,
                maxNumIterations=200,
                residualThreshold=1e-10,
                physicsClientId=c,
            )
            for i in range(N_ARM_JOINTS):
                p.resetJointState(self.robot, i, q[i], 0.0, physicsClientId=c)
        tcp = p.getLinkState(self.robot, TCP_LINK, computeForwardKinematics=True, physicsClientId=c)[4]
        err = np.linalg.norm(np.asarray(tcp) - self.home_position)
        if err > 1e-5:
            raise RuntimeError(f"could not solve the home configuration (error {err:.2e} m)")
        return np.array(q[:N_ARM_JOINTS])

    # -- episode control -------------------------------------------------------------------------
    def reset_to_home(self) -> None:
        """Restore the identical home state: joints at `home_q` with zero velocity, servo targets at
        home, contact caches flushed, one settling control period in free air, then tare."""
        c = self.client
        # Flush persistent contact manifolds (their cached impulses warm-start the solver) by moving
        # the table out of reach for one collision pass, so history cannot leak between episodes.
        p.resetBasePositionAndOrientation(self.table, [0.0, 0.0, -50.0], [0, 0, 0, 1], physicsClientId=c)
        for i in range(N_ARM_JOINTS):
            p.resetJointState(self.robot, i, float(self.home_q[i]), 0.0, physicsClientId=c)
        p.performCollisionDetection(physicsClientId=c)
        p.resetBasePositionAndOrientation(self.table, self._table_pos, [0, 0, 0, 1], physicsClientId=c)
        p.setJointMotorControlArray(
            self.robot,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=self.home_q.tolist(),
            forces=self._forces,
            positionGains=self._kp,
            physicsClientId=c,
        )
        self._target = tuple(self.home_position.tolist())
        self._ik_node = 0
        self._set_iterations(SOLVER_ITERATIONS)
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=c)
        self._read_ft()
        self.tare()

    def step(self, target: F64 | Sequence[float]) -> None:
        """Set the end-effector target (world xyz, m; fixed downward orientation) and advance one
        10 ms control period (`substeps` physics steps)."""
        c = self.client
        tx, ty, tz = float(target[0]), float(target[1]), float(target[2])
        self._target = (tx, ty, tz)
        # IK is a pure function of (seed joints, target); the seed is the previous commanded solution.
        # Memoise it on (previous solution's node, target): exploration paths repeat exactly across
        # episodes, so they are solved once; any other path is solved as usual. Results are identical
        # with or without the cache.
        key = (self._ik_node, tx, ty, tz)
        hit = self._ik_cache.get(key)
        if hit is None:
            self._set_ik_seed(self._ik_q[self._ik_node])
            q = p.calculateInverseKinematics(
                self._ik_robot,
                TCP_LINK,
                (tx, ty, tz),
                DOWN,
                maxNumIterations=IK_ITERATIONS,
                residualThreshold=1e-7,
                physicsClientId=self._ik_client,
            )[:N_ARM_JOINTS]
            if len(self._ik_q) >= IK_CACHE_SIZE:
                self._clear_ik_cache(keep=self._ik_q[self._ik_node])
                key = (self._ik_node, tx, ty, tz)  # the kept current solution has a new node id
            node = len(self._ik_q)
            self._ik_q.append(q)
            hit = self._ik_cache[key] = (node, q)
        self._ik_node, q = hit
        p.setJointMotorControlArray(
            self.robot,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=q,
            forces=self._forces,
            positionGains=self._kp,
            physicsClientId=c,
        )
        fn = abs(self._ft[2])  # the sensor joint's reading after the previous period
        self._set_iterations(SOLVER_ITERATIONS_HARD if self.lateral_friction * fn > HARD_DRAG_N else SOLVER_ITERATIONS)
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=c)
        self._read_ft()

    def _read_ft(self) -> None:
        # The F/T joint's reaction wrench changes only when the scene steps (here and in
        # reset_to_home), so it is read once after each period, for the next period's solver rule
        # and for the measurement, instead of by both.
        self._ft = p.getJointState(self.robot, FT_JOINT, physicsClientId=self.client)[2]

    def _set_iterations(self, n: int) -> None:
        if n != self._iterations:
            p.setPhysicsEngineParameter(numSolverIterations=n, physicsClientId=self.client)
            self._iterations = n

    def _clear_ik_cache(self, keep: Iterable[float] | None = None) -> None:
        """Node 0 is home; `keep` (the current solution) becomes node 1 when clearing mid-path."""
        # (node of the seed solution, target x, y, z) -> (node of the solution, joint angles)
        self._ik_cache: dict[tuple[int, float, float, float], tuple[int, tuple[float, ...]]] = {}
        self._ik_q = [tuple(self.home_q)]
        self._ik_node = 0
        if keep is not None:
            self._ik_q.append(tuple(keep))
            self._ik_node = 1

    # -- measurement -----------------------------------------------------------------------------
    def tcp_position(self) -> F64:
        """Measured end-effector point (centre of the sponge's contact face), world, m."""
        return np.array(p.getLinkState(self.robot, TCP_LINK, physicsClientId=self.client)[4])

    def measure(self) -> tuple[float, ...]:
        """`tcp_position()` then `wrench()` as 9 floats (x, y, z, fx, fy, fz, tx, ty, tz), the same
        values, from one PyBullet call and no arrays: the arm reads this every control period."""
        tcp, sensor = p.getLinkStates(self.robot, _MEASURED_LINKS, physicsClientId=self.client)
        w, t = self._wrench_values(sensor[5]), self._tare_values
        return (*tcp[4], w[0] - t[0], w[1] - t[1], w[2] - t[2], w[3] - t[3], w[4] - t[4], w[5] - t[5])

    def _raw_wrench_world(self) -> F64:
        # Link states are refreshed by every stepSimulation; reset_to_home steps before taring.
        orientation = p.getLinkState(self.robot, FT_JOINT, physicsClientId=self.client)[5]
        return np.array(self._wrench_values(orientation))

    def _wrench_values(self, orientation: Sequence[float]) -> tuple[float, float, float, float, float, float]:
        """The untared wrench on the sponge in world axes, the sensor link's world orientation given."""
        fx, fy, fz, mx, my, mz = self._ft
        r = p.getMatrixFromQuaternion(orientation)
        # PyBullet reports the wrench the parent (flange) applies on the child (sponge), in the
        # child's axes, torque about the child's centre of mass (measured: it matches the contact
        # points' moment about the COM, not about the joint). Quasi-statically the environment's
        # wrench on the sponge is its negative (rotated to world axes, r is row-major); the torque is
        # moved to the sensor origin (flange face): tau_o = tau_com + (com - o) x F.
        Fx = -(r[0] * fx + r[1] * fy + r[2] * fz)
        Fy = -(r[3] * fx + r[4] * fy + r[5] * fz)
        Fz = -(r[6] * fx + r[7] * fy + r[8] * fz)
        h = self._com_offset_z
        ox, oy, oz = r[2] * h, r[5] * h, r[8] * h  # com - o in world axes
        return (
            Fx,
            Fy,
            Fz,
            -(r[0] * mx + r[1] * my + r[2] * mz) + oy * Fz - oz * Fy,
            -(r[3] * mx + r[4] * my + r[5] * mz) + oz * Fx - ox * Fz,
            -(r[6] * mx + r[7] * my + r[8] * mz) + ox * Fy - oy * Fx,
        )

    def tare(self) -> None:
        """Zero the F/T sensor at the current (contact-free) reading, as a real sensor is tared."""
        self._tare = self._raw_wrench_world()
        self._tare_values = tuple(self._tare.tolist())

    def wrench(self) -> F64:
        """Tared wrench (fx, fy, fz, tx, ty, tz) BY the environment ON the sponge, world axes."""
        return self._raw_wrench_world() - self._tare

    @property
    def target(self) -> F64:
        return np.array(self._target, dtype=float)

    def contact_wrench_truth(self) -> F64:
        """Ground-truth contact force on the sponge summed from PyBullet's contact points (world),
        and its torque about the sensor origin; for tests and diagnostics only."""
        c = self.client
        origin = np.asarray(p.getLinkState(self.robot, FT_JOINT, physicsClientId=c)[4])
        f_tot, t_tot = np.zeros(3), np.zeros(3)
        for cp in p.getContactPoints(self.robot, self.table, FT_JOINT, -1, physicsClientId=c):
            f = np.asarray(cp[7]) * cp[9] + np.asarray(cp[11]) * cp[10] + np.asarray(cp[13]) * cp[12]
            f_tot += f
            t_tot += np.cross(np.asarray(cp[5]) - origin, f)
        return np.concatenate([f_tot, t_tot])

    def close(self) -> None:
        for name in ("client", "_ik_client"):
            cid = getattr(self, name, None)
            if cid is not None and p.isConnected(cid):
                p.disconnect(cid)
            setattr(self, name, None)

    def __del__(self) -> None:
        # Not contextlib.suppress: at interpreter exit module globals may already be torn down.
        try:  # noqa: SIM105
            self.close()
        except Exception:
            pass

"""The lab bench: the PyBullet iiwa for kinematics and tracking, the sponge's contact from the
material model, the wrench through the sensor model (docs/lab.md).

Design. The arm is hapticlog.robots.sim.scene.WipingScene (same URDF, IK twin, servo, 100 Hz control)
with the sponge's collisions switched off, so PyBullet's linear contact never acts. After each
control period the measured tcp (face centre) path of that period is sampled at SAMPLE_HZ (linear
between the period's end points), the contact model (hapticlog.robots.lab.material) turns the tilted
face's depth below the trial's table and its velocity into the wrench on the sponge, and the
sensor model (hapticlog.robots.lab.sensor) turns that into the reading. The coupling is one-way: contact
forces do not load the simulated arm (a real iiwa in position control, or a hand holding it,
deflects little under tens of newtons; see "not modelled" in docs/lab.md).

Everything is a deterministic function of (seed, sponge, trial number): the arm is PyBullet's
deterministic reset; the trial's bench draw and sensor noise come from
hapticlog.robots.lab.bench.trial_seed; the sensor's coupling matrix from the seed alone (one physical
sensor). The trial number of a sponge counts its `reset_to_home` calls (the k-th mounting of that
sponge) unless set with `set_trial`.

Wrench convention as in sim: by the environment on the sponge, world-aligned axes, torque about
the flange face (FLANGE_HEIGHT above the face centre), tared in free air at reset.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS
from hapticlog.robots.lab import bench
from hapticlog.robots.lab.material import ContactModel, LabSponge
from hapticlog.robots.lab.sensor import SAMPLE_HZ, FTSensor, coupling_matrix, sensor_spec
from hapticlog.robots.sim.bullet import pybullet as p  # without its banner
from hapticlog.robots.sim.model import FT_JOINT, SPONGE_SIZE
from hapticlog.robots.sim.scene import WipingScene
from hapticlog.sponges import Sponge
from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

F64 = npt.NDArray[np.float64]

SUB = SAMPLE_HZ // FPS  # contact/sensor samples per control period
FLANGE_HEIGHT = SPONGE_SIZE[2]  # sensor origin above the face centre (face down)
TARE_FRAMES = 10  # free-air periods averaged by the tare at reset
_FRACTIONS = (np.arange(1, SUB + 1) / SUB)[:, None]  # where in the period each sample is (end = 1)
_FLANGE = np.array([0.0, 0.0, FLANGE_HEIGHT])  # sensor origin from the tcp


class LabScene:
    """Same methods as WipingScene that hapticlog.robots.pybullet_iiwa uses."""

    def __init__(
        self,
        *,
        seed: int = 0,
        sensor: str = "lab_grade",
        contact_variability: bool = True,
        friction_variation: bool = True,
        gui: bool = False,
        table_height: float = DEFAULT_TABLE_HEIGHT,
        stiffness: float = 400.0,
        lateral_friction: float = 1.2,
        spinning_friction: float = 0.3,
    ) -> None:
        spec = sensor_spec(sensor)
        self.seed = int(seed)
        self.contact_variability = contact_variability
        self.friction_variation = friction_variation
        self.table_height = float(table_height)
        self.arm = WipingScene(
            gui=gui,
            table_height=table_height,
            stiffness=stiffness,
            lateral_friction=lateral_friction,
            spinning_friction=spinning_friction,
            home_clearance=bench.APPROACH_CLEARANCE,
        )
        # The material model is the contact: PyBullet's sponge-table contact is switched off.
        p.setCollisionFilterGroupMask(self.arm.robot, FT_JOINT, 0, 0, physicsClientId=self.arm.client)
        coupling = None if spec is None else coupling_matrix(spec, np.random.default_rng([self.seed, 0xC0]))
        self.sensor = FTSensor(spec, coupling)
        self._trials: dict[Sponge, int] = {}
        self._next_trial: int | None = None
        self.set_sponge(stiffness, lateral_friction, spinning_friction)
        self.reset_to_home()

    @property
    def home_position(self) -> F64:
        return self.arm.home_position

    @property
    def target(self) -> F64:
        return self.arm.target

    def set_sponge(self, stiffness: float, lateral_friction: float, spinning_friction: float) -> None:
        self.sponge = Sponge(stiffness, lateral_friction, spinning_friction)

    def set_trial(self, trial: int) -> None:
        """The trial number the next `reset_to_home` uses for the current sponge."""
        self._next_trial = int(trial)

    def reset_to_home(self) -> None:
        """New trial: arm to its exact home (the fixed approach height), a fresh bench draw and
        sensor episode, then hold in free air for TARE_FRAMES periods and tare on their mean."""
        self.arm.reset_to_home()
        key = self.sponge
        self.trial_number = self._trials.get(key, 0) if self._next_trial is None else self._next_trial
        self._trials[key] = self.trial_number + 1
        self._next_trial = None
        bench_seq, sensor_seq = bench.trial_seed(self.seed, key, self.trial_number).spawn(2)
        self.trial = bench.draw_trial(
            np.random.default_rng(bench_seq), self.contact_variability, self.friction_variation
        )
        self.material = LabSponge.from_sponge(key, self.trial.friction_scale)
        self._offsets = bench.face_offsets(self.trial)
        self._offsets_t = np.ascontiguousarray(self._offsets.T)
        self._table_z = self.table_z
        self.contact = ContactModel(self.material, len(self._offsets), 1.0 / SAMPLE_HZ)
        self.sensor.start_episode(np.random.default_rng(sensor_seq))
        self._tcp = self.arm.tcp_position()
        self._tare = np.zeros(6)
        home = self.arm.home_position
        readings = [self._advance(home) for _ in range(TARE_FRAMES)]
        self._tare = np.mean(readings, axis=0)

    @property
    def table_z(self) -> float:
        """Where this trial's table surface really is (world z)."""
        return self.table_height + self.trial.table_offset

    def step(self, target: F64 | Sequence[float]) -> None:
        self._advance(target)

    def _advance(self, target: F64 | Sequence[float]) -> F64:
        self.arm.step(target)
        start, end = self._tcp, self.arm.tcp_position()
        self._tcp = end
        velocity = (end[:2] - start[:2]) * FPS
        tcp = start + (end - start) * _FRACTIONS  # the period's SUB samples, linear in time
        truth = self._contact_wrenches(tcp, velocity)
        self._truth = truth[-1]
        self._reading = self.sensor.frame(truth)
        return self._reading

    def _contact_wrenches(self, tcp: F64, velocity: F64) -> F64:
        """The wrench (k, 6) on the sponge at k consecutive tcp positions (k, 3), all at once."""
        # Axis-first layout (xyz, k, points): numpy's loops run over the points, not over 3 axes.
        points = tcp.T[:, :, None] + self._offsets_t[:, None, :]
        fn = self.contact.normal_forces(self._table_z - points[2])
        total = fn.sum(axis=1)
        ft = self.contact.friction(total, velocity)
        moments = (points - (tcp + _FLANGE).T[:, :, None]) * fn  # r fn per point, r from the flange
        # sum over points of r x (0, 0, fn), plus friction at the centre of pressure (cop x (ft, 0)).
        # The sums add in the one-sample form's order (the torques pairwise, numpy's 1-D sum; the
        # centre of pressure point after point, as its axis-0 sum did, hence cumsum), so the
        # demonstrator, which feels this wrench, moves exactly as it did.
        cop = np.cumsum(moments, axis=2)[:, :, -1] / np.where(total > 0.0, total, 1.0)  # no contact: 0
        turn = cop[2] * ft.T  # (cop_z fx, cop_z fy)
        sums = moments[:2].sum(axis=2)  # (sum r_x fn, sum r_y fn)
        out = np.empty((len(tcp), 6))
        out[:, :2] = ft
        out[:, 2] = total
        out[:, 3] = sums[1] - turn[1]
        out[:, 4] = turn[0] - sums[0]
        out[:, 5] = cop[0] * ft[:, 1] - cop[1] * ft[:, 0]
        return out

    def tcp_position(self) -> F64:
        return self._tcp.copy()  # = self.arm.tcp_position(): only _advance and reset move the arm

    def wrench(self) -> F64:
        """The tared sensor reading at the end of the last control period."""
        return self._reading - self._tare

    def measure(self) -> tuple[float, ...]:
        """`tcp_position()` then `wrench()` as 9 floats."""
        return (*self._tcp.tolist(), *(self._reading - self._tare).tolist())

    def contact_wrench_truth(self) -> F64:
        """The true wrench on the sponge at the end of the last period (what a hand would feel)."""
        truth: F64 = self._truth.copy()
        return truth

    def close(self) -> None:
        self.arm.close()

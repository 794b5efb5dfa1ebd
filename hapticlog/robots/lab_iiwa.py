"""The lab KUKA iiwa as a LeRobot `Robot` (type `lab_iiwa`): the *lab* domain of docs/lab.md.

Same interface, keys and wrench convention as `pybullet_iiwa` (hapticlog/robots/pybullet_iiwa.py);
what differs is what a real bench adds, fixed in advance from published sources: a sponge material
with non-linear, viscoelastic stiffness and stick-slip friction, a wrist F/T sensor with noise,
quantisation, tare offset, drift and cross-axis coupling (level `sensor`: none, lab_grade,
low_cost), and per-trial table height, tool tilt and friction. The scene is hapticlog.robots.lab.scene.

Differences a caller sees:

* `exploration_start` is "approach": `explore` presses from the fixed approach height (6 mm above
  the nominal table) instead of from detected contact;
* in kinaesthetic mode the follower (the hand) is given the true contact wrench, not the sensor's
  reading: a person feels the sponge through their hand, not through the wrist sensor; what is
  returned and recorded is the sensor's reading;
* `set_trial(n)` picks the trial number the next reset uses (by default the k-th reset of a sponge
  is its trial k), `trial` is the current bench draw, `material` the current lab sponge.

Every episode is a deterministic function of (seed, sponge, trial number).
"""

from __future__ import annotations

import dataclasses

from lerobot.robots.config import RobotConfig

from hapticlog.robots.lab.bench import BenchTrial
from hapticlog.robots.lab.material import LabSponge
from hapticlog.robots.lab.scene import LabScene
from hapticlog.robots.lab.sensor import sensor_spec
from hapticlog.robots.pybullet_iiwa import MAX_RELATIVE_TARGET, PyBulletIiwa, apply_sponge_option
from hapticlog.robots.sim.arm import DEFAULT_SPONGE as _DEFAULT
from hapticlog.robots.sim.scene import DEFAULT_TABLE_HEIGHT
from hapticlog.workspace import check_table_height


@RobotConfig.register_subclass("lab_iiwa")
@dataclasses.dataclass
class LabIiwaConfig(RobotConfig):  # type: ignore[misc]  # LeRobot is untyped
    seed: int = 0
    sensor: str = "lab_grade"  # none | lab_grade | low_cost
    contact_variability: bool = True  # table height and tool tilt per trial
    friction_variation: bool = True  # friction scale per trial
    gui: bool = False
    table_height: float = DEFAULT_TABLE_HEIGHT  # nominal; each trial offsets it
    stiffness: float = _DEFAULT.stiffness
    lateral_friction: float = _DEFAULT.lateral_friction
    spinning_friction: float = _DEFAULT.spinning_friction
    sponge: str | None = None  # as pybullet_iiwa's: a grid name or k=..:mu=..[:spin=..]
    start: str = "home"  # as pybullet_iiwa's: home, or contact (the exploration start)
    max_relative_target: float | None = MAX_RELATIVE_TARGET  # as pybullet_iiwa's: m per action, longer clipped

    def __post_init__(self) -> None:
        super().__post_init__()
        sensor_spec(self.sensor)  # one clear line for an unknown level
        apply_sponge_option(self)
        check_table_height(self.table_height)  # at configuration, before any dataset is made


class LabIiwa(PyBulletIiwa):
    config_class = LabIiwaConfig
    name = "lab_iiwa"
    exploration_start = "approach"
    config: LabIiwaConfig
    scene: LabScene | None

    def _scene(self) -> LabScene:
        scene = super()._scene()  # raises when not connected
        if not isinstance(scene, LabScene):
            raise TypeError(f"{self}: connect() made a {type(scene).__name__}, not a LabScene")
        return scene

    def _make_scene(self) -> LabScene:
        c = self.config
        return LabScene(
            seed=c.seed,
            sensor=c.sensor,
            contact_variability=c.contact_variability,
            friction_variation=c.friction_variation,
            gui=c.gui,
            table_height=c.table_height,
            stiffness=c.stiffness,
            lateral_friction=c.lateral_friction,
            spinning_friction=c.spinning_friction,
        )

    def _felt(self) -> dict[str, float]:
        s = self._scene()
        obs = self._measure()
        obs.update(zip(("fx", "fy", "fz", "tx", "ty", "tz"), s.contact_wrench_truth().tolist(), strict=True))
        return obs

    def set_trial(self, trial: int) -> None:
        self._scene().set_trial(trial)

    @property
    def trial(self) -> BenchTrial:
        return self._scene().trial

    @property
    def material(self) -> LabSponge:
        return self._scene().material

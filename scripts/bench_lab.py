"""Time the lab arm (robot type lab_iiwa): explore + a 2000-frame playback of the demonstrated motion,
the reference implementation (the lab/sim scene modules as of REFERENCE, read from git) beside the
current one, in this one process; and the scene's step alone (the lab simulation of one 100 Hz
control frame: arm, contact, sensor), without the explore / player loops around it.

    .venv/bin/python scripts/bench_lab.py [ROUNDS] [--sensor=lab_grade] [--reference=REV] [--profile]

Each round runs explore then replay_motion of the same demonstration on a fresh trial, once with each
implementation (interleaved, so a busy neighbour on the shared machine slows both alike). Prints CPU
seconds per explore + playback and per control frame for each, the ratio old / new, and checks that
both returned the same readings (max |difference|). On a shared machine compare the CPU figures.
--reference=REV compares with the same modules at another commit instead (scripts/bench_lab_scipy.py
uses it for the lab before its filters went through scipy's public functions).
"""

from __future__ import annotations

import subprocess
import sys
import time
import types
from pathlib import Path
from unittest import mock

import numpy as np

from hapticlog.record.demonstrator import demonstrate
from hapticlog.record.exploration import explore
from hapticlog.record.lab_demonstrator import lab_demonstrator_config
from hapticlog.replay.player import default_limits, replay_motion
from hapticlog.robots import LabIiwa, LabIiwaConfig, lab_iiwa
from hapticlog.sponges import GRID

REFERENCE = "6b15c7e"  # the commit before the lab speed-up
ROOT = Path(__file__).resolve().parents[1]
# The modules the speed-up touched, in import order; each is loaded from REFERENCE under a private name.
MODULES = (
    "hapticlog.robots.sim.scene",
    "hapticlog.robots.lab.material",
    "hapticlog.robots.lab.sensor",
    "hapticlog.robots.lab.scene",
)


def reference_modules(rev: str = REFERENCE) -> dict[str, types.ModuleType]:
    loaded: dict[str, types.ModuleType] = {}
    for name in MODULES:
        path = name.replace(".", "/") + ".py"
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True, capture_output=True, text=True
        ).stdout
        for other in loaded:  # point the old modules at each other, not at the current ones
            src = src.replace(f"from {other} import", f"from _reference.{other} import")
        module = types.ModuleType(f"_reference.{name}")
        module.__file__ = f"{rev}:{path}"
        sys.modules[module.__name__] = module
        exec(compile(src, module.__file__, "exec"), module.__dict__)
        loaded[name] = module
    return loaded


class ReferenceLabIiwa(LabIiwa):
    """The lab arm driving the reference LabScene."""

    def _make_scene(self):
        reference = sys.modules["_reference.hapticlog.robots.lab.scene"].LabScene
        with mock.patch.object(lab_iiwa, "LabScene", reference):
            return super()._make_scene()

    def _scene(self):
        return LabIiwa.__mro__[2]._scene(self)  # PyBulletIiwa's: the reference scene is not a LabScene


class StepClock:
    """Wraps a scene's step (one 100 Hz control frame of the simulation) and adds up its CPU time."""

    def __init__(self, scene) -> None:
        self.step, self.seconds, self.frames = scene.step, 0.0, 0
        scene.step = self

    def __call__(self, target) -> None:
        t = time.process_time()
        self.step(target)
        self.seconds += time.process_time() - t
        self.frames += 1


def run(robot, motion, trial: int) -> tuple[float, int, np.ndarray]:
    limits = default_limits(robot, max_force=400, max_normal_force=400, below=0.08, max_acceleration=12)
    cpu = time.process_time()
    robot.set_trial(trial)
    ex = explore(robot)
    played = replay_motion(robot, motion, limits)
    cpu = time.process_time() - cpu
    frames = len(ex) + len(played.measured_all)
    return cpu, frames, np.concatenate([ex.force, played.episode.force])


def compare(sensor: str, rounds: int, profile: bool = False) -> dict:
    """Explore + playback on both implementations (reference_modules() loaded first), `rounds`
    interleaved rounds after a warm-up: CPU seconds and frames of each, the scene's step alone, the
    max |reading difference|, and the profile of the current one (or None)."""
    config = LabIiwaConfig(seed=3, sensor=sensor)
    robots = {"reference": ReferenceLabIiwa(config), "current": LabIiwa(config)}
    for robot in robots.values():
        robot.connect()
        robot.set_sponge(GRID["k2-f2"])
    new = robots["current"]
    new.set_trial(0)
    explore(new)
    motion = demonstrate(new, lab_demonstrator_config(seed=1)).state
    for robot in robots.values():  # warm-up: first-touch allocations, the IK memo of both paths
        run(robot, motion, 0)
    clocks = {name: StepClock(robot.scene) for name, robot in robots.items()}
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
    cpu = dict.fromkeys(robots, 0.0)
    frames = dict.fromkeys(robots, 0)
    err = 0.0
    for i in range(rounds):
        out = {}
        for name, robot in robots.items():
            if prof is not None and name == "current":
                prof.enable()
            t, n, out[name] = run(robot, motion, i + 1)
            if prof is not None:
                prof.disable()
            cpu[name] += t
            frames[name] += n
        err = max(err, float(np.abs(out["reference"] - out["current"]).max()))
    for robot in robots.values():
        robot.disconnect()
    step = {name: clock.seconds / clock.frames for name, clock in clocks.items()}
    return {"cpu": cpu, "frames": frames, "step": step, "err": err, "motion_frames": len(motion), "profile": prof}


def main(argv: list[str]) -> None:
    args = [a for a in argv if not a.startswith("--")]
    rounds = int(args[0]) if args else 3
    sensor = next((a.split("=", 1)[1] for a in argv if a.startswith("--sensor=")), "lab_grade")
    reference_modules(next((a.split("=", 1)[1] for a in argv if a.startswith("--reference=")), REFERENCE))
    r = compare(sensor, rounds, "--profile" in argv)
    cpu, frames, step, prof = r["cpu"], r["frames"], r["step"], r["profile"]
    print(f"lab_iiwa, sensor {sensor}, k2-f2, {rounds} rounds of explore + {r['motion_frames']}-frame playback")
    for name in cpu:
        print(
            f"  {name:9s}: {cpu[name] / rounds:6.3f} s CPU per explore + playback, "
            f"{1e3 * cpu[name] / frames[name]:.3f} ms per control frame; the scene's step alone "
            f"{1e3 * step[name]:.3f} ms per control frame"
        )
    print(f"  ratio reference / current, explore + playback: {cpu['reference'] / cpu['current']:.2f}")
    print(f"  ratio reference / current, the scene's step: {step['reference'] / step['current']:.2f}")
    print(
        f"  max |reading difference|: {r['err']:.3g} (the episodes' float32 readings; tests/test_lab_speed.py checks float64)"
    )
    if prof is not None:
        import pstats

        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main(sys.argv[1:])

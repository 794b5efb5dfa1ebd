"""The lab scene's frozen readings: tests/test_lab_speed.py checks the fast scene against them.

    git worktree add /tmp/lab-ref 6b15c7e
    PYTHONPATH=/tmp/lab-ref .venv/bin/python scripts/lab_speed_fixture.py [OUT.npz]

Made once so from the lab scene as it was before the speed-up (6b15c7e: PYTHONPATH makes that
checkout's hapticlog the one imported), and never again: the file is the reference, so re-running
this on the current code would only compare the code with itself. Each scenario (grid sponge,
sensor level; bench variability on) runs explore, the demonstrator's 2000-frame wipe, a second
explore of the same trial, and the 2000-frame playback of the demonstrated motion, and records every
reading the robot returned in each, approach and lift included, in float64: the episodes' float32
would round a 1e-15 difference up to a float32 step.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "data" / "lab_readings.npz"
# (grid sponge, sensor level, robot seed): soft/smooth, middle, stiff/rough; every sensor level
WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
SCENARIOS = (("k1-f1", "none", 5), ("k2-f2", "lab_grade", 3), ("k4-f3", "low_cost", 7))


def run_scenario(sponge: str, sensor: str, seed: int) -> dict[str, np.ndarray]:
    """The four wrench streams (n, 6) of one scenario, keyed by phase: every measurement returned."""
    from hapticlog.record.demonstrator import demonstrate
    from hapticlog.record.exploration import explore
    from hapticlog.record.lab_demonstrator import lab_demonstrator_config
    from hapticlog.replay.player import default_limits, replay_motion
    from hapticlog.robots import LabIiwa, LabIiwaConfig
    from hapticlog.sponges import GRID

    # The arm as the study runs it (hapticlog.study.config: a 10-frame lift, no step limit), which is
    # how 6b15c7e ran every arm; that checkout has neither option, so each is passed only where it exists.
    pinned = {"lift_frames": 10} if "lift_frames" in inspect.signature(explore).parameters else {}
    fields = {f.name for f in dataclasses.fields(LabIiwaConfig)}
    unlimited = {"max_relative_target": None} if "max_relative_target" in fields else {}
    log: list[list[float]] = []

    class Logged(LabIiwa):
        def _measure(self) -> dict[str, float]:
            obs = super()._measure()
            log.append([obs[k] for k in WRENCH])
            return obs

    def phase(run) -> tuple[np.ndarray, object]:
        log.clear()
        result = run()
        return np.array(log, dtype=np.float64), result

    robot = Logged(LabIiwaConfig(seed=seed, sensor=sensor, **unlimited))
    robot.connect()
    try:
        robot.set_sponge(GRID[sponge])
        robot.set_trial(0)
        out = {"explore": phase(lambda: explore(robot, **pinned))[0]}
        out["demo"], demo = phase(lambda: demonstrate(robot, lab_demonstrator_config(seed=1)))
        robot.set_trial(0)
        out["explore2"] = phase(lambda: explore(robot, **pinned))[0]
        limits = default_limits(robot, max_force=400, max_normal_force=400, below=0.08, max_acceleration=12)
        out["replay"] = phase(lambda: replay_motion(robot, demo.state, limits))[0]  # type: ignore[attr-defined]
    finally:
        robot.disconnect()
    return out


def main(argv: list[str]) -> None:
    path = Path(argv[0]) if argv else FIXTURE
    arrays = {}
    for sponge, sensor, seed in SCENARIOS:
        for phase, force in run_scenario(sponge, sensor, seed).items():
            arrays[f"{sponge}/{sensor}/{seed}/{phase}"] = force
            print(f"{sponge} {sensor} {phase}: {force.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])

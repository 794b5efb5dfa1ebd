"""Freeze simulated exploration episodes for tests/test_record_values.py.

    PYTHONPATH=<checkout of the reference commit> .venv/bin/python scripts/exploration_fixture.py [OUT.npz]

Writes tests/data/exploration_episodes.npz: the force, state and action arrays (float32, as
recorded) of `RANDOM` episodes of seed `SEED` (`explore_episodes`, the recorder's path) and of one
`explore(robot)` on each of the `GRID` sponges through the robot's dict API. The committed file was
made from 06a93ad, before the recording path was sped up (issue 26), so the test holds the faster
code to the arrays the original code recorded.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "data" / "exploration_episodes.npz"
SEED = 0
RANDOM = range(4)
GRID = ("k1-f1", "k4-f3")  # the softest, smoothest and the stiffest, roughest (the 50-iteration solver rule)
FIELDS = ("force", "state", "action")


def grid_episodes() -> dict[str, object]:
    """`explore(robot)` on each GRID sponge, in that order, on one simulated arm (dict API)."""
    from hapticlog.record.exploration import explore
    from hapticlog.robots.factory import make_sim_robot
    from hapticlog.sponges import GRID as SPONGES

    robot = make_sim_robot()
    try:
        out = {}
        for name in GRID:
            robot.set_sponge(SPONGES[name])
            out[name] = explore(robot)
        return out
    finally:
        robot.disconnect()


def main(argv: list[str]) -> None:
    from hapticlog.record.workers import explore_episodes

    path = Path(argv[0]) if argv else FIXTURE
    arrays = {}
    episodes = {f"seed{SEED}/{i}": ep for i, ep in explore_episodes(SEED, RANDOM, 1)}
    episodes |= {f"grid/{name}": ep for name, ep in grid_episodes().items()}
    for key, ep in episodes.items():
        for field in FIELDS:
            arrays[f"{key}/{field}"] = getattr(ep, field)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    print(f"wrote {path}: {', '.join(episodes)}")


if __name__ == "__main__":
    main(sys.argv[1:])

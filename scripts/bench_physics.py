"""Recording exploration episodes against the physics alone, measured side by side in one run.

    .venv/bin/python scripts/bench_physics.py [--episodes 200] [--repeats 3] [--workers 1 2] [--seed 0]
    .venv/bin/python scripts/bench_physics.py --profile [--episodes 50]

The reference (`bare_physics`) is the physics the recording cannot do without, per episode: the
scene's reset (joints home, a collision pass, one settling period, the tare), then for every 10 ms
frame of the same commanded path (first-contact search, 200 press + 200 lateral frames; no lift,
which the recorder's workers skip) the inverse kinematics on the kinematic twin seeded with the previous solution (memoised on
that solution and the target, as the scene does: episodes repeat their paths, and one IK call costs
about a third of the period's physics), the servo targets, the solver-iteration rule, 3 physics
substeps and one F/T joint reading; nothing else (no observation dicts, no end-effector pose, no
sensor frame transform outside the contact search, no episode arrays, no writer). It commands exactly the targets the recording does (`main` checks this),
so it simulates the same contacts with the same solver work. `recording` is `record_exploration`
into a temporary dataset: the path of `hapticlog record explore`. `simulation` is
`explore_episodes` alone (everything but the writer). Each function takes (episodes, workers, seed)
and returns wall seconds, start-up included on both sides (scene and worker pool creation), so
scripts/bench.py can call them; `main` interleaves them in rounds and prints the ratios.

`--profile`: cProfile of `--episodes` recorded episodes in this one process (workers=1), its time
grouped into physics, inverse kinematics, control, sensor model, conversion and the writer.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import hapticlog  # noqa: F401  (quiets torchcodec's FFmpeg traceback)
from hapticlog.episode import EXPLORATION_FRAMES
from hapticlog.record.exploration import advance_exploration
from hapticlog.robots.contact import CONTACT_THRESHOLD_N, MAX_SEARCH_M, PRESS_SPEED
from hapticlog.robots.sim.bullet import pybullet as p
from hapticlog.robots.sim.model import FT_JOINT, N_ARM_JOINTS, TCP_LINK
from hapticlog.robots.sim.scene import (
    DOWN,
    HARD_DRAG_N,
    IK_ITERATIONS,
    SOLVER_ITERATIONS,
    SOLVER_ITERATIONS_HARD,
    WipingScene,
)
from hapticlog.sponges import random_sponge

_JOINTS = list(range(N_ARM_JOINTS))
_DZ = PRESS_SPEED / 100  # the contact search's descent per 10 ms frame


class _Bare:
    """One scene driven by raw PyBullet calls only (the scene object supplies ids, gains, home, tare)."""

    def __init__(self) -> None:
        self.scene = WipingScene()
        self.ik: dict = {}  # (previous solution, target) -> solution, as the scene memoises it

    def episode(self, seed: int, index: int, commanded: list | None = None) -> None:
        s = self.scene
        sponge = random_sponge(seed, index)
        s.set_sponge(sponge.stiffness, sponge.lateral_friction, sponge.spinning_friction)
        s.reset_to_home()  # resets, one collision pass, one settling period, tare: physics too
        self.q = tuple(s.home_q)
        self.ft = p.getJointState(s.robot, FT_JOINT, physicsClientId=s.client)[2]
        target = np.array(p.getLinkState(s.robot, TCP_LINK, physicsClientId=s.client)[4])
        for _ in range(round(MAX_SEARCH_M / _DZ)):  # first contact: the tared world fz, as the arm reads it
            target[2] -= _DZ
            self.frame(target)
            fx, fy, fz = self.ft[:3]
            r = p.getMatrixFromQuaternion(p.getLinkState(s.robot, FT_JOINT, physicsClientId=s.client)[5])
            if -(r[6] * fx + r[7] * fy + r[8] * fz) - s._tare[2] > CONTACT_THRESHOLD_N:
                break
        else:
            raise RuntimeError("no contact")
        for i in range(EXPLORATION_FRAMES):
            advance_exploration(target, i)
            self.frame(target)
            if commanded is not None:
                commanded.append(target.copy())
        # no lift: the recorder's workers skip it (hapticlog.record.workers.explore_sponge)

    def frame(self, target) -> None:
        s, c = self.scene, self.scene.client
        xyz = (float(target[0]), float(target[1]), float(target[2]))
        key = (self.q, *xyz)
        q = self.ik.get(key)
        if q is None:
            p.resetJointStatesMultiDof(s._ik_robot, _JOINTS, [[v] for v in self.q], physicsClientId=s._ik_client)
            q = self.ik[key] = p.calculateInverseKinematics(
                s._ik_robot,
                TCP_LINK,
                xyz,
                DOWN,
                maxNumIterations=IK_ITERATIONS,
                residualThreshold=1e-7,
                physicsClientId=s._ik_client,
            )[:N_ARM_JOINTS]
        self.q = q
        p.setJointMotorControlArray(
            s.robot,
            _JOINTS,
            p.POSITION_CONTROL,
            targetPositions=self.q,
            forces=s._forces,
            positionGains=s._kp,
            physicsClientId=c,
        )
        n = SOLVER_ITERATIONS_HARD if s.lateral_friction * abs(self.ft[2]) > HARD_DRAG_N else SOLVER_ITERATIONS
        if n != s._iterations:  # the scene's own record of the setting: its reset restores it
            p.setPhysicsEngineParameter(numSolverIterations=n, physicsClientId=c)
            s._iterations = n
        for _ in range(s.substeps):
            p.stepSimulation(physicsClientId=c)
        self.ft = p.getJointState(s.robot, FT_JOINT, physicsClientId=c)[2]


_worker: _Bare | None = None


def _init_worker() -> None:
    global _worker
    _worker = _Bare()


def _worker_episode(task: tuple[int, int]) -> int:
    assert _worker is not None
    _worker.episode(*task)
    return task[1]


def bare_physics(episodes: int, workers: int, seed: int) -> float:
    """Wall seconds for the physics alone of episodes 0..episodes-1, in `workers` processes
    (1: this one; more: a fork pool handing out episodes as the recorder's does)."""
    t0 = time.perf_counter()
    if workers <= 1:
        bare = _Bare()
        for i in range(episodes):
            bare.episode(seed, i)
        bare.scene.close()
    else:
        pool = multiprocessing.get_context("fork").Pool(workers, initializer=_init_worker)
        try:
            done = sum(1 for _ in pool.imap(_worker_episode, ((seed, i) for i in range(episodes)), chunksize=4))
            assert done == episodes
            pool.close()
        finally:
            pool.terminate()
            pool.join()
    return time.perf_counter() - t0


def simulation(episodes: int, workers: int, seed: int) -> float:
    """Wall seconds for `explore_episodes` alone: the recorder's simulation, nothing written."""
    from hapticlog.record.workers import explore_episodes

    t0 = time.perf_counter()
    done = sum(1 for _ in explore_episodes(seed, range(episodes), workers))
    assert done == episodes
    return time.perf_counter() - t0


def recording(episodes: int, workers: int, seed: int) -> float:
    """Wall seconds for `record_exploration` of `episodes` into a new dataset (`hapticlog record
    explore`'s path; removing the temporary dataset afterwards is not counted)."""
    from hapticlog.record.recorder import record_exploration

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = record_exploration(Path(tmp) / "rec", episodes, seed, workers=workers)
        seconds = time.perf_counter() - t0
        assert summary.total == episodes
    return seconds


def same_commands(seed: int, indices: range) -> bool:
    """Whether the reference commands exactly the targets the recording records as its actions."""
    from hapticlog.record.workers import explore_episodes

    bare = _Bare()
    try:
        for i, ep in explore_episodes(seed, indices, 1):
            commanded: list = []
            bare.episode(seed, i, commanded)
            if not np.array_equal(np.asarray(commanded, dtype=np.float32), ep.action):
                return False
    finally:
        bare.scene.close()
    return True


_GROUPS = (  # cProfile function name -> what it is part of (first match wins)
    ("physics", ("stepSimulation", "performCollisionDetection")),
    ("inverse kinematics", ("calculateInverseKinematics", "resetJointStatesMultiDof")),
    ("control (servo, solver rule)", ("setJointMotorControlArray", "setPhysicsEngineParameter", "getJointState")),
    ("sensor model (pose, frame transform)", ("getLinkState", "getMatrixFromQuaternion", "_raw_wrench_world")),
)


def profile(episodes: int, seed: int) -> None:
    """cProfile of `record_exploration` in this process, grouped (see _GROUPS; the writer is every
    function under hapticlog/dataset, the rest of the episode loop is conversion and bookkeeping)."""
    import cProfile
    import pstats

    recording(2, 1, seed)  # warm-up: first imports of the writer's modules
    prof = cProfile.Profile()
    prof.enable()
    wall = recording(episodes, 1, seed)
    prof.disable()
    stats = pstats.Stats(prof)
    totals: dict[str, float] = {}
    for (filename, _, name), (_, _, tottime, _, _) in stats.stats.items():  # type: ignore[attr-defined]
        group = next((g for g, names in _GROUPS if any(n in name for n in names)), None)
        if group is None:
            group = (
                "writer" if "/dataset/" in filename or "pyarrow" in filename else "other Python (loop, dicts, arrays)"
            )
        totals[group] = totals.get(group, 0.0) + tottime
    total = sum(totals.values())
    print(f"{episodes} episodes recorded under cProfile: wall {wall:.2f} s, profiled {total:.2f} s")
    for group, t in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f"  {group:40s} {1000 * t / episodes:7.2f} ms/episode  {100 * t / total:5.1f} %")
    stats.sort_stats("tottime").print_stats(25)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="profile one process's recording instead")
    args = parser.parse_args()
    if args.profile:
        profile(args.episodes, args.seed)
        return
    if not same_commands(args.seed, range(3)):
        raise SystemExit("the reference does not command the recording's targets: it would not be the same physics")
    recording(2, 1, args.seed)  # warm-up: the writer's imports, first-touch allocations
    rows: dict[int, list[tuple[tuple[float, float], ...]]] = {w: [] for w in args.workers}
    for r in range(args.repeats):
        for w in args.workers:
            bare, sim, rec = (
                cpu_and_wall(f, args.episodes, w, args.seed) for f in (bare_physics, simulation, recording)
            )
            rows[w].append((bare, sim, rec))
            print(
                f"round {r + 1}, {w} worker(s), {args.episodes} episodes, wall (CPU) s: bare physics {bare[0]:.2f} "
                f"({bare[1]:.2f}), simulation {sim[0]:.2f} ({sim[1]:.2f}), recording {rec[0]:.2f} ({rec[1]:.2f}) "
                f"-> recording rate / physics rate {bare[0] / rec[0]:.3f} (CPU {bare[1] / rec[1]:.3f}; "
                f"simulation alone {bare[0] / sim[0]:.3f}, CPU {bare[1] / sim[1]:.3f})",
                flush=True,
            )
    for w, runs in rows.items():
        wall = [bare[0] / rec[0] for bare, _, rec in runs]
        cpu = [bare[1] / rec[1] for bare, _, rec in runs]
        print(
            f"{w} worker(s): recording rate / bare physics rate, median of {len(runs)} rounds: wall "
            f"{statistics.median(wall):.3f} ({', '.join(f'{x:.3f}' for x in wall)}), CPU "
            f"{statistics.median(cpu):.3f} ({', '.join(f'{x:.3f}' for x in cpu)}); bare physics "
            f"{args.episodes / min(bare[0] for bare, _, _ in runs):.1f} episodes/s in its fastest round"
        )


def cpu_and_wall(fn, episodes: int, workers: int, seed: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one measurement; CPU counts this process and its joined workers."""
    import resource

    def cpu() -> float:
        own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

    c0 = cpu()
    wall = fn(episodes, workers, seed)
    return wall, cpu() - c0


if __name__ == "__main__":
    main()

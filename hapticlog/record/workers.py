"""The exploration's simulation workers: episode i explores `random_sponge(seed, i)` on a
simulated arm that starts from reset_to_home, so an episode is a pure function of (seed, i) and
it does not matter which process simulates it: in-process, a fork pool of `--workers`, or Ray
tasks (`--ray`). `explore_episodes` yields them in index order for the recorder to commit."""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Iterator
from typing import TYPE_CHECKING

from hapticlog.episode import Episode
from hapticlog.errors import HapticlogError
from hapticlog.robots.factory import make_sim_robot
from hapticlog.sponges import random_sponge

if TYPE_CHECKING:
    from hapticlog.robots.sim.arm import SimArm

_worker_robot: SimArm | None = None


def _process_robot() -> SimArm:
    """This process's simulated arm, made on first use (a pool or Ray worker keeps it)."""
    global _worker_robot
    if _worker_robot is None:
        _worker_robot = make_sim_robot()
    return _worker_robot


def _init_worker() -> None:
    # The parent handles Ctrl-C / SIGTERM and stops the pool; workers must not die mid-message.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _process_robot()


def explore_sponge(robot: SimArm, seed: int, index: int) -> Episode:
    from hapticlog.record.exploration import explore

    robot.set_sponge(random_sponge(seed, index))
    # control_frame: the same values as the dict API, ~1/3 of its cost; no lift: the next episode's
    # reset_to_home() would undo it (every exploration starts from the identical state), and the
    # exploration dataset records frames 0-399 only
    return explore(robot, robot.control_frame, lift_frames=0)


def _worker_explore(task: tuple[int, int]) -> tuple[int, Episode]:
    # A pure function of (seed, index): every episode starts from reset_to_home, so which worker
    # (or which retry, under Ray) simulates it does not change it.
    seed, index = task
    return index, explore_sponge(_process_robot(), seed, index)


def check_workers(workers: int) -> None:
    """Refuse a worker count below 1 or above the CPU count. Refused rather than clamped: the
    count is the user's explicit request, and more simulation processes than cores only thrash
    (`--workers 999` forked 999 PyBullet processes and hung the machine for >10 min)."""
    cpus = os.cpu_count() or 1
    if not 1 <= workers <= cpus:
        raise HapticlogError(f"--workers must be between 1 and this machine's {cpus} CPUs, got {workers}")


def explore_episodes(
    seed: int, indices: range, workers: int, gui: bool = False, *, ray: str | None = None, block: int | None = None
) -> Iterator[tuple[int, Episode]]:
    """Yield (index, episode) in index order, simulated by `workers` processes (1: in-process),
    or, with `ray` (a cluster address), as Ray tasks of `block` episodes (hapticlog.scale.ray_map)."""
    if ray is not None:
        from hapticlog.scale.ray_map import DEFAULT_BLOCK, ordered_map

        tasks = ((seed, i) for i in indices)
        yield from ordered_map(_worker_explore, tasks, address=ray, block=block or DEFAULT_BLOCK)
        return
    if workers <= 1 or gui or len(indices) <= 1:
        robot = make_sim_robot(gui=gui)
        try:
            for i in indices:
                yield i, explore_sponge(robot, seed, i)
        finally:
            robot.disconnect()
        return
    # fork: workers inherit the imported modules instead of re-importing torch/lerobot (~5 s each).
    ctx = multiprocessing.get_context("fork")
    pool = ctx.Pool(workers, initializer=_init_worker)
    try:
        yield from pool.imap(_worker_explore, ((seed, i) for i in indices), chunksize=4)
        pool.close()
    finally:
        pool.terminate()
        pool.join()

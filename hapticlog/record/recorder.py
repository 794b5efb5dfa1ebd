"""Recording exploration datasets (many simulated sponges) and demonstration datasets.

Exploration: episode i explores `random_sponge(seed, i)`, so the data depend only on (seed, i):
a run split over W worker processes, or interrupted and resumed, gives the same dataset as one
unbroken serial run. Workers simulate; the main process receives finished episodes in index order
and commits them in batches (hapticlog.dataset), so Ctrl-C or SIGTERM leaves every finished
episode on disk in a dataset LeRobot loads, and `--resume` carries on from there.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from hapticlog.dataset.files import HAPTICLOG_META, a_dataset
from hapticlog.dataset.reader import read_hapticlog_meta
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import Episode
from hapticlog.errors import HapticlogError
from hapticlog.robots.factory import is_simulated, make_robot_from_spec, make_sim_robot
from hapticlog.robots.options import config_from_options
from hapticlog.robots.protocol import KinaestheticRobot, is_a
from hapticlog.sponges import random_sponge

# The most exploration episodes one dataset may be asked for: about 240 GB and two weeks of
# simulation on 2 cores (~24 kB and ~0.15 CPU-s each). A larger --episodes is a typo (an extra
# digit, 1e20) that would record until the disk is full or the run is killed.
MAX_EXPLORATION_EPISODES = 10_000_000

# Sampling rule, stored with the data so a resumed run can check it is continuing the same thing.
SAMPLING = "stiffness, lateral friction log-uniform; spinning friction uniform (hapticlog.sponges.random_sponge)"


@dataclasses.dataclass
class RecordSummary:
    root: Path
    recorded: int
    total: int
    seconds: float
    interrupted: bool = False
    jitter: list = dataclasses.field(default_factory=list)  # JitterReport per paced episode
    skipped: list = dataclasses.field(default_factory=list)  # sponges --resume found already recorded

    def line(self) -> str:
        rate = self.recorded / self.seconds if self.seconds > 0 else float("nan")
        speed = f"{rate:.1f} episodes/s" if rate >= 1 else f"{self.seconds / max(self.recorded, 1):.1f} s per episode"
        head = "interrupted" if self.interrupted else "recorded"
        tail = "; continue with --resume" if self.interrupted else ""
        lines = [
            f"{head}: {self.recorded} episodes in {self.seconds:.1f} s ({speed}); {self.root} holds {self.total} episodes{tail}"
        ]
        if self.skipped:
            lines.append(f"  skipped, already recorded: {', '.join(self.skipped)}")
        lines += [f"  pacing, episode {i}: {report}" for i, report in self.jitter]
        return "\n".join(lines)


# -- worker side -------------------------------------------------------------------------------

_worker_robot = None


def _process_robot():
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


def explore_sponge(robot, seed: int, index: int) -> Episode:
    from hapticlog.record.exploration import explore

    robot.set_sponge(random_sponge(seed, index))
    return explore(robot)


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


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C for the duration, so both leave a committed dataset."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def record_exploration(
    root: str | Path,
    episodes: int,
    seed: int,
    *,
    workers: int = 1,
    resume: bool = False,
    gui: bool = False,
    commit_every: int = 50,
    on_episode: Callable[[int, Episode, object], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    ray: str | None = None,
    block: int | None = None,
) -> RecordSummary:
    """Record episodes [existing, episodes) into the exploration dataset at `root`.

    `progress(done, total)` is called after each episode; `on_episode(i, episode, sponge)` too
    (e.g. Rerun). `ray`: a Ray cluster address; the episodes are simulated there, in blocks of
    `block`, and committed here in index order: the same dataset as a local run (docs/scale.md).
    """
    root = Path(root)
    if not 1 <= episodes <= MAX_EXPLORATION_EPISODES:
        raise HapticlogError(
            f"--episodes must be between 1 and {MAX_EXPLORATION_EPISODES:_} (about 240 GB of data), got {episodes}"
        )
    check_workers(workers)
    if ray is not None and (workers != 1 or gui):
        flag = "--gui" if gui else "--workers"
        raise HapticlogError(f"{flag} is for a local run; with --ray the cluster's CPUs simulate (drop {flag})")
    if block is not None and ray is None:
        raise HapticlogError("--block sets the episodes per Ray task: it needs --ray")
    with contextlib.ExitStack() as cluster:
        if ray is not None:  # connected before the dataset is touched: a bad address leaves nothing behind
            from hapticlog.scale.ray_map import ray_session

            cluster.enter_context(ray_session(ray))
        writer = _open_exploration_writer(root, episodes, seed, resume, commit_every)
        start = writer.num_episodes
        t0 = time.perf_counter()
        recorded = 0
        interrupted = False
        with writer, sigterm_as_interrupt():
            try:
                indices = range(start, episodes)
                for index, episode in explore_episodes(seed, indices, workers, gui=gui, ray=ray, block=block):
                    sponge = random_sponge(seed, index)
                    writer.add_episode(episode, sponge)
                    recorded += 1
                    if on_episode is not None:
                        on_episode(index, episode, sponge)
                    if progress is not None:
                        progress(start + recorded, episodes)
            except KeyboardInterrupt:
                interrupted = True
    return RecordSummary(root, recorded, writer.num_episodes, time.perf_counter() - t0, interrupted)


def _open_exploration_writer(
    root: Path, episodes: int, seed: int, resume: bool, commit_every: int
) -> HapticDatasetWriter:
    """A new exploration dataset at `root`, or (`resume`) the existing one, checked to be the
    same sponge sequence and simulation and to hold no more than `episodes`."""
    from hapticlog.robots.sim.scene import DEFAULT_PHYSICS_HZ, DEFAULT_TABLE_HEIGHT

    recording = {
        "seed": seed,
        "episodes": episodes,
        "sampling": SAMPLING,
        "robot": "pybullet_iiwa",
        "physics_hz": DEFAULT_PHYSICS_HZ,
        "table_height": DEFAULT_TABLE_HEIGHT,
    }
    if resume:
        if not root.exists():
            raise HapticlogError(f"--resume: no dataset at {root} to continue")
        meta = read_hapticlog_meta(root)
        prior = meta.get("recording", {})
        made_by = "merge" if "merged_from" in prior else "select" if "selected_from" in prior else None
        if made_by is not None:
            raise HapticlogError(
                f"--resume: {root} was made by `hapticlog dataset {made_by}`, so its episodes are not one --seed's "
                "sponge sequence to continue; record into a new --root and merge the two"
            )
        if prior.get("seed") != seed:
            raise HapticlogError(
                f"--resume: {root} was recorded with --seed {prior.get('seed')}, not {seed}; "
                "resuming with another seed would mix two sponge sequences"
            )
        for key in ("sampling", "physics_hz", "table_height"):
            if key in prior and prior[key] != recording[key]:
                raise HapticlogError(
                    f"--resume: {root} was recorded with {key}={prior[key]!r}, this version records "
                    f"{key}={recording[key]!r}; the resumed episodes would not match the earlier ones"
                )
        writer = HapticDatasetWriter.open(root, "exploration", commit_every=commit_every)
    else:
        if (root / HAPTICLOG_META).exists():
            raise HapticlogError(
                f"{root} already holds a hapticlog dataset; pass --resume to continue it or choose a new --root"
            )
        writer = HapticDatasetWriter.create(root, "exploration", recording=recording, commit_every=commit_every)
    if writer.num_episodes > episodes:
        writer.close()  # releases (and removes) the lock: the refused dataset is left as it was
        raise HapticlogError(f"{root} already holds {writer.num_episodes} episodes, more than --episodes {episodes}")
    return writer


# -- demonstrations ----------------------------------------------------------------------------


def demo_seed(seed: int, episode_index: int) -> int:
    """The demonstrator's variability seed for one episode: depends on (seed, episode index)."""
    import numpy as np

    return int(np.random.SeedSequence([seed, episode_index]).generate_state(1)[0])


def _check_same_demo_settings(root: Path, prior: dict, recording: dict, config: dict, episodes: list[dict]) -> None:
    """Refuse to add to a demo dataset episodes recorded with another seed, robot, table or
    demonstrator: they would not be the demonstrations the dataset describes."""
    for key in ("seed", "robot", "table_height"):
        if key in prior and prior[key] != recording[key]:
            flag = {"seed": "--seed", "robot": "--robot"}.get(key, key)
            raise HapticlogError(
                f"{root} was recorded with {flag} {prior[key]!r}, not {recording[key]!r}; adding to it would mix "
                "two recordings (use the same settings, or another --root)"
            )
    for extra in episodes:
        earlier = {k: v for k, v in extra.get("demonstrator", {}).items() if k != "seed"}
        for key, value in earlier.items():
            now = config.get(key)
            if (list(now) if isinstance(now, tuple) else now) != value:
                raise HapticlogError(
                    f"{root} was recorded with --demonstrator-option {key}={json.dumps(value)}, not {json.dumps(now)}; "
                    "adding to it would mix two demonstrators (use the same options, or another --root)"
                )


def record_demos(
    root: str | Path,
    sponges: list,
    seed: int = 0,
    *,
    robot=None,
    demonstrator: dict | None = None,
    realtime: bool = False,
    resume: bool = False,
    on_episode: Callable[[int, Episode, object], None] | None = None,
    prompt: Callable[[str], None] | None = None,
) -> RecordSummary:
    """For each sponge, one 2400-frame episode: the standard exploration (frames 0-399), then a
    kinaesthetic demonstration (frames 400-2399, `wipe`). Appends to an existing demo dataset.

    A dataset holds one demonstration per sponge: a sponge it already holds is refused, unless
    `resume`, which skips those and records the rest (the way to finish an interrupted run).
    Adding to a dataset recorded with another seed, robot, table height or demonstrator options
    is refused either way. On the simulator the demonstrator model (hapticlog.record.demonstrator) moves
    the compliant arm; on a real arm a person does, `prompt(message)` is called before each
    sponge (mount it, then go), and the loop is always paced to 100 Hz.
    """
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demonstrator import DemonstratorConfig, check_wipe, demonstrate, record_kinaesthetic
    from hapticlog.record.exploration import explore
    from hapticlog.robots.pacing import PacedRobot
    from hapticlog.sponges import names
    from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

    root = Path(root)
    # check the options before anything connects or moves
    options = dict(demonstrator or {})
    if "seed" in options:
        raise HapticlogError("--demonstrator-option seed: each episode's seed derives from --seed; use --seed")
    config = config_from_options(DemonstratorConfig, options, "--demonstrator-option", "the demonstrator")
    if resume:  # what is at root, said as it is: no folder, not a LeRobot dataset, another tool's...
        kind = read_hapticlog_meta(root)["kind"]  # (meta/hapticlog.json dropped by LeRobot's tools is fine)
        if kind != "demo":
            raise HapticlogError(f"--resume: {root} is {a_dataset(kind)}, not a demo dataset to continue")
    robot = make_robot_from_spec("sim") if robot is None else robot
    robot_name = getattr(robot, "name", type(robot).__name__)
    if not is_a(robot, KinaestheticRobot):
        raise HapticlogError(
            f"robot {robot_name!r} has no kinaesthetic (gravity-compensation) mode, so no demonstration can be "
            "recorded on it; see docs/robots.md"
        )
    connected_here = not robot.is_connected
    if connected_here:
        try:
            robot.connect()
        except ValueError as err:  # a config value the driver refuses (e.g. the sim's physics rate)
            raise HapticlogError(f"--robot-option: robot {robot_name!r}: {err}") from None
    recorded = 0
    interrupted = False
    jitter: list = []
    skipped: list = []
    try:
        simulated = is_simulated(robot)
        if simulated:
            from hapticlog.robots.sim.scene import SPONGE_SIZE

            obs = robot.get_observation()  # the hand takes the arm where the exploration leaves it
            check_wipe(config, (obs["x"], obs["y"]), (SPONGE_SIZE[0] / 2, SPONGE_SIZE[1] / 2))
        table_height = getattr(robot, "table_height", DEFAULT_TABLE_HEIGHT)
        recording = {"seed": seed, "robot": robot_name, "table_height": table_height}
        writer = HapticDatasetWriter.open_or_create(root, "demo", recording=recording, commit_every=1)
        self_paced = realtime or not simulated
        with writer, sigterm_as_interrupt():
            if writer.num_episodes:
                held = HapticDataset.open(root, "demo")
                _check_same_demo_settings(
                    root,
                    writer.hl_meta.get("recording", {}),
                    recording,
                    dataclasses.asdict(config),
                    held.sponge_records,
                )
                # the same values (whatever the name) or the same name: a sponge already demonstrated
                done = {k for s in held.sponges for k in (s.values, s.name) if k is not None}
                skipped = [s for s in sponges if {s.values, s.name} & done]
                if skipped and not resume:
                    raise HapticlogError(
                        f"{root} already holds a demonstration of {', '.join(names(skipped))}; pass --resume to "
                        "record only the sponges it lacks, or choose another --root"
                    )
                sponges = [s for s in sponges if s not in skipped]
            t0 = time.perf_counter()
            try:
                for sponge in sponges:
                    index = writer.num_episodes
                    if simulated:
                        robot.set_sponge(sponge)
                    elif prompt is not None:
                        prompt(f"mount sponge {sponge.name or sponge}, then press Enter")
                    exploration = explore(PacedRobot(robot) if self_paced else robot)
                    if not simulated and prompt is not None:
                        prompt("press Enter, then wipe the table in circles for 20 s (the arm goes compliant)")
                    # a fresh pacer for the demonstration, so the prompt's pause is not a "period"
                    paced = PacedRobot(robot) if self_paced else robot
                    if simulated:
                        episode_config = dataclasses.replace(config, seed=demo_seed(seed, index))
                        wipe = demonstrate(paced, episode_config)
                        extra: dict[str, Any] = {"demonstrator": dataclasses.asdict(episode_config)}
                    else:
                        wipe = record_kinaesthetic(paced)
                        extra = {}
                    episode = Episode.concat([exploration, wipe])
                    if self_paced:
                        report = paced.pacer.report()
                        extra["pacing"] = report.to_json() if report else None
                        if report:
                            jitter.append((index, report))
                    writer.add_episode(episode, sponge, extra)
                    recorded += 1
                    if on_episode is not None:
                        on_episode(index, episode, sponge)
            except KeyboardInterrupt:
                interrupted = True
    finally:
        if connected_here:
            robot.disconnect()
    return RecordSummary(
        root,
        recorded,
        writer.num_episodes,
        time.perf_counter() - t0,
        interrupted,
        jitter,
        names(skipped) if resume else [],
    )

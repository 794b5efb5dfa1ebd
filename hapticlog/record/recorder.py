"""Recording exploration datasets (many simulated sponges), and what both recorders share (the
summary, SIGTERM treated as Ctrl-C); demonstration datasets are hapticlog.record.demos.

Exploration: episode i explores `random_sponge(seed, i)`, so the data depend only on (seed, i):
a run split over W worker processes (hapticlog.record.workers), or interrupted and resumed, gives
the same dataset as one unbroken serial run. Workers simulate; the main process receives finished
episodes in index order and commits them in batches (hapticlog.dataset), so Ctrl-C or SIGTERM
leaves every finished episode on disk in a dataset LeRobot loads, and `--resume` carries on from
there.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, NoReturn

from hapticlog.dataset.files import HAPTICLOG_META
from hapticlog.dataset.reader import read_hapticlog_meta
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import Episode
from hapticlog.errors import HapticlogError
from hapticlog.record.workers import check_workers, explore_episodes
from hapticlog.sponges import random_sponge

if TYPE_CHECKING:
    from hapticlog.robots.pacing import JitterReport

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
    jitter: list[tuple[int, JitterReport]] = dataclasses.field(default_factory=list)  # per paced episode
    skipped: list[str] = dataclasses.field(default_factory=list)  # sponges --resume found already recorded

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


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C for the duration, so both leave a committed dataset."""

    def handler(signum: int, frame: FrameType | None) -> NoReturn:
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

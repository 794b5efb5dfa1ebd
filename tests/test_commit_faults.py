"""The writer stopped at every step of its commits: every stop leaves a dataset that LeRobot and
hapticlog read alike, holding exactly the episodes of the commits that finished (issue 22).

Each case runs the writer in a forked child that dies (os._exit, no clean-up, as kill -9) just
before its k-th file-system change (a mkdir, link, rename, replace, unlink, rmdir or the folder
swap), for k = 1, 2, ... until a child finishes. No timing is involved: every step is hit once.
After each stop the parent reads the folder with LeRobotDataset and HapticDataset, then resumes the
recording with a new writer and checks that the finished dataset holds every episode once.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import hapticlog.dataset.files as files
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import Episode, exploration_phases
from hapticlog.sponges import random_sponge

STOPPED = 97  # the child's exit status when it stopped itself at step k
EPISODES = 5  # committed in batches of 3: a first commit, then one more (on close)
COMMIT_EVERY = 3
_OS_STEPS = ("mkdir", "link", "rename", "replace", "unlink", "rmdir")


def _episodes() -> list[Episode]:
    rng = np.random.default_rng(3)
    phases = exploration_phases()
    return [
        Episode(rng.normal(size=(400, 6)), rng.normal(size=(400, 3)), rng.normal(size=(400, 3)), phases)
        for _ in range(EPISODES)
    ]


EPS = _episodes()


def _record(root: Path, start: int) -> None:
    """Episodes start..EPISODES-1 into `root`: a new dataset when start is 0, else appended."""
    if start == 0:
        writer = HapticDatasetWriter.create(root, "exploration", commit_every=COMMIT_EVERY)
    else:
        writer = HapticDatasetWriter.open(root, "exploration", commit_every=COMMIT_EVERY)
    with writer:
        for i in range(start, EPISODES):
            writer.add_episode(EPS[i], random_sponge(0, i))


def _stop_at(k: int) -> None:
    """In the child: die just before the k-th file-system change."""
    count = [0]

    def step(fn):
        def wrapped(*args, **kwargs):
            count[0] += 1
            if count[0] == k:
                os._exit(STOPPED)
            return fn(*args, **kwargs)

        return wrapped

    for name in _OS_STEPS:
        setattr(os, name, step(getattr(os, name)))
    files._renameat2 = step(files._renameat2)


def _run_stopped(root: Path, start: int, k: int, action=None) -> bool:
    """Record (or run `action()`) in a child that stops at step k; True if it stopped, False if it
    finished first."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            _stop_at(k)
            if action is None:
                _record(root, start)
            else:
                action()
        except BaseException:
            os._exit(1)
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    assert code in (0, STOPPED), f"the writer failed (exit {code}) at step {k}, not by the stop"
    return code == STOPPED


_VIEWS: dict[str, tuple[int, int, dict, list[int]]] = {}


def _tree_digest(root: Path) -> str:
    """Every file's relative path and bytes under `root` but the writer's lock (it holds the stopped
    writer's pid, and LeRobot never opens it): two stops that leave the same digest leave the same
    dataset, so LeRobot (deterministic) loads the same from both."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p != root / files.LOCK_PATH):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _lerobot_view(root: Path) -> tuple[int, int, dict, list[int]]:
    """(total_episodes, total_frames) as LeRobot's metadata says, and the frames and episode rows
    LeRobot actually loads. Most stops leave the dataset as an earlier stop did (a commit builds its
    next state beside the dataset), so LeRobot's load (most of this test's time) is made once per
    distinct dataset, keyed by its bytes."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    key = _tree_digest(root)
    if key not in _VIEWS:
        ds = LeRobotDataset("hapticlog/faults", root=root)
        frames = ds.hf_dataset.with_format("numpy")[:]
        _VIEWS[key] = (ds.meta.total_episodes, ds.meta.total_frames, frames, list(ds.meta.episodes["episode_index"]))
    return _VIEWS[key]


def _check_consistent(root: Path, finished: set[int], lerobot: bool = True) -> int:
    """The dataset at `root` (or its absence) is one finished commit, the same for LeRobot and us."""
    if not root.exists():
        assert 0 in finished, "the dataset vanished after a commit had finished"
        return 0
    ours = HapticDataset.open(root)
    total = ours.num_episodes
    assert total in finished, f"{total} episodes is not the end of a commit"
    if lerobot:
        lerobot_total, frames, loaded, episode_rows = _lerobot_view(root)
        assert lerobot_total == total
        assert episode_rows == list(range(total)), "LeRobot's episodes metadata disagrees with info.json"
        assert frames == len(loaded["index"]) == 400 * total, "LeRobot loads frames info.json does not count"
        assert sorted(set(loaded["episode_index"].tolist())) == list(range(total))
    for i in range(total):
        np.testing.assert_array_equal(ours.episode(i).force, EPS[i].force.astype(np.float32))
    return total


def _hidden_siblings(root: Path) -> list[Path]:
    return sorted(root.parent.glob(f".{root.name}.*"))


@pytest.mark.parametrize("start", [0, 1], ids=["new-dataset", "append"])
def test_a_stop_at_every_step_of_a_commit_leaves_a_consistent_dataset(tmp_path, start):
    base = tmp_path / "base"
    if start:  # an existing dataset of one episode, to append to
        with HapticDatasetWriter.create(base, "exploration", commit_every=1) as writer:
            writer.add_episode(EPS[0], random_sponge(0, 0))
    # the episode counts a finished commit leaves: appending to one episode commits 3, then 1 on
    # close; a new dataset (nothing at its root before its first commit) 3, then 2 on close
    finished = {1, 4, 5} if start else {0, 3, 5}
    stops = 0
    seen: set[int] = set()
    for k in range(1, 1000):
        case = tmp_path / f"k{k:03d}"
        case.mkdir()
        root = case / "explore"
        if start:
            shutil.copytree(base, root)
        if not _run_stopped(root, start, k):
            break
        stops += 1
        total = _check_consistent(root, finished)
        seen.add(total)
        # a new writer finishes the recording from there, and removes what the stop left beside it
        _record(root, total)
        assert _check_consistent(root, {EPISODES}, lerobot=False) == EPISODES  # an unstopped commit
        assert _hidden_siblings(root) == []
        shutil.rmtree(case)
    else:
        pytest.fail("the writer never finished")
    assert stops > 40  # both commits were stopped at each of their steps
    assert finished - {EPISODES} <= seen <= finished, f"stops left only {sorted(seen)} episodes"


def test_a_stopped_merge_leaves_nothing_at_out_and_runs_again(tmp_path):
    """`dataset merge` writes its output as one new dataset (one commit): stopped at any step, --out
    does not exist (LeRobot would try the Hub for a folder holding only meta/) and the same merge
    runs again; the sources are untouched."""
    from hapticlog.dataset.edit import merge

    sources = []
    for j, eps in enumerate((EPS[:2], EPS[2:])):
        sources.append(tmp_path / f"src{j}")
        with HapticDatasetWriter.create(sources[-1], "exploration", commit_every=10) as writer:
            for i, ep in enumerate(eps):
                writer.add_episode(ep, random_sponge(0, 2 * j + i))
    before = {p: p.read_bytes() for src in sources for p in sorted(src.rglob("*")) if p.is_file()}
    stops, absent = 0, 0
    for k in range(1, 1000):
        out = tmp_path / f"k{k:03d}" / "merged"
        out.parent.mkdir()
        if not _run_stopped(out, 0, k, action=lambda out=out: merge(sources, out)):
            break
        stops += 1
        if out.exists():  # stopped after its one commit (removing the old hidden folder): complete
            assert _check_consistent(out, {EPISODES}, lerobot=False) == EPISODES
        else:
            absent += 1
            if absent % 8 == 1:  # the same merge runs again, removing what the stop left
                assert merge(sources, out) == EPISODES
                assert _check_consistent(out, {EPISODES}) == EPISODES
                assert _hidden_siblings(out) == []
        shutil.rmtree(out.parent)
    else:
        pytest.fail("the merge never finished")
    assert absent > 5 and stops > absent
    assert before == {p: p.read_bytes() for src in sources for p in sorted(src.rglob("*")) if p.is_file()}

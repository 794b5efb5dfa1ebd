"""Writing hapticlog datasets: LeRobot v3.0 datasets written in crash-safe batches (reading: dataset.reader).

Layout (all of it LeRobot's own v3.0 format, written with hapticlog.dataset.lerobot_format's copies of
LeRobot's schema, stats and metadata helpers, each tested equal to LeRobot's, so
`LeRobotDataset(repo_id, root=DIR)` reads it as its own; writing never imports lerobot):

    DIR/meta/info.json                       LeRobot info; its episode count is the commit point
    DIR/meta/stats.json, meta/tasks.parquet  LeRobot stats and tasks (`press`, `lateral`, `wipe`)
    DIR/meta/episodes/chunk-*/file-*.parquet LeRobot per-episode metadata and stats
    DIR/data/chunk-*/file-*.parquet          frames, with each episode's sponge as `label.sponge`
                                             (the labels, never inputs; the kind in its feature info;
                                             an append keeps an older dataset's `observation.sponge`)
    DIR/meta/sponges.jsonl                   hapticlog: one sponge per episode, exact, with extras
    DIR/meta/hapticlog.json                  hapticlog: dataset kind and how it was recorded

Why not LeRobot's `add_frame`/`save_episode`: that path costs ~230-330 ms per 400-frame episode here (docs/bench/record.json),
90% of it an image-embedding pass that does nothing without images, and it keeps a parquet file
open across episodes, so a crash leaves a data file without a footer and an info.json that
counts episodes whose metadata is still in a buffer.

The commit point is one atomic step for every reader, LeRobot's included (LeRobot reads info.json's
counts and globs every parquet file, so no order of writes inside the dataset is consistent at every
instant). A new dataset is built under a hidden name beside DIR and renamed to DIR at its first
commit, so DIR never holds a dataset of 0 episodes. Each later commit builds the next state beside
DIR (hard links to every committed file, the new data and episodes-metadata files, new stats,
sponges and info.json) and swaps the two folders with renameat2(RENAME_EXCHANGE)
(hapticlog.dataset.files). A crash at any instant leaves DIR as it was before or after a commit,
plus a hidden folder beside it that the next writer removes; it loses at most the uncommitted
episodes. On a filesystem that cannot swap folders, commits write into DIR in the order data,
episodes metadata, stats, sponges, info.json, and reopening finishes or removes what a crash left
(hapticlog.dataset.repair.repair_commit); there LeRobot may see a commit's data file a moment
before its info.json.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hapticlog.dataset.files import (
    FORMAT_VERSION,
    HAPTICLOG_META,
    KINDS,
    SPONGES_META,
    CreatedMeanwhile,
    WriterLock,
    a_dataset,
    atomic_write_text,
    can_exchange,
    chunk_file,
    exchange_dirs,
    fsync_dir,
    link_tree,
    read_json,
    refuse_inside_dataset,
    remove_stale_workspaces,
    sibling_workspace,
    write_frames,
    write_info,
    write_parquet_atomically,
    write_rows,
    write_stats,
)
from hapticlog.dataset.frames import frames_and_rows
from hapticlog.dataset.labels import SPONGE_KEY, committed_sponge_lines, sponge_feature
from hapticlog.dataset.lerobot_format import (
    DEFAULT_DATA_PATH,
    DEFAULT_EPISODES_PATH,
    DEFAULT_TASKS_PATH,
    INFO_PATH,
    DatasetInfo,
    aggregate_stats,
    hf_arrow_schema,
    load_info,
    load_stats,
    load_tasks,
    new_dataset_info,
    tasks_table,
)
from hapticlog.dataset.lerobot_recorded import in_lerobot_alignment
from hapticlog.dataset.reader import HapticDataset, read_hapticlog_meta
from hapticlog.dataset.repair import repair_commit
from hapticlog.dataset.robot_names import robot_type_of
from hapticlog.dataset.verify import next_file_number, verify_for_append
from hapticlog.episode import (
    FEATURES,
    FPS,
    PHASES,
    Episode,
)
from hapticlog.errors import HapticlogError
from hapticlog.sponges import Sponge

_log = logging.getLogger(__name__)


class HapticDatasetWriter:
    """Appends episodes to a hapticlog dataset; commits every `commit_every` episodes and on close.

    Use as a context manager. `create` refuses a non-empty directory; `open` continues an existing
    hapticlog dataset of the same kind after checking that its files agree with its last commit
    and removing whatever a crash left behind. Every writer holds the dataset's lock until closed.
    """

    def __init__(
        self, root: Path, hl_meta: dict[str, Any], commit_every: int, lock: WriterLock, staged: Path | None = None
    ) -> None:
        self.root = Path(root)
        self.hl_meta = hl_meta
        self.commit_every = max(1, int(commit_every))
        # A new dataset lives in `staged` (hidden, beside root) until its first commit renames it.
        self._staged = staged
        here = staged or self.root
        self.info = load_info(here)
        self.stats = load_stats(here)
        tasks_path = here / "meta/tasks.parquet"
        self.tasks: dict[str, int] = load_tasks(here) if tasks_path.exists() else {}
        self.features = self.info.features
        self.schema = hf_arrow_schema(self.features)
        self._pending: list[tuple[Episode, Sponge, dict[str, Any] | None]] = []
        self._lock: WriterLock | None = lock
        # Files this writer wrote for the pending commit: the only existing files it may replace
        # (when a commit interrupted part-way runs again).
        self._uncommitted: set[Path] = set()
        self._file_number = next_file_number(staged or self.root, self.info.chunks_size)
        self._swap = staged is None and can_exchange(self.root.parent)
        self._join_if_created_meanwhile = False  # open_or_create sets it

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        root: str | Path,
        kind: str,
        *,
        repo_id: str | None = None,
        recording: dict[str, Any] | None = None,
        commit_every: int = 50,
        flag: str = "--root",
    ) -> HapticDatasetWriter:
        """A new dataset at `root`; `flag` is the option that named it, for the refusal."""
        if kind not in KINDS:
            raise HapticlogError(f"unknown dataset kind {kind!r}; expected one of {', '.join(KINDS)}")
        root = Path(root)
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise HapticlogError(
                f"{root} already exists and is not empty; choose a new {flag} (nothing in it was touched)"
            )
        refuse_inside_dataset(root, f"the new dataset {flag}")  # never among another dataset's files
        # Built under a hidden name beside `root` and renamed into place at its first commit (see the
        # module docstring): `root` never holds a dataset of 0 episodes, which LeRobot cannot open.
        # The metadata is what LeRobotDatasetMetadata.create(..., use_videos=False) writes (its
        # repo_id is not stored on disk), without importing lerobot.datasets (lerobot_format).
        root.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_workspaces(root, holding_lock=False)
        try:
            staging = sibling_workspace(root, "creating")
        except OSError as err:  # read-only, full, a name too long: say so of the --root given
            raise OSError(err.errno, err.strerror, str(root)) from err
        lock = None
        try:
            (staging / "meta").mkdir()
            lock = WriterLock(staging)  # flock holds the file, not its name: it survives the rename
            features = {**FEATURES, SPONGE_KEY: sponge_feature(kind)}  # labels that travel (dataset.labels)
            write_info(new_dataset_info(FPS, features, robot_type_of(recording)), staging)
            hl_meta = {"format_version": FORMAT_VERSION, "kind": kind, "recording": recording or {}}
            atomic_write_text(staging / HAPTICLOG_META, json.dumps(hl_meta, indent=2) + "\n")
            (staging / SPONGES_META).touch()
        except BaseException:
            if lock is not None:
                lock.release()
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return cls(root, hl_meta, commit_every, lock, staged=staging)

    @classmethod
    def open(cls, root: str | Path, kind: str, *, commit_every: int = 50) -> HapticDatasetWriter:
        root = Path(root)
        hl_meta = read_hapticlog_meta(root)
        if hl_meta["kind"] != kind:
            raise HapticlogError(f"{root} is {a_dataset(hl_meta['kind'])}, not {a_dataset(kind)}")
        read_json(root / "meta/info.json")  # one clear error for a damaged commit point
        if in_lerobot_alignment(root):  # its frames are LeRobot's: appended hapticlog frames would mix the two
            raise HapticlogError(
                f"{root} was recorded by lerobot-record (LeRobot's frame alignment): add episodes with "
                "`lerobot-record ... --resume=true`, or record into a new dataset and `hapticlog dataset merge` both"
            )
        # Lock before looking further: another writer's commit in progress is not a crash leftover.
        lock = WriterLock(root)
        try:
            remove_stale_workspaces(root, holding_lock=True)
            commit = verify_for_append(root)
            if read_json(root / INFO_PATH)["total_episodes"]:
                HapticDataset.open(root, kind)  # the committed frames pass every reader's value checks
            for line in repair_commit(root, commit).lines():
                _log.warning("%s", line)
            return cls(root, hl_meta, commit_every, lock)
        except BaseException:
            lock.release()
            raise

    @classmethod
    def open_or_create(cls, root: str | Path, kind: str, **kwargs: Any) -> HapticDatasetWriter:
        root = Path(root)
        if not (root / INFO_PATH).exists():
            writer = cls.create(root, kind, **kwargs)
            writer._join_if_created_meanwhile = True
            return writer
        return cls.open(root, kind, commit_every=kwargs.get("commit_every", 50))

    # -- writing -------------------------------------------------------------------------------

    @property
    def num_episodes(self) -> int:
        """Episodes committed plus episodes waiting for the next commit."""
        return self.info.total_episodes + len(self._pending)

    def add_episode(self, episode: Episode, sponge: Sponge, extra: dict[str, Any] | None = None) -> None:
        self._pending.append((episode, sponge, extra))
        if len(self._pending) >= self.commit_every:
            self.commit()

    def commit(self) -> None:
        """Write pending episodes (data file, episodes metadata, tasks, stats, sponges, info.json)
        into the dataset's next state, then publish it in one atomic step (module docstring)."""
        if not self._pending:
            return
        if self._lock is None:
            raise RuntimeError(f"the writer of {self.root} is closed")
        if self._staged is not None:
            target = self._staged
        elif self._swap:
            target = sibling_workspace(self.root, "commit")
        else:
            target = self.root
        try:
            if target not in (self._staged, self.root):
                link_tree(self.root, target)
            info, stats, tasks = self._write_commit(target)
            self._publish(target)
        except CreatedMeanwhile:
            if not self._join_if_created_meanwhile:
                raise
            self._join_existing()  # open_or_create: another process made it first; append to it
            return
        except BaseException as err:
            if target not in (self._staged, self.root) and target.exists():
                shutil.rmtree(target, ignore_errors=True)  # not swapped in: `root` is as it was
            if isinstance(err, OSError) and err.filename and Path(err.filename).is_relative_to(target):
                # a full disk while writing the next state: name the file as it would be in --root
                rel = Path(err.filename).relative_to(target)
                raise OSError(err.errno, err.strerror, str(self.root / rel)) from err
            raise
        self.info, self.stats, self.tasks = info, stats, tasks
        self._file_number += 1
        self._pending = []
        self._uncommitted = set()

    def _join_existing(self) -> None:
        """Become a writer of the dataset another process created at `root` before this one's first
        commit, and commit the pending episodes there (open checks it is of the same kind)."""
        pending, staged = self._pending, self._staged
        assert self._lock is not None and staged is not None
        other = type(self).open(self.root, self.hl_meta["kind"], commit_every=self.commit_every)
        self._lock.release()
        shutil.rmtree(staged, ignore_errors=True)
        self.__dict__.update(other.__dict__)
        self._pending = pending
        self.commit()

    def _publish(self, target: Path) -> None:
        """Make `target` the dataset at `root`: the first commit's rename, a later commit's swap (then
        the old state, now at `target`'s name, is removed), or nothing when it was written in place."""
        if target == self.root:
            return
        if target == self._staged:
            try:
                os.rename(target, self.root)  # also over an empty folder; refused over a non-empty one
            except OSError:
                raise CreatedMeanwhile(
                    f"{self.root} was created by another process meanwhile; the {len(self._pending)} episodes "
                    f"recorded here are kept, as a complete dataset, in {target}"
                ) from None
            self._staged = None
            if self._lock is not None:
                self._lock.moved_to(self.root)
            self._swap = can_exchange(self.root.parent)
            fsync_dir(self.root.parent)
            return
        exchange_dirs(target, self.root)  # the commit point
        fsync_dir(self.root.parent)
        shutil.rmtree(target)

    def _write_commit(self, here: Path) -> tuple[DatasetInfo, dict[str, dict[str, Any]], dict[str, int]]:
        """The pending episodes' files written into `here` (the dataset's next state); returns the new
        info and stats. Idempotent, so a commit interrupted part-way (Ctrl-C, SIGTERM) can run again:
        files are replaced, never appended to, and the writer's state changes only after publishing."""
        pending = self._pending
        tasks = self._write_tasks(here, {t for ep, _, _ in pending for t in np.unique(ep.phase).tolist()})
        chunk, file = chunk_file(self._file_number, self.info.chunks_size)
        first_episode = self.info.total_episodes
        first_frame = self.info.total_frames
        columns, episode_rows, episode_stats = frames_and_rows(
            [(ep, sponge) for ep, sponge, _ in pending],
            self.schema.names,
            tasks,
            chunk,
            file,
            first_episode,
            first_frame,
        )
        frame = first_frame + len(columns["index"])

        data_rel = Path(DEFAULT_DATA_PATH.format(chunk_index=chunk, file_index=file))
        episodes_rel = Path(DEFAULT_EPISODES_PATH.format(chunk_index=chunk, file_index=file))
        for rel in (data_rel, episodes_rel):
            if (here / rel).exists() and rel not in self._uncommitted:
                raise HapticlogError(
                    f"{self.root / rel} already exists; refusing to overwrite it (nothing was changed)"
                )
        self._uncommitted |= {data_rel, episodes_rel}
        write_frames(here / data_rel, self.schema, columns)
        write_rows(here / episodes_rel, episode_rows)
        new_stats = aggregate_stats(([self.stats] if self.stats else []) + episode_stats)
        write_stats(new_stats, here)
        committed = committed_sponge_lines(here, {**self.info.to_dict(), "total_episodes": first_episode})
        committed += [
            json.dumps({"episode_index": first_episode + offset, **sponge.to_json(), **(extra or {})})
            for offset, (_, sponge, extra) in enumerate(pending)
        ]
        atomic_write_text(here / SPONGES_META, "".join(line + "\n" for line in committed))
        info = copy.copy(self.info)
        info.total_episodes = first_episode + len(pending)
        info.total_frames = frame
        info.total_tasks = len(tasks)
        info.splits = {"train": f"0:{info.total_episodes}"}
        write_info(info, here)  # the commit point where `here` is the dataset itself (no swap)
        return info, new_stats, tasks

    def close(self) -> None:
        """Commit what is pending and release the dataset's lock. A new dataset that never got an
        episode leaves nothing behind: there is nothing at `root`, and its hidden folder goes."""
        try:
            self.commit()
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None
            if self._staged is not None and not self._pending:
                shutil.rmtree(self._staged, ignore_errors=True)
                self._staged = None

    def __enter__(self) -> HapticDatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        # Episodes that finished before an error or Ctrl-C are kept: commit them.
        self.close()

    # -- internals -----------------------------------------------------------------------------

    def _write_tasks(self, here: Path, phase_indices: Iterable[int]) -> dict[str, int]:
        """The tasks after this commit (the committed ones, then any new phase), written into `here`."""
        import pyarrow.parquet as pq

        tasks = dict(self.tasks)
        for task in (PHASES[i] for i in sorted(phase_indices)):
            tasks.setdefault(task, len(tasks))
        if tasks != self.tasks or not (here / DEFAULT_TASKS_PATH).exists():
            write_parquet_atomically(pq, tasks_table(tasks), here / DEFAULT_TASKS_PATH)
        return tasks


def write_dataset(
    root: str | Path,
    kind: str,
    episodes: list[Episode],
    sponges: list[Sponge],
    extra_meta: dict[str, Any] | None = None,
) -> Path:
    """Create a dataset holding `episodes` (one sponge each) in one commit."""
    if len(episodes) != len(sponges):
        raise HapticlogError(f"{len(episodes)} episodes but {len(sponges)} sponges")
    with HapticDatasetWriter.create(root, kind, recording=extra_meta, commit_every=max(1, len(episodes))) as w:
        for ep, sp in zip(episodes, sponges, strict=True):
            w.add_episode(ep, sp)
    return Path(root)

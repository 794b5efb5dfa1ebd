"""`repair`: finish or undo what an interrupted commit left after the last info.json. It completes
a commit interrupted after all its files were written, removes only what no commit references and
refuses, naming the file, anything it cannot explain (docs/datasets.md); what the files are checked
against is hapticlog.dataset.verify."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from hapticlog.dataset.files import SPONGES_META, WriterLock, atomic_write_text, read_json, write_info, write_stats
from hapticlog.dataset.labels import read_sponges
from hapticlog.dataset.lerobot_format import DEFAULT_FEATURES, DatasetInfo, aggregate_stats, unflatten_dict
from hapticlog.dataset.verify import (
    EPISODE_COLUMNS,
    Commit,
    check_info,
    read_commit,
    read_task_names,
    required_data_columns,
    verify_for_append,
)
from hapticlog.episode import FEATURES
from hapticlog.errors import HapticlogError


@dataclasses.dataclass
class Repair:
    """What `repair` did: the episodes it recovered (committed now) and the files it removed."""

    root: Path
    recovered: range
    removed: list[Path]

    def lines(self) -> list[str]:
        """One line per thing done (none when the dataset needed nothing)."""
        out = []
        if self.recovered:
            r = self.recovered
            out.append(
                f"{self.root}: recovered episode{'s' if len(r) > 1 else ''} {r.start}"
                f"{f'..{r.stop - 1}' if len(r) > 1 else ''}, complete on disk but not yet committed "
                "(an interrupted commit, or a rolled-back meta/info.json): committed now"
            )
        if self.removed:
            names = ", ".join(str(p.relative_to(self.root)) for p in self.removed)
            out.append(f"{self.root}: discarded what an interrupted commit left incomplete: {names}")
        return out


def repair(root: str | Path) -> Repair:
    """Finish or undo what an interrupted commit left after the last info.json.

    Refuses (one HapticlogError, nothing touched) unless the files agree with info.json
    (`verify_for_append`), and takes the writers' lock. Episodes written past the commit point
    whose data file, episodes-metadata rows, sponge lines and stats are all there and agree are
    committed (stats.json, then info.json); of the rest, only what the commit provably does not
    reference goes: temporary files, episodes-metadata and data files numbered past every
    committed one that no committed episode points to, sponge lines beyond the episode count.
    stats.json is rebuilt from the committed episodes' own stats when anything changed.
    """
    root = Path(root)
    read_json(root / "meta/info.json")  # one clear error for a damaged commit point
    lock = WriterLock(root)
    try:
        return repair_commit(root, verify_for_append(root))
    finally:
        lock.release()


def _episode_stats(meta_files: list[Path]) -> list[dict[str, Any]]:
    """The per-episode stats stored in episodes-metadata files, in file order."""
    import pyarrow.parquet as pq

    return [
        unflatten_dict({k: np.asarray(v) for k, v in row.items() if k.startswith("stats/")})["stats"]
        for path in meta_files
        for row in pq.read_table(path, page_checksum_verification=True).to_pylist()
    ]


def _complete_commit(
    root: Path, info: dict[str, Any], commit: Commit
) -> tuple[dict[str, Any], Commit, dict[str, Any]] | None:
    """The largest commit past `info` whose files are all complete and agree: (its info, what it
    references, its stats), or None. A writer writes data, episodes metadata, stats and sponges
    before info.json, so episodes with all of these are what a crash just before the commit point
    (or an info.json rolled back by hand, which looks the same) leaves: finishing it loses nothing."""
    import pyarrow.parquet as pq

    data_columns = required_data_columns()
    pending = sorted(p for p in commit.leftovers if p.is_relative_to(root / "meta/episodes"))
    for k in range(len(pending), 0, -1):
        try:
            rows = [
                r
                for p in pending[:k]
                for r in pq.read_table(
                    p, columns=[*EPISODE_COLUMNS, "tasks"], page_checksum_verification=True
                ).to_pylist()
            ]
            total = max(r["episode_index"] for r in rows) + 1
            frames = max(r["dataset_to_index"] for r in rows)
            candidate = {**info, "total_episodes": total, "total_frames": frames, "splits": {"train": f"0:{total}"}}
            check_info(root, candidate, {**FEATURES, **DEFAULT_FEATURES}, exact=True)
            new = read_commit(root, candidate, data_columns)
            tasks = read_task_names(root)
            read_sponges(root, candidate)
            if new.strays or not {t for r in rows for t in r["tasks"]} <= set(tasks):
                continue
            stats = aggregate_stats(_episode_stats(new.meta_files))
        except (HapticlogError, KeyError, TypeError, ValueError):  # incomplete or disagreeing: not ours to commit
            continue
        return {**candidate, "total_tasks": len(tasks)}, new, stats
    return None


def repair_commit(root: Path, commit: Commit) -> Repair:
    info = read_json(root / "meta/info.json")
    done = info["total_episodes"]
    completed = _complete_commit(root, info, commit)
    if completed is not None:
        info, commit, stats = completed
        write_stats(stats, root)
        write_info(DatasetInfo.from_dict(info), root)  # the commit point, as the writer would have
    total = info["total_episodes"]
    # our temporary names only: `.file-F.parquet.tmp` (parquet) and `NAME.tmp` (meta/*.json*)
    temporary = [
        *root.glob("meta/*.tmp"),
        *root.glob("meta/episodes/chunk-*/.*.tmp"),
        *root.glob("data/chunk-*/.*.tmp"),
    ]
    removed: list[Path] = []
    for path in [*temporary, *commit.leftovers]:
        path.unlink()
        removed.append(path)
    sponges_path = root / SPONGES_META
    lines = sponges_path.read_text().splitlines() if sponges_path.exists() else []
    if sponges_path.exists() and len(lines) != total:
        atomic_write_text(sponges_path, "".join(line + "\n" for line in lines[:total]))
        removed.append(sponges_path)
    stats_path = root / "meta/stats.json"
    try:
        stats_ok = isinstance(json.loads(stats_path.read_text()), dict)
    except (OSError, ValueError):
        stats_ok = total == 0 and not stats_path.exists()
    if removed or not stats_ok:
        episode_stats = _episode_stats(commit.meta_files)
        if episode_stats:
            write_stats(aggregate_stats(episode_stats), root)
        elif stats_path.exists():  # no committed episode: whatever it describes was not committed
            stats_path.unlink()
    return Repair(root, range(done, total), removed)

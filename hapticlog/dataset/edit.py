"""Merging datasets and selecting episodes into a new dataset, and a dataset's summary
(`hapticlog dataset merge|select|info`).

A new dataset is written by HapticDatasetWriter like any recording (built under a temporary
name, one commit): the sources are only read, so nothing already recorded can be lost, and each
episode keeps its sponge label and its meta/sponges.jsonl extras (provenance, seeds, metrics).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from hapticlog.dataset.files import a_dataset
from hapticlog.dataset.reader import HapticDataset
from hapticlog.errors import HapticlogError
from hapticlog.sponges import Sponge

_LABEL_KEYS = ("episode_index", "stiffness", "lateral_friction", "spinning_friction", "name")


# What a dataset was recorded on: sources that disagree on one of these are not merged (the view
# draws one table, the append checks compare one value); other recording details that disagree
# (a seed, a topic) are kept as the list of each source's value, so an append still compares.
SETUP_KEYS = ("robot", "table_height", "physics_hz", "sampling")
# this dataset's own provenance, written afresh (and "episodes", an exploration's --episodes target)
_OWN_KEYS = ("merged_from", "selected_from", "episodes")


def _write(out: Path, kind: str, picked: list[tuple[HapticDataset, int]], recording: dict[str, Any]) -> int:
    from hapticlog.dataset.writer import HapticDatasetWriter

    with HapticDatasetWriter.create(
        out, kind, recording=recording, commit_every=max(1, len(picked)), flag="--out"
    ) as writer:
        for ds, i in picked:
            extra = {k: v for k, v in ds.sponge_records[i].items() if k not in _LABEL_KEYS}
            writer.add_episode(ds.recorded_episode(i), ds.sponges[i], {**extra, "copied_from": [str(ds.root), i]})
    return len(picked)


def _details(ds: HapticDataset) -> dict[str, Any]:
    details = {k: v for k, v in ds.meta.get("recording", {}).items() if k not in _OWN_KEYS}
    if not details and ds.info.get("robot_type") not in (None, "unknown"):
        details["robot"] = ds.info["robot_type"]  # meta/hapticlog.json dropped by LeRobot's tools, robot_type kept
    return details


def _recording(sources: list[HapticDataset], how: dict[str, Any]) -> dict[str, Any]:
    """The new dataset's recording details: the sources' own (seed, robot, table height, ...), so
    later appends are checked against them as against the sources; a source that does not record
    a detail (a LeRobot-edited copy) does not count against the others."""
    each = [_details(ds) for ds in sources]
    kept: dict[str, Any] = {}
    for key in dict.fromkeys(k for d in each for k in d):
        known = [(ds.root, d[key]) for ds, d in zip(sources, each, strict=True) if key in d]
        if all(v == known[0][1] for _, v in known):
            kept[key] = known[0][1]
        elif key in SETUP_KEYS:
            (a, va), (b, vb) = known[0], next(x for x in known if x[1] != known[0][1])
            raise HapticlogError(
                f"{a} was recorded with {key} {va!r} but {b} with {vb!r}: a dataset describes one set-up, "
                "so only datasets recorded alike can be merged (nothing was written)"
            )
        else:
            kept[key] = [d.get(key) for d in each]
    return {**kept, **how}


def merge(roots: list[Path], out: Path) -> int:
    """Every episode of `roots`, in order, into a new dataset `out`; the datasets must be of one kind."""
    if len(roots) < 2:
        raise HapticlogError("merge needs at least two datasets")
    sources = [HapticDataset.open(root) for root in roots]
    kinds = {ds.kind for ds in sources}
    if len(kinds) > 1:
        detail = ", ".join(f"{ds.root} is {a_dataset(ds.kind)}" for ds in sources)
        raise HapticlogError(f"only datasets of one kind can be merged: {detail}")
    picked = [(ds, i) for ds in sources for i in range(ds.num_episodes)]
    return _write(out, sources[0].kind, picked, _recording(sources, {"merged_from": [str(r) for r in roots]}))


def parse_episodes(spec: str, num_episodes: int, root: Path) -> list[int]:
    """`0,2,5-7` -> [0, 2, 5, 6, 7], each in range, none twice."""
    out: list[int] = []
    for part in (p.strip() for p in spec.split(",")):
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise HapticlogError(f"--episodes takes indices and ranges like 0,2,5-7, got {part!r}") from None
        if not 0 <= first <= last < num_episodes:
            raise HapticlogError(f"--episodes {part}: {root} has episodes 0..{num_episodes - 1}")
        out += range(first, last + 1)
    twice = [i for i, n in Counter(out).items() if n > 1]
    if twice:
        raise HapticlogError(f"--episodes names episode {twice[0]} twice")
    return out


def select(root: Path, out: Path, episodes: str | None, sponges: list[Sponge] | None) -> int:
    """The episodes of `root` named by index (`episodes`) and/or sponge into a new dataset `out`."""
    if episodes is None and sponges is None:
        raise HapticlogError("give --episodes or --sponges (or both) to say which episodes to keep")
    ds = HapticDataset.open(root)
    chosen = parse_episodes(episodes, ds.num_episodes, root) if episodes is not None else range(ds.num_episodes)
    if sponges is not None:
        wanted = {s.values for s in sponges}
        missing = [s for s in sponges if s.values not in {x.values for x in ds.sponges}]
        if missing:
            raise HapticlogError(f"{root} has no episode on sponge {missing[0].name or missing[0].values}")
        chosen = [i for i in chosen if ds.sponges[i].values in wanted]
    if not chosen:
        raise HapticlogError(f"no episode of {root} is both among --episodes and on --sponges")
    how = {"selected_from": str(root), "episodes": list(chosen)}
    return _write(out, ds.kind, [(ds, i) for i in chosen], _recording([ds], how))


def summary(root: Path) -> list[str]:
    """What `hapticlog dataset info` prints: kind, episodes, frames, sponges, size, labels."""
    from hapticlog.dataset.files import HAPTICLOG_META, SPONGES_META
    from hapticlog.dataset.labels import sponge_key

    ds = HapticDataset.open(root)
    lengths = ds.episode_lengths()
    recorded = ds.recorded_episode_lengths()
    transit = int(recorded.sum() - lengths.sum())
    size = sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
    counts = Counter(s.name or "custom" for s in ds.sponges)
    label = sponge_key(ds.info["features"])
    labels = f"{label} (in the data)" if label is not None else SPONGES_META
    missing = [name for name in (HAPTICLOG_META, SPONGES_META) if not (Path(root) / name).exists()]
    lines = [
        f"{root}: {a_dataset(ds.kind)}, robot {ds.info.get('robot_type')}",
        f"episodes: {ds.num_episodes}; frames: {int(lengths.sum())} ({int(lengths.min())}..{int(lengths.max())} per episode)"
        + (
            f", and {transit} transit frames recorded (lift, approach, retreat; {int(recorded.sum())} in all)"
            if transit
            else ""
        ),
        f"sponges: {len({s.values for s in ds.sponges})} distinct; "
        + ", ".join(f"{name} x{n}" for name, n in sorted(counts.items())),
        f"labels from: {labels}" + (f" ({', '.join(missing)} absent)" if missing else ""),
        f"size: {size / 1e6:.2f} MB",
    ]
    return lines

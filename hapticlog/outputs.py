"""Output folders a command fills with files of its own (a study's --out, a copy of its results):
refused, before any work, when they lie inside a dataset or already hold files the command does
not write. Single output files and new datasets are checked by
hapticlog.dataset.files.refuse_inside_dataset, which this builds on (docs/datasets.md)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from hapticlog.dataset.files import refuse_inside_dataset
from hapticlog.errors import HapticlogError


def check_run_folder(out: str | Path, own: Iterable[str], flag: str = "--out") -> None:
    """Refuse `out` if it (or any folder above it) is inside a dataset, if it is a file, or if it
    holds an entry whose name is not one of `own` (what the command itself writes there): an
    unrelated non-empty folder, whose files a rerun would mix with, or a dataset's own folder.
    A folder holding only `own` names is an earlier run of the same command: it continues there."""
    out = Path(out)
    own = set(own)
    refuse_inside_dataset(out, f"the output folder {flag}")  # out itself a dataset: its meta/ is foreign below
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            raise HapticlogError(f"{flag} {out}: {p} is a file, not a folder")
    if not out.is_dir():
        return
    foreign = sorted(p.name for p in out.iterdir() if p.name not in own)
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise HapticlogError(
            f"{flag} {out} already holds {shown}, which this command does not write (it writes "
            f"{', '.join(sorted(own))}); choose an empty or new folder (nothing was changed)"
        )

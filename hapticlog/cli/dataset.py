"""`hapticlog dataset info|merge|select`: a dataset's summary, merging datasets of one kind,
selecting episodes by index or sponge into a new dataset (hapticlog.dataset.edit)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, help="Summarise, merge and select hapticlog datasets.")

_OUT = typer.Option("--out", help="The new dataset's folder (must not exist or be empty).")


def _episodes(n: int) -> str:
    return f"{n} episode{'' if n == 1 else 's'}"


@app.command("info")
def info_cmd(root: Annotated[Path, typer.Argument(help="A hapticlog dataset folder.")]) -> None:
    """Print a summary: kind, episodes, frames, sponges, where the labels come from, size."""
    from hapticlog.dataset.edit import summary

    for line in summary(root):
        typer.echo(line)


@app.command("merge")
def merge_cmd(
    roots: Annotated[list[Path], typer.Argument(help="Two or more datasets of one kind, merged in this order.")],
    out: Annotated[Path, _OUT],
) -> None:
    """Merge datasets of one kind into a new dataset (labels and per-episode records kept)."""
    from hapticlog.dataset.edit import merge

    n = merge(roots, out)
    typer.echo(f"merged {_episodes(n)} from {len(roots)} datasets into {out}")


@app.command("select")
def select_cmd(
    root: Annotated[Path, typer.Argument(help="A hapticlog dataset folder.")],
    out: Annotated[Path, _OUT],
    episodes: Annotated[str | None, typer.Option("--episodes", help="Indices and ranges, e.g. 0,2,5-7.")] = None,
    sponges: Annotated[
        str | None, typer.Option("--sponges", help="Keep only episodes on these sponges, e.g. k1-f1,k2-f2.")
    ] = None,
) -> None:
    """Copy the episodes chosen by index and/or sponge into a new dataset."""
    from hapticlog.dataset.edit import select
    from hapticlog.sponges import parse_sponges

    n = select(root, out, episodes, parse_sponges(sponges) if sponges is not None else None)
    typer.echo(f"selected {_episodes(n)} of {root} into {out}")

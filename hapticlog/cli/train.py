"""`hapticlog train pretrain` (step 1) and `hapticlog train lfd` (step 2 / no-pretrain baseline).

torch and lerobot are imported inside the commands so `hapticlog --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from hapticlog.dataset.reader import HapticDataset

_OVERWRITE_HELP = "Replace the hapticlog checkpoint already at --out (other non-empty folders are never replaced)."

app = typer.Typer(
    help="Train the haptic_lfd policy: pre-train the haptic VAE, then the few-shot motion decoder.",
    no_args_is_help=True,
)


def _open(root: Path, kind: str) -> HapticDataset:
    from hapticlog.dataset.reader import HapticDataset

    if not root.exists():
        raise HapticlogError(f"dataset {root} does not exist")
    return HapticDataset.open(root, kind=kind)


@app.command("pretrain")
def pretrain_cmd(
    explore: Annotated[Path, typer.Option("--explore", help="Exploration dataset folder.")],
    out: Annotated[Path, typer.Option("--out", help="Checkpoint folder to write.")],
    max_episodes: Annotated[
        int | None, typer.Option("--max-episodes", min=1, help="Use only the first M explorations.")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Training seed, 0 to 2^64 - 1.")] = 0,
    epochs: Annotated[int | None, typer.Option("--epochs", min=1, help="Default: the paper's 200.")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help=_OVERWRITE_HELP)] = False,
) -> None:
    """Step 1: pre-train the haptic VAE encoder on unsupervised explorations."""
    from hapticlog.train.api import pretrain
    from hapticlog.train.checkpoints import check_output_folder

    if max_episodes is not None and max_episodes < 1:
        raise HapticlogError("--max-episodes must be at least 1")
    check_output_folder(out, overwrite)  # before reading any data
    ds = _open(explore, "exploration")
    forces = ds.exploration_forces(max_episodes=max_episodes)
    path = pretrain(forces, out, epochs=epochs, seed=seed, overwrite=overwrite)
    typer.echo(f"pre-trained haptic encoder on {len(forces)} explorations -> {path}")


@app.command("lfd")
def lfd_cmd(
    demos: Annotated[Path, typer.Option("--demos", help="Demonstration dataset folder.")],
    train_sponges: Annotated[
        str, typer.Option("--train-sponges", help="Comma-separated grid sponge names, e.g. k1-f1,k4-f3.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Checkpoint folder to write.")],
    encoder: Annotated[
        Path | None, typer.Option("--encoder", help="Pre-trained checkpoint (hapticlog train pretrain).")
    ] = None,
    no_pretrain: Annotated[
        bool, typer.Option("--no-pretrain", help="Baseline: train encoder and decoder on the demos only.")
    ] = False,
    epochs: Annotated[int | None, typer.Option("--epochs", min=1, help="Default: the paper's 10000.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Training seed, 0 to 2^64 - 1.")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help=_OVERWRITE_HELP)] = False,
) -> None:
    """Step 2: few-shot training of the motion decoder (frozen encoder), or the --no-pretrain baseline."""
    from hapticlog.sponges import parse_sponges
    from hapticlog.train.api import train_lfd
    from hapticlog.train.checkpoints import check_output_folder

    check_output_folder(out, overwrite)  # before reading any data
    if no_pretrain and encoder is not None:
        raise HapticlogError("give either --encoder or --no-pretrain, not both")
    if not no_pretrain and encoder is None:
        raise HapticlogError("--encoder is required (or --no-pretrain for the baseline)")
    sponges = parse_sponges(train_sponges)
    names = [s.name for s in sponges if s.name is not None]
    if len(names) < len(sponges):
        raise HapticlogError("--train-sponges takes grid sponge names (like k1-f1), not custom values")
    ds = _open(demos, "demo")
    indices = []
    for name in names:
        found = ds.episodes_of_sponge(name)
        if not found:
            raise HapticlogError(f"{demos} has no demonstration episode for sponge {name}")
        indices.extend(found)
    forces = ds.exploration_forces(indices=indices)
    motion = ds.wipe_motion(indices=indices)
    path = train_lfd(
        None if no_pretrain else encoder, forces, motion, out, epochs=epochs, seed=seed, overwrite=overwrite
    )
    kind = "no-pretrain baseline" if no_pretrain else "motion decoder"
    typer.echo(f"trained {kind} on {len(indices)} demonstrations ({', '.join(names)}) -> {path}")

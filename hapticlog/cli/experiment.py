"""`hapticlog experiment` (the paper's whole study) and `hapticlog demo` (a small version of it)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from hapticlog.errors import HapticlogError
from hapticlog.study.config import DEFAULT_WORKERS

if TYPE_CHECKING:
    from hapticlog.study.registered.cells import Cell


def _ints(text: str, what: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise HapticlogError(f"{what} must be comma-separated integers, got {text!r}") from None
    if not values or min(values) < 0:
        raise HapticlogError(f"{what} must be non-negative integers, got {text!r}")
    return values


def experiment(
    config: Annotated[
        str,
        typer.Option(
            "--config",
            help="primary (registration 2's cell: the paper's one-layer motion decoder), template "
            "(registration 1's primary), linear, equal_steps, a grid-... cell, grid (all 12), smoke (small), "
            "or previous (the one-simulator study).",
        ),
    ] = "primary",
    out: Annotated[Path | None, typer.Option("--out", help="Output folder (default runs/<config>).")] = None,
    replicates: Annotated[
        int | None, typer.Option("--replicates", min=1, help="Replicates to have (default: the configuration's).")
    ] = None,
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Processes (at most the CPU count).")
    ] = DEFAULT_WORKERS,
    docs: Annotated[
        Path | None, typer.Option("--docs", help="Also copy results.json, the tables and the PNGs here.")
    ] = None,
    plan: Annotated[bool, typer.Option("--plan", help="Print the plan and its estimated time; run nothing.")] = False,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            envvar="HAPTICLOG_RAY",
            help="Run each replicate as a task on this Ray cluster (an address, or auto); docs/scale.md.",
        ),
    ] = None,
    explore: Annotated[Path | None, typer.Option("--explore", help="previous: reuse this exploration dataset.")] = None,
    demos: Annotated[
        Path | None, typer.Option("--demos", help="previous: reuse this demonstration dataset (all 12 grid sponges).")
    ] = None,
    episodes: Annotated[
        int | None, typer.Option("--episodes", min=1, help="previous: exploration episodes (default 1000).")
    ] = None,
    m_values: Annotated[str | None, typer.Option("--m", help="previous: set sizes M (default 10,200,1000).")] = None,
    seeds: Annotated[str | None, typer.Option("--seeds", help="previous: training seeds (default 0,1,2,3,4).")] = None,
    splits: Annotated[str | None, typer.Option("--splits", help="previous: splits, or 'all'.")] = None,
    pretrain_epochs: Annotated[
        int | None, typer.Option("--pretrain-epochs", min=1, help="previous: default the paper's 200.")
    ] = None,
    lfd_epochs: Annotated[
        int | None, typer.Option("--lfd-epochs", min=1, help="previous: default the paper's 10000.")
    ] = None,
) -> None:
    """The pre-registered study (docs/preregistration2.md, amending docs/preregistration.md): pre-train
    in simulation, demonstrate and test on the lab bench, every model and control, R replicates,
    verdict by the written rule.
    Prints its plan and estimated time first; an interrupted run continues where it stopped."""
    from hapticlog.record.workers import check_workers

    check_workers(workers)
    if docs is not None:
        from hapticlog.dataset.files import refuse_inside_dataset

        if docs.exists() and not docs.is_dir():
            raise HapticlogError(f"--docs {docs} is a file, not a folder")
        refuse_inside_dataset(docs / "results.json", "the results --docs")  # docs itself may not be a dataset
    previous_flags = {
        "--explore": explore,
        "--demos": demos,
        "--episodes": episodes,
        "--m": m_values,
        "--seeds": seeds,
        "--splits": splits,
        "--pretrain-epochs": pretrain_epochs,
        "--lfd-epochs": lfd_epochs,
    }
    if config == "previous":
        if plan or ray:
            raise HapticlogError(
                f"{'--plan' if plan else '--ray'} is for the pre-registered configurations (primary, template, "
                "linear, equal_steps, the grid cells, smoke); previous runs without it: see hapticlog experiment --help"
            )
        if replicates is not None:
            raise HapticlogError("--replicates is for the pre-registered configurations; previous uses --seeds")
        _previous(
            out or Path("runs/experiment"),
            workers,
            docs,
            explore,
            demos,
            episodes,
            m_values,
            seeds,
            splits,
            pretrain_epochs,
            lfd_epochs,
        )
        return
    given = [k for k, v in previous_flags.items() if v is not None]
    if given:
        raise HapticlogError(f"{given[0]} belongs to --config previous (the one-simulator study), not to {config!r}")
    from hapticlog.study.registered.cells import GRID_CELLS, get_cell
    from hapticlog.study.registered.runner import run_cell

    names = list(GRID_CELLS) if config == "grid" else [config]
    cells = [get_cell(n) for n in names]
    if config == "grid" and out is not None:  # one folder per cell in it, each checked by run_cell
        from hapticlog.outputs import check_run_folder

        check_run_folder(out, [cell.name for cell in cells])

    def where_of(cell: Cell) -> Path:
        return (out or Path("runs")) / cell.name if config == "grid" or out is None else out

    if config == "grid":
        from hapticlog.study.registered.runner import _hms, estimate_left

        total = sum(estimate_left(c, where_of(c), workers, replicates) for c in cells)
        typer.echo(
            f"[experiment] the sensitivity grid: {len(cells)} cells, estimated {_hms(total)} here for what is "
            "left (replicates already in a cell's folder are kept)"
        )
    for cell in cells:
        where = where_of(cell)
        try:
            results = run_cell(
                cell, where, workers=workers, say=typer.echo, replicates=replicates, plan_only=plan, ray=ray or None
            )
        except KeyboardInterrupt:
            saved = len(list((where / "replicates").glob("r[0-9][0-9].json")))
            typer.echo(
                f"[experiment] interrupted: {saved} finished replicates are kept in {where}; run the same command "
                "to continue (replicates that were in progress start again)",
                err=True,
            )
            raise typer.Exit(130) from None
        if results is not None:
            _finish_cell(results, where / "results", docs if config != "grid" else None)


def _finish_cell(results: dict[str, Any], results_dir: Path, docs: Path | None) -> None:
    _show_and_copy(results_dir, "tables.md", docs)
    typer.echo(f"results in {results_dir}; this run took {results['timing_s']['this_run']:.0f} s")


def _show_and_copy(results_dir: Path, table: str, docs: Path | None) -> None:
    """Print the run's table; with `docs`, copy its JSON, Markdown and PNG files there."""
    import shutil

    typer.echo((results_dir / table).read_text())
    if docs is not None:
        docs.mkdir(parents=True, exist_ok=True)
        for path in results_dir.iterdir():
            if path.suffix in (".json", ".md", ".png"):
                shutil.copy2(path, docs / path.name)
        typer.echo(f"copied results to {docs}")


def _previous(
    out: Path,
    workers: int,
    docs: Path | None,
    explore: Path | None,
    demos: Path | None,
    episodes: int | None,
    m_values: str | None,
    seeds: str | None,
    splits: str | None,
    pretrain_epochs: int | None,
    lfd_epochs: int | None,
) -> None:
    """The earlier one-simulator study: 4 splits x (baseline, M=10/200/1000) x 5 seeds."""
    from hapticlog.study.config import SPLITS, ExperimentConfig
    from hapticlog.study.previous.pipeline import run_experiment

    cfg = ExperimentConfig(
        out=out,
        explore_episodes=episodes or 1000,
        m_values=_ints(m_values or "10,200,1000", "--m"),
        seeds=_ints(seeds or "0,1,2,3,4", "--seeds"),
        splits=tuple(SPLITS) if splits in (None, "all") else tuple(s.strip() for s in splits.split(",")),
        workers=workers,
        explore_root=explore,
        demo_root=demos,
        pretrain_epochs=pretrain_epochs,
        lfd_epochs=lfd_epochs,
    )
    results = run_experiment(cfg)
    _finish(results, out / "results", docs)


def demo(
    out: Annotated[Path, typer.Option("--out", help="Output folder (data is reused on a second run).")] = Path(
        "runs/demo"
    ),
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Simulation processes (at most the CPU count).")
    ] = DEFAULT_WORKERS,
) -> None:
    """The registered study's primary design, small (about two minutes): the README's main job.

    200 simulated explorations pre-train the encoder; on the lab bench, 12 demonstrations, one
    split (friction extrapolation), one replicate: the pre-trained model, the baseline, the oracle,
    the mean demonstration and the other controls, each played back, with their failures; a
    results table and a Rerun recording of the force profiles."""
    import numpy as np

    from hapticlog.record.workers import check_workers
    from hapticlog.study.registered.cells import CELLS
    from hapticlog.study.registered.report import demo_md
    from hapticlog.study.registered.runner import run_cell
    from hapticlog.viz.comparison import write_force_profiles

    check_workers(workers)  # before anything is made
    cell = CELLS["demo"]
    results = run_cell(cell, out, workers=workers, say=typer.echo)
    if results is None:  # run_cell returns None only for a plan
        raise HapticlogError("the demo ran nothing")
    table = demo_md(results)
    (out / "results" / "demo.md").write_text(table)
    typer.echo("")
    typer.echo(table)
    rrd = out / "results" / "demo.rrd"  # inside results/: a second run finds only what run_cell writes
    with np.load(out / "replicates" / "r00_profiles.npz") as npz:
        profiles = {k: npz[k] for k in npz.files if k.count("/") == 2}
    m_max = f"pretrained_{max(cell.m_values)}"
    colors = {"reference": (0, 0, 0), m_max: (31, 119, 180), "baseline": (214, 39, 40), "mean_demo": (44, 160, 44)}
    write_force_profiles(rrd, profiles, colors)
    typer.echo(
        f"tables and figures in {out / 'results'}; Rerun recording of the force profiles: {rrd} (open with: {Path(sys.executable).with_name('rerun')} {rrd})"
    )


def _finish(results: dict[str, Any], results_dir: Path, docs: Path | None) -> None:
    _show_and_copy(results_dir, "results.md", docs)
    typer.echo(f"results in {results_dir}; total {results['timing_s']['total']:.0f} s ({results['timing_s']})")

"""`hapticlog experiment --config NAME`: the plan and its estimated time, the replicates (in worker
processes, each a whole replicate), progress, then the pre-registered analysis and the report.

Replicates already on disk (out/replicates/rNN.json) are kept and not recomputed, so an
interrupted run, or one asked for more replicates later, continues where it stopped.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError
from hapticlog.study.config import split_sponges
from hapticlog.study.registered.cells import Cell
from hapticlog.study.registered.records import ReplicateRecord

_log = logging.getLogger(__name__)

# what travels to wherever a replicate runs: the cell, the replicate number, its step-1 explorations
ReplicateTask = tuple[Cell, int, dict[int, npt.NDArray[np.float32]]]

# Unit costs per process on a 2-core machine, two replicates side by side and nothing else running
# (seconds), from the stage times `run_replicate` reports (replicates/rNN.json "timing_s").
# "literal" (the primary cell) and the pool: a quiet 2-replicate run of the primary cell (2026-12-22,
# docs/results.md section 6 note 2: pool 299 s, lab data 70 s, step 1 64 s, step 2 241-253 s, playback
# 278-299 s); its lab frames count every playback as played, and refused playbacks cost nothing, so a
# cell that refuses more runs below its estimate. "template" and "linear": step 2 of equal_steps
# replicates 4-5 (483-535 s per template replicate) and of the linear cell (167-174 s), on an earlier
# machine. Machines differ (that run's lab frames cost half), so these only scale the estimate of a
# fresh run: a run with finished replicates estimates from their measured times (`estimate_seconds`).
SECONDS_PER_LAB_FRAME = 4.9e-4
SECONDS_PER_POOL_EPISODE = 0.12
SECONDS_PER_STEP2_MODEL_EPOCH = {"template": 1.25e-3, "linear": 0.43e-3, "literal": 0.62e-3}
SECONDS_PER_STEP1_SAMPLE_EPOCH = {"template": 1.5e-4, "linear": 0.6e-4, "literal": 2.2e-4}


# What a cell's --out holds: its configuration, finished replicates, report and sim pool (data/pool).
CELL_OUTPUTS = ("cell.json", "replicates", "results", "data")


def counts(cell: Cell) -> dict[str, int]:
    """What one replicate does."""
    tests = sum(len(split_sponges(s)[1]) for s in cell.splits)
    decoders = len(cell.m_values) + 3 + 2  # pretrained_M, frozen controls, two joint baselines
    playbacks = tests * (decoders + 1) + 12  # + mean_demo per case, + one demonstration per sponge
    return {
        "decoder_trainings": decoders * len(cell.splits),
        "playbacks": playbacks,
        "lab_explorations": 12 + cell.probe_explorations + playbacks,
        "demonstrations": 12,
        "test_cases": tests,
    }


def side_by_side(workers: int, todo: int) -> int:
    """How many replicates a local run of `todo` replicates with `workers` processes runs at once: what
    the estimate divides by, and what a finished replicate's measured time must match to be used."""
    return max(1, min(workers, todo))


def estimate_seconds(
    cell: Cell, replicates: int, workers: int, pool_missing: int, measured: list[float] | None = None
) -> dict[str, float]:
    """The time a run needs: per replicate, the mean of `measured` (finished replicates' own totals,
    on this machine) when there are any, else the unit costs above."""
    if measured:
        per = sum(measured) / len(measured)
    else:
        c = counts(cell)
        lab_frames = c["lab_explorations"] * 500 + (c["demonstrations"] + c["playbacks"]) * 2100
        step2 = c["decoder_trainings"] * cell.lfd_epochs * SECONDS_PER_STEP2_MODEL_EPOCH[cell.architecture]
        step1 = (
            sum(m * cell.pretrain_epochs_for(m) for m in cell.m_values)
            * SECONDS_PER_STEP1_SAMPLE_EPOCH[cell.architecture]
        )
        per = lab_frames * SECONDS_PER_LAB_FRAME + step2 + step1
    parallel = side_by_side(workers, replicates)
    pool = pool_missing * SECONDS_PER_POOL_EPISODE / max(1, workers)
    return {"pool": pool, "per_replicate": per, "total": pool + per * replicates / parallel}


def plan_text(
    cell: Cell, todo: list[int], done: int, workers: int, pool_missing: int, measured: list[float] | None = None
) -> str:
    step1 = f"{cell.pretrain_epochs} epochs" if cell.equal_steps is None else f"{cell.equal_steps} optimiser steps"
    c = counts(cell)
    est = estimate_seconds(cell, len(todo), workers, pool_missing, measured)
    n = len(measured or [])
    basis = (
        (f"{n} finished replicates' own times" if n > 1 else "1 finished replicate's own time")
        if n
        else "unit costs of a 2-core machine"
    )
    lines = [
        f"[experiment] configuration {cell.name!r}: sensor {cell.sensor}, contact variability "
        f"{'on' if cell.contact_variability else 'off'}, demonstrator variability "
        f"{'on' if cell.demonstrator_variability else 'off'}, architecture {cell.architecture} (hidden {cell.hidden_dim})",
        f"[experiment] {done + len(todo)} replicates ({done} already done, {len(todo)} to run"
        f"{f', {side_by_side(workers, len(todo))} at a time' if todo else ''}); "
        f"each: step 1 on M in {list(cell.m_values)} of a {cell.pool_size}-exploration sim pool "
        f"({step1}), "
        f"{c['decoder_trainings']} step-2 trainings x {cell.lfd_epochs} epochs, 12 lab demonstrations, "
        f"{cell.probe_explorations} probe explorations, {c['playbacks']} lab playbacks",
        f"[experiment] estimated time: {_hms(est['total'])} (pool {_hms(est['pool'])}, "
        f"{_hms(est['per_replicate'])} per replicate per worker, from {basis})",
    ]
    return "\n".join(lines)


def _hms(seconds: float) -> str:
    seconds = round(seconds)
    h, rem = divmod(seconds, 3600)
    return f"{h} h {rem // 60:02d} min" if h else f"{rem // 60} min {rem % 60:02d} s"


def _replicate_task(task: ReplicateTask) -> ReplicateRecord:
    """One replicate, in a worker process or a Ray task: a module-level function of a small item
    (the cell, the replicate number, its step-1 explorations); the driver saves what it returns."""
    import signal
    import threading

    from hapticlog.study.registered.replicate import run_replicate

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the pool; finished files stay
    cell, r, subsets = task
    return run_replicate(cell, r, subsets, keep_profiles=(r == 0), say=_log.info)


def on_disk(cell: Cell, out: Path, replicates: int | None) -> tuple[dict[int, ReplicateRecord], list[int], int]:
    """What `out` holds of the cell: its finished replicates (checked), the replicate numbers still to
    run, and how many sim-pool explorations are still to record."""
    from hapticlog.dataset.files import HAPTICLOG_META
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.study.registered.replicate import load_replicates

    n_rep = cell.replicates if replicates is None else replicates
    done = load_replicates(out, n_rep)
    pool_root = out / "data" / "pool"
    have = HapticDataset.open(pool_root, "exploration").num_episodes if (pool_root / HAPTICLOG_META).exists() else 0
    return done, [r for r in range(n_rep) if r not in done], max(0, cell.pool_size - have)


def estimate_left(cell: Cell, out: Path, workers: int, replicates: int | None) -> float:
    """Seconds the cell still needs in `out` (what plan_text prints)."""
    done, todo, pool_missing = on_disk(cell, out, replicates)
    return estimate_seconds(cell, len(todo), workers, pool_missing, measured_seconds(done, workers, len(todo)))["total"]


def run_cell(
    cell: Cell,
    out: Path,
    *,
    workers: int,
    say: Callable[[str], None] = _log.info,
    replicates: int | None = None,
    plan_only: bool = False,
    ray: str | None = None,
) -> dict[str, Any] | None:
    """Run (or finish) the cell's replicates, then analyse and report. Returns results.json's
    content; with plan_only, prints the plan and its estimated time and returns None, making nothing.
    With `ray` (a cluster address), each replicate is a Ray task (hapticlog.scale.ray_map); the
    driver records the pool, sends each replicate its explorations and saves what comes back, in
    replicate order, so the result is the one a local run gives."""
    from hapticlog.study.registered.replicate import draw_subsets, ensure_pool

    out = Path(out)
    _check_out(cell, out, ray)
    done, todo, pool_missing = on_disk(cell, out, replicates)
    say(
        plan_text(cell, todo, len(done), workers, pool_missing, measured_seconds(done, workers, len(todo)))
        + (f"\n[experiment] on the Ray cluster at {ray}" if ray else "")
    )
    if plan_only:
        return None
    out.mkdir(parents=True, exist_ok=True)
    _write_cell(cell, out)
    t0 = time.perf_counter()
    pool = ensure_pool(cell, out, workers, ray)
    say(f"[experiment] sim pool of {len(pool)} explorations ready ({time.perf_counter() - t0:.0f} s)")
    if todo:
        tasks = ((cell, r, draw_subsets(cell, r, pool)) for r in todo)
        if ray:
            from hapticlog.scale.ray_map import ordered_map

            _collect(ordered_map(_replicate_task, tasks, address=ray, block=1), out, done, todo, say, t0, None)
        elif workers <= 1 or len(todo) == 1:
            _collect(map(_replicate_task, tasks), out, done, todo, say, t0)
        else:
            ctx = multiprocessing.get_context("fork")
            parallel = side_by_side(workers, len(todo))
            with ctx.Pool(parallel, maxtasksperchild=1) as mp_pool:
                _collect(mp_pool.imap_unordered(_replicate_task, tasks), out, done, todo, say, t0, parallel)
    records = [done[r] for r in sorted(done)]
    return report_cell(cell, out, records, seconds=time.perf_counter() - t0)


def measured_seconds(done: dict[int, ReplicateRecord], workers: int, todo: int) -> list[float]:
    """The finished replicates' own durations (replicates/rNN.json, checked by load_replicates), for
    the estimate: only those measured with as many replicates side by side as this run will have (a
    replicate alone runs faster than two together); records without the count (before it was kept)
    count as measured two at a time, as those runs were."""
    parallel = side_by_side(workers, todo)
    return [rec["timing_s"]["total"] for rec in done.values() if rec["timing_s"].get("side_by_side", 2) == parallel]


def _collect(
    results: Iterable[ReplicateRecord],
    out: Path,
    done: dict[int, ReplicateRecord],
    todo: list[int],
    say: Callable[[str], None],
    t0: float,
    parallel: int | None = 1,
) -> None:
    """Save each replicate as it arrives (the driver writes every file) and report progress.
    `parallel`: how many run at once (None: unknown, a Ray cluster's share; then the throughput so far)."""
    from hapticlog.study.registered.replicate import save_replicate

    durations: list[float] = []
    for k, rec in enumerate(results, 1):
        if parallel is not None:  # how many ran at once, for a later run's estimate (measured_seconds)
            rec["timing_s"]["side_by_side"] = parallel
        done[rec["replicate"]] = save_replicate(out, rec)
        elapsed = time.perf_counter() - t0
        # the finished replicates' own mean duration over the parallel workers: the first replicates
        # of a pool all finish late together, so elapsed / k would overstate what is left
        durations.append(rec["timing_s"].get("total", elapsed))
        if parallel is None:
            eta = elapsed / k * (len(todo) - k)
        else:
            eta = sum(durations) / len(durations) * (len(todo) - k) / parallel
        fails = sum(c["failed"] for c in rec["cases"])
        say(
            f"[experiment] replicate {rec['replicate']} done ({k}/{len(todo)}; {fails} failed playbacks; "
            f"{rec['timing_s'].get('total', 0):.0f} s); elapsed {_hms(elapsed)}, about {_hms(eta)} to go"
        )


def _check_out(cell: Cell, out: Path, ray: str | None) -> None:
    """Everything about --out (and --ray) that can be refused before any work, --plan included:
    a file where the folder should be, a folder holding another configuration's replicates, a Ray
    address where no cluster answers, a folder inside a dataset or holding files a cell does not
    write (hapticlog.outputs). Reads only."""
    from hapticlog.outputs import check_run_folder

    check_run_folder(out, CELL_OUTPUTS)
    path = out / "cell.json"
    if path.is_file():
        try:
            theirs = json.loads(path.read_text())
        except json.JSONDecodeError:
            raise HapticlogError(f"{path} is damaged; restore it or choose another --out") from None
        if not isinstance(theirs, dict):
            raise HapticlogError(f"{path} is not a configuration; restore it or choose another --out")
        theirs.pop("replicates", None)
        # fields added to Cell after a folder was made (seed_base, registration) hold their defaults there
        theirs = {**Cell(name="").to_json(), **theirs}
        theirs.pop("replicates", None)
        if {k: v for k, v in cell.to_json().items() if k != "replicates"} != theirs:
            raise HapticlogError(
                f"{out} holds replicates of another configuration ({theirs.get('name')!r}); choose another --out"
            )
    if ray:
        from hapticlog.scale.ray_map import check_reachable

        check_reachable(ray)


def _write_cell(cell: Cell, out: Path) -> None:
    path = out / "cell.json"
    if not path.is_file():
        path.write_text(json.dumps({k: v for k, v in cell.to_json().items() if k != "replicates"}, indent=1) + "\n")


def report_cell(cell: Cell, out: Path, records: list[ReplicateRecord], seconds: float) -> dict[str, Any]:
    from hapticlog.study.registered import failure_rule, report
    from hapticlog.study.registered.statistics import analyse

    if not records:
        raise HapticlogError(f"{out} holds no finished replicate to analyse")
    results: dict[str, Any] = {"cell": cell.to_json(), **analyse(records, cell)}
    # registration 2's rule for every cell (its primary verdict; beside registration 1's for the others)
    results["rule2"] = failure_rule.analyse(records, cell)
    results["timing_s"] = {
        "this_run": round(seconds, 1),
        "per_replicate": [rec["timing_s"] for rec in records],
    }
    results["per_replicate_cases"] = [rec["cases"] for rec in records]
    results["probe_r2_per_replicate"] = [rec["probe_r2"] for rec in records]
    res_dir = out / "results"
    res_dir.mkdir(exist_ok=True)
    (res_dir / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    report.write_all(results, res_dir, out / "replicates")
    return results

"""Every headline figure beside its anchor, measured in one run, written as the table in
docs/benchmarks.md (between its generated-section markers; the prose around them stays).

    .venv/bin/python scripts/bench.py                 # every row (about 30 minutes; the estimate prints first)
    .venv/bin/python scripts/bench.py --quick         # the rows that take seconds, at smaller sizes
    .venv/bin/python scripts/bench.py --only rerun,train [--json figures.json] [--no-docs]

Rows: recording vs bare physics (1 and 2 workers), hapticlog's writer vs LeRobot's own save_episode,
Rerun column logging vs per-sample logging, step 1 + step 2 training, step 2 of the primary cell,
`hapticlog demo` and one replicate of the primary study cell. An anchor is measured in the same run
where there is one to measure (the first three); otherwise it is the target or the earlier figure the
docs promise, and the table says which. A run of some rows replaces those rows of the table and
keeps the others. Not a test: nothing here fails on a slow machine; the ratios show a regression.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

# The recording rows' anchor, (episodes, workers, seed) -> seconds; its docstring's first line goes
# into the table: the physics alone, issue 26's reference (scripts/bench_physics.py).
from bench_physics import bare_physics
from bench_record import record_seconds, write_comparison
from bench_table import Row, replace_section

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "benchmarks.md"
HL = str(Path(sys.executable).with_name("hapticlog"))  # the installed entry point, as a user runs it
SEED = 0
EPISODES_PER_S = 14.1  # one simulation process (docs/benchmarks.md, bench_sim.py): only for the estimate


@dataclasses.dataclass(frozen=True)
class Sizes:
    episodes: int = 500  # recorded and simulated bare, per round of a recording row
    rounds: int = 2  # of bare then recording, alternating; each side's best counts
    stock_episodes: int = 100  # written by both writers
    viz_repeats: int = 5  # of a 2400-frame episode, each side
    step2_epochs: int = 200  # measured, scaled to the cell's 10 000


QUICK = Sizes(episodes=100, stock_episodes=20, viz_repeats=3, step2_epochs=50)


@dataclasses.dataclass
class Run:
    sizes: Sizes
    tmp: Path
    recorded: Path | None = None  # a recording row's dataset, reused by the writer row
    raw: dict = dataclasses.field(default_factory=dict)  # every figure measured, for --json


@dataclasses.dataclass(frozen=True)
class Bench:
    estimate: Callable[[Sizes], float]  # seconds, printed before anything runs
    measure: Callable[[Run, str], Row]  # (the run, the row's command)
    sized: bool  # whether --quick changes its sizes (then its command says --quick)


def when(load_before: float) -> str:
    """The date and the 1-minute load average before and after the row, for the table."""
    load = f"{load_before:.1f}-{os.getloadavg()[0]:.1f}"
    return f"{datetime.date.today().isoformat()}, load {load} on {os.cpu_count()} CPUs"


def described(f: Callable) -> str:
    """A function's name and its docstring's first clause, for the table."""
    doc = (f.__doc__ or "").strip().split("\n")[0].split(";")[0].rstrip(".")
    return f"`{f.__module__}.{f.__name__}`" + (f" ({doc[:1].lower()}{doc[1:]})" if doc else "")


def measure_record(workers: int) -> Callable[[Run, str], Row]:
    def measure(run: Run, command: str) -> Row:
        n = run.sizes.episodes
        bare_physics(4, workers, SEED)  # warm-up: imports and one pool start, so neither side pays them
        # alternating rounds, best of each side: on a shared machine one pass of each, one after the
        # other, gave ratios from 0.83 to 1.57 for the same code as the neighbours' load came and went
        bare, rec = [], []
        for i in range(run.sizes.rounds):
            bare.append(bare_physics(n, workers, SEED))
            run.recorded = run.tmp / f"record-{workers}w-{i}"
            rec.append(record_seconds(run.recorded, n, workers, SEED))
        t_bare, t_rec = min(bare), min(rec)
        run.raw[f"record-{workers}w"] = {"episodes": n, "workers": workers, "bare_s": bare, "record_s": rec}
        return Row(
            id=f"record-{workers}w",
            what=f"`hapticlog record explore` (`record_exploration`), {n} episodes, "
            + ("1 worker" if workers == 1 else f"{workers} workers")
            + f", best of {run.sizes.rounds} alternating rounds",
            figure=n / t_rec,
            anchor=n / t_bare,
            unit="episodes/s",
            anchor_is=f"measured in the same run: bare physics, {described(bare_physics)}; issue 26 asks "
            f">= {0.9 if workers == 1 else 0.85}",
            command=command,
        )

    return measure


def measure_writer(run: Run, command: str) -> Row:
    k = run.sizes.stock_episodes
    if run.recorded is None:  # run alone: record the episodes to write first (not timed)
        run.recorded = run.tmp / "writer-input"
        record_seconds(run.recorded, k, 2, SEED)
    ours, stock = write_comparison(run.recorded, run.tmp / "writer", k)
    run.raw["writer"] = {"episodes": k, "hapticlog_s": ours, "lerobot_stock_s": stock}
    return Row(
        id="writer",
        what=f"write path alone, {k} recorded episodes: hapticlog's batched writer",
        figure=1000 * ours / k,
        anchor=1000 * stock / k,
        unit="ms/episode",
        anchor_is="measured in the same run: LeRobot's own `add_frame` x 400 + `save_episode`, same episodes",
        command=command,
    )


def measure_rerun(run: Run, command: str) -> Row:
    import bench_viz

    m = bench_viz.measure(2400, run.sizes.viz_repeats)
    run.raw["rerun"] = m
    return Row(
        id="rerun",
        what=f"`viz.log_episode` (`rr.send_columns`), a 2400-frame episode, median of {run.sizes.viz_repeats}",
        figure=1000 * m["columns_median_s"],
        anchor=1000 * m["loop_median_s"],
        unit="ms",
        anchor_is="measured in the same run: the same data logged by a per-sample `rr.log` loop",
        command=command,
    )


def measure_train(run: Run, command: str) -> Row:
    import bench_train

    imports = bench_train.import_seconds()
    m = bench_train.measure_steps(str(run.tmp / "train"))
    m.pop("encoder")
    run.raw["train"] = {"import_s": imports, **m}
    w1, w2 = m["step1_wall_s"], m["step2_wall_s"]
    return Row(
        id="train",
        what=f"step 1 ({w1:.1f} s: 1000 explorations x 200 epochs) + step 2 ({w2:.1f} s: 8 demonstrations x "
        "10000 epochs), wall, imports not counted",
        figure=w1 + w2,
        anchor=60.0,
        unit="s",
        anchor_is="target: 'step 1 + step 2 under 60 s', the training target docs/benchmarks.md's Training section quotes",
        command=command,
    )


def measure_step2(run: Run, command: str) -> Row:
    import bench_step2

    m = bench_step2.measure(run.sizes.step2_epochs)
    run.raw["step2-cell"] = m
    per = m["cpu_s"]
    return Row(
        id="step2-cell",
        what=f"step 2 of the primary cell: {per:.0f} CPU-s a replicate (40 decoders, {m['epochs_measured']} "
        f"epochs scaled to 10000, one process), x {bench_step2.REPLICATES} replicates / {bench_step2.CORES} cores",
        figure=m["cell_minutes"],
        anchor=float(bench_step2.TARGET_MIN),
        unit="min",
        anchor_is=f"target: issue 13's {bench_step2.TARGET_MIN} minutes for the whole cell, of which step 2 is only "
        "a part",
        command=command,
    )


def hapticlog_seconds(args: list[str], log: Path) -> float:
    """Wall seconds of one `hapticlog` command in a fresh process, its output to `log`."""
    t0 = time.perf_counter()
    with log.open("w") as f:
        done = subprocess.run([HL, *args], stdout=f, stderr=subprocess.STDOUT, check=False)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-30:])
        raise RuntimeError(f"hapticlog {' '.join(args)} exited with {done.returncode}:\n{tail}")
    return seconds


def measure_demo(run: Run, command: str) -> Row:
    seconds = hapticlog_seconds(["demo", "--out", str(run.tmp / "demo")], run.tmp / "demo.log")
    run.raw["demo"] = {"wall_s": seconds}
    return Row(
        id="demo",
        what="`hapticlog demo` from an empty folder, wall, start-up and imports included",
        figure=seconds,
        anchor=120.0,
        unit="s",
        anchor_is="target: issue 23 item 4's 'the main job tells the truth in two minutes' (the 61 s measured "
        "earlier was the smaller demo before it ran the primary design)",
        command=command,
    )


def measure_replicate(run: Run, command: str) -> Row:
    out = run.tmp / "primary"
    args = ["experiment", "--config", "primary", "--replicates", "1", "--workers", "1", "--out", str(out)]
    wall = hapticlog_seconds(args, run.tmp / "primary.log")
    timing = json.loads((out / "replicates" / "r00.json").read_text())["timing_s"]
    run.raw["replicate"] = {"command_wall_s": wall, "replicate_timing_s": timing}
    return Row(
        id="replicate",
        what=f"one replicate of the primary study cell alone (`hapticlog experiment --config primary --replicates 1 "
        f"--workers 1`; the replicate's own time; the whole command {wall:.0f} s with the 5000-exploration pool)",
        figure=timing["total"],
        anchor=270.0,
        unit="s",
        anchor_is="target: issue 13's 45 minutes for the cell's 20 replicates, two side by side, is 270 s a "
        "replicate (docs/results_template.md); a quiet run measured 664-675 s two side by side (docs/results.md, "
        "section 6 note 2)",
        command=command,
    )


def study_estimate(cell_name: str, workers: int) -> float:
    """The study's own estimate for a fresh run of one replicate (what `--plan` prints)."""
    from hapticlog.study.registered.cells import CELLS, PRIMARY
    from hapticlog.study.registered.runner import estimate_seconds

    cell = PRIMARY if cell_name == "primary" else CELLS[cell_name]
    return estimate_seconds(cell, 1, workers, cell.pool_size)["total"]


# In the order they run: the recordings fork worker pools before torch is imported; the writer
# reuses the last recording; the two subprocess rows last.
BENCHES: dict[str, Bench] = {
    "record-1w": Bench(lambda s: 2 * s.rounds * s.episodes / EPISODES_PER_S, measure_record(1), True),
    "record-2w": Bench(lambda s: 2 * s.rounds * s.episodes / (2 * EPISODES_PER_S), measure_record(2), True),
    "writer": Bench(lambda s: 0.33 * s.stock_episodes, measure_writer, True),  # the stock side: 325 ms/episode
    "rerun": Bench(lambda s: 1.8 * (s.viz_repeats + 1), measure_rerun, True),
    "train": Bench(lambda s: 35.0, measure_train, False),  # ~15 s of imports + 18 s (docs/benchmarks.md)
    "step2-cell": Bench(lambda s: 10 + 317 * s.step2_epochs / 10000, measure_step2, True),  # 317 CPU-s at 10 000
    "demo": Bench(lambda s: 15 + study_estimate("demo", 2), measure_demo, False),
    "replicate": Bench(lambda s: study_estimate("primary", 1), measure_replicate, False),
}
QUICK_ROWS = ("record-1w", "record-2w", "writer", "rerun", "train", "step2-cell")


def command(row: str, quick: bool) -> str:
    sized = quick and BENCHES[row].sized
    return f".venv/bin/python scripts/bench.py --only {row}{' --quick' if sized else ''}"


def minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick", action="store_true", help=f"smaller sizes; without --only, the rows {', '.join(QUICK_ROWS)}"
    )
    ap.add_argument("--only", help=f"comma-separated rows to run, of: {', '.join(BENCHES)}")
    ap.add_argument("--json", type=Path, help="also write the rows and every raw figure here")
    ap.add_argument("--docs", type=Path, default=DOCS, help="the Markdown file whose generated table to update")
    ap.add_argument("--no-docs", action="store_true", help="print the rows, do not touch the Markdown file")
    ap.add_argument("--estimate", action="store_true", help="print the estimated time and run nothing")
    args = ap.parse_args()
    if args.only is not None:  # `--only ''` names no row: refused, not read as "every row"
        rows = [r.strip() for r in args.only.split(",") if r.strip()]
        unknown = [r for r in rows if r not in BENCHES]
        if unknown or not rows:
            named = f"unknown rows: {', '.join(unknown)}" if unknown else "--only names no row"
            ap.error(f"{named}; the rows are {', '.join(BENCHES)}")
        rows = [r for r in BENCHES if r in rows]
    else:
        rows = list(QUICK_ROWS if args.quick else BENCHES)
    sizes = QUICK if args.quick else Sizes()
    # refuse what would fail after minutes of measuring: a docs file without its markers, a JSON path
    # whose folder does not exist
    if not args.no_docs:
        try:
            replace_section(args.docs.read_text(), [], list(BENCHES))
        except (OSError, ValueError) as err:
            ap.error(f"--docs {args.docs}: {err} (or pass --no-docs)")
    if args.json is not None and not args.json.parent.is_dir():
        ap.error(f"--json {args.json}: the folder {args.json.parent} does not exist")
    # a stopped run (SIGTERM) unwinds like Ctrl-C, so the temporary folder below is removed
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    estimates = {r: BENCHES[r].estimate(sizes) for r in rows}
    print(f"[bench] {len(rows)} rows, estimated {minutes(sum(estimates.values()))} on an idle 2-core machine:")
    for r in rows:
        print(f"[bench]   {r}: ~{minutes(estimates[r])}")
    sys.stdout.flush()
    if args.estimate:
        return

    done: list[Row] = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="hapticlog-bench-") as tmp:
        run = Run(sizes=sizes, tmp=Path(tmp))
        for r in rows:
            t0, load = time.perf_counter(), os.getloadavg()[0]
            try:
                row = BENCHES[r].measure(run, command(r, args.quick))
                row = dataclasses.replace(row, when=when(load))
            except Exception:  # report it and go on: the other rows still measure; its old line stays
                traceback.print_exc()
                failed.append(r)
                continue
            done.append(row)
            print(
                f"[bench] {r}: {row.figure:.4g} {row.unit} against {row.anchor:.4g} {row.unit}, ratio "
                f"{row.ratio:.3g} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "sizes": dataclasses.asdict(sizes),
                    "rows": [{**dataclasses.asdict(r), "ratio": r.ratio} for r in done],
                    "failed": failed,
                    "raw": run.raw,
                },
                indent=2,
                default=str,
            )
            + "\n"
        )
    if done and not args.no_docs:
        args.docs.write_text(replace_section(args.docs.read_text(), done, list(BENCHES)))
        print(f"[bench] {len(done)} rows written into {args.docs}")
    if failed:
        sys.exit(f"[bench] failed rows (their old lines kept): {', '.join(failed)}")


if __name__ == "__main__":
    main()

"""Benchmark (not a test): `log_episode` (whole columns via `send_columns`) against a per-sample
`rr.log` loop logging the same data, in one process, both into .rrd files in a temp directory.

    .venv/bin/python scripts/bench_viz.py [--frames 2400] [--repeats 5]

The loop logs exactly the time-varying data log_episode sends as columns (6 wrench channels, the
phase, the normal force, the measured and commanded positions, one row per frame on `frame_index`
and `timestamp`, set per frame as lerobot-dataset-viz sets them). The columns side also logs
log_episode's static entities (styles, paths, table, sponge, phase markers) and the loop side does
not, so the ratio errs in the loop's favour. Both are timed to the end of `finish()` (flush + close), i.e. until the data is on disk.
A warm-up run of each comes first (the first rerun call imports pandas, about a second).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr

from hapticlog.episode import EXPLORATION_FRAMES, FPS, PHASES, PRESS_FRAMES, WRENCH_NAMES, Episode
from hapticlog.sponges import GRID
from hapticlog.viz.episode_log import is_demonstration, log_episode
from hapticlog.viz.stream import FRAME_INDEX_TIMELINE, TIMESTAMP_TIMELINE, finish, make_recording


def synthetic_episode(n: int, seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    phase = np.full(n, PHASES.index("wipe"))
    phase[:PRESS_FRAMES] = PHASES.index("press")
    phase[PRESS_FRAMES:EXPLORATION_FRAMES] = PHASES.index("lateral")
    t = np.arange(n) / FPS
    state = np.stack([0.55 + 0.1 * np.sin(t), 0.1 * np.sin(2 * t), np.full(n, 0.2)], axis=1)
    return Episode(rng.normal(size=(n, 6)), state, state + 0.001, phase[:n])


def log_episode_per_sample(rec: rr.RecordingStream, ep: Episode, prefix: str) -> None:
    """The same time-varying data as log_episode, one `rec.log` per entity per frame."""
    fz = WRENCH_NAMES.index("fz")
    demo = is_demonstration(ep)
    for i in range(len(ep)):
        rec.set_time(FRAME_INDEX_TIMELINE, sequence=i)
        rec.set_time(TIMESTAMP_TIMELINE, timestamp=float(np.float32(i / FPS)))
        for c, ch in enumerate(WRENCH_NAMES):
            rec.log(f"{prefix}/wrench/{ch}", rr.Scalars(float(ep.force[i, c])))
        rec.log(f"{prefix}/phase", rr.Scalars(float(ep.phase[i])))
        rec.log(f"{prefix}/ee", rr.Points3D([ep.state[i]]))
        rec.log(f"{prefix}/commanded", rr.Points3D([ep.action[i]]))
        if demo:
            rec.log(f"{prefix}/normal_force", rr.Scalars(float(ep.force[i, fz])))
    rec.reset_time()


def time_columns(ep: Episode, path: Path) -> float:
    rec = make_recording("hapticlog_bench", path)
    t0 = time.perf_counter()
    log_episode(rec, ep, GRID["k2-f2"])
    finish(rec)
    return time.perf_counter() - t0


def time_loop(ep: Episode, path: Path) -> float:
    rec = make_recording("hapticlog_bench", path)
    t0 = time.perf_counter()
    log_episode_per_sample(rec, ep, "episode")
    finish(rec)
    return time.perf_counter() - t0


def measure(frames: int = 2400, repeats: int = 5) -> dict:
    """Both sides on one synthetic episode, after a warm-up of each: seconds of every run and the
    .rrd sizes in bytes."""
    ep = synthetic_episode(frames)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        time_columns(ep.slice(0, 10), tmp / "warm_cols.rrd")
        time_loop(ep.slice(0, 10), tmp / "warm_loop.rrd")
        cols = [time_columns(ep, tmp / f"cols{i}.rrd") for i in range(repeats)]
        loop = [time_loop(ep, tmp / f"loop{i}.rrd") for i in range(repeats)]
        return {
            "columns_s": cols,
            "loop_s": loop,
            "columns_median_s": statistics.median(cols),
            "loop_median_s": statistics.median(loop),
            "rrd_bytes_columns": (tmp / "cols0.rrd").stat().st_size,
            "rrd_bytes_loop": (tmp / "loop0.rrd").stat().st_size,
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2400)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    m = measure(args.frames, args.repeats)
    cols, loop, size_cols, size_loop = m["columns_s"], m["loop_s"], m["rrd_bytes_columns"], m["rrd_bytes_loop"]
    c, lp = m["columns_median_s"], m["loop_median_s"]
    print(f"episode: {args.frames} frames, median of {args.repeats} runs each (after warm-up)")
    print(f"send_columns (log_episode): {c * 1e3:9.2f} ms   (min {min(cols) * 1e3:.2f})  rrd {size_cols / 1e3:.0f} kB")
    print(
        f"per-sample rr.log loop:         {lp * 1e3:9.2f} ms   (min {min(loop) * 1e3:.2f})  rrd {size_loop / 1e3:.0f} kB"
    )
    print(f"ratio loop / columns:           {lp / c:9.1f} x")


if __name__ == "__main__":
    main()

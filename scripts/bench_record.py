"""Benchmark: recording exploration episodes, against bare simulation and LeRobot's stock writer.

    .venv/bin/python scripts/bench_record.py [--episodes 1000] [--workers 2] [--stock-episodes 100]

All measured in one run, side by side (the machines are shared and noisy, so ratios matter):
1. bare simulation: the same episodes simulated by the same worker pool, nothing written;
2. `record_exploration`: simulate + write the LeRobot dataset (hapticlog's batched writer);
3. write path alone, on the first `--stock-episodes` recorded episodes: hapticlog's writer versus
   LeRobot's stock `add_frame` x 400 + `save_episode` per episode.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import hapticlog  # noqa: F401  (quiets torchcodec's FFmpeg traceback)
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import FEATURES, PHASES
from hapticlog.record.recorder import record_exploration
from hapticlog.record.workers import explore_episodes


def bare_simulation(n: int, workers: int, seed: int) -> float:
    """The same episodes simulated by the same worker pool, nothing written; returns seconds."""
    t0 = time.perf_counter()
    count = sum(1 for _ in explore_episodes(seed, range(n), workers))
    assert count == n
    return time.perf_counter() - t0


def write_ours(root: Path, episodes, sponges) -> float:
    t0 = time.perf_counter()
    with HapticDatasetWriter.create(root, "exploration", commit_every=50) as w:
        for ep, sp in zip(episodes, sponges, strict=True):
            w.add_episode(ep, sp)
    return time.perf_counter() - t0


def write_stock(root: Path, episodes) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    t0 = time.perf_counter()
    ds = LeRobotDataset.create("bench/stock", fps=100, features=FEATURES, root=root, use_videos=False)
    for ep in episodes:
        for t in range(len(ep)):
            ds.add_frame(
                {
                    "observation.force": ep.force[t],
                    "observation.state": ep.state[t],
                    "action": ep.action[t],
                    "task": PHASES[ep.phase[t]],
                }
            )
        ds.save_episode()
    ds.finalize()
    return time.perf_counter() - t0


def record_seconds(root: Path, n: int, workers: int, seed: int) -> float:
    """`record_exploration` of `n` episodes into `root`, timed; the dataset is checked complete."""
    t0 = time.perf_counter()
    summary = record_exploration(root, n, seed, workers=workers)
    seconds = time.perf_counter() - t0
    assert summary.total == n
    return seconds


def write_comparison(recorded: Path, tmp: Path, k: int) -> tuple[float, float]:
    """The write path alone on the first `k` episodes of the dataset at `recorded`: seconds of
    hapticlog's writer and of LeRobot's stock add_frame + save_episode, written under `tmp`."""
    import datasets

    datasets.disable_progress_bars()  # the stock path's per-episode map() bars would flood the output
    ds = HapticDataset.open(recorded)
    eps = [ds.episode(i) for i in range(k)]
    return write_ours(tmp / "ours", eps, ds.sponges[:k]), write_stock(tmp / "stock", eps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--stock-episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    # warm-up: imports and one pool start, so neither side pays them
    bare_simulation(4, args.workers, args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t_bare = bare_simulation(args.episodes, args.workers, args.seed)
        t_rec = record_seconds(tmp / "rec", args.episodes, args.workers, args.seed)
        k = min(args.stock_episodes, args.episodes)
        t_ours, t_stock = write_comparison(tmp / "rec", tmp, k)
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        assert LeRobotDataset("bench/rec", root=tmp / "rec").num_episodes == args.episodes
    n = args.episodes
    figures = {
        "episodes": n,
        "workers": args.workers,
        "record_wall_s": round(t_rec, 2),
        "record_episodes_per_s": round(n / t_rec, 1),
        "bare_sim_wall_s": round(t_bare, 2),
        "record_over_bare_sim": round(t_rec / t_bare, 3),
        "write_episodes": k,
        "write_ms_per_episode_hapticlog": round(1000 * t_ours / k, 2),
        "write_ms_per_episode_lerobot_stock": round(1000 * t_stock / k, 1),
        "stock_over_hapticlog_write": round(t_stock / t_ours, 1),
    }
    print(f"record {n} episodes, {args.workers} workers: {t_rec:.1f} s ({n / t_rec:.1f} episodes/s)")
    print(f"bare simulation of the same episodes:  {t_bare:.1f} s  -> recording / bare = {t_rec / t_bare:.2f}x")
    print(
        f"write path on {k} episodes: hapticlog {1000 * t_ours / k:.1f} ms/episode, LeRobot stock "
        f"{1000 * t_stock / k:.0f} ms/episode -> stock is {t_stock / t_ours:.0f}x slower"
    )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""Benchmark and cost model: recording on a Ray cluster (`record explore --ray`), docs/scale.md.

    .venv/bin/python scripts/bench_scale.py [--episodes 600] [--json docs/bench/scale.json] [--plot docs/scale.png]
    .venv/bin/python scripts/bench_scale.py --model-only docs/bench/scale.json --grid-cells 14 --cell-seconds 900

Measures, in one run on a real local cluster of two 1-CPU nodes (Ray's cluster_utils):
1. side by side, interleaved (local, Ray, local, Ray; the machine is shared and noisy, so the
   ratio is what counts): `record_exploration` with the local pool of 2 workers against the same
   call with `ray=` on the 2-node cluster, the same 2 CPUs, each a whole run as the CLI makes it
   (start-up included);
2. Ray's per-task overhead (a no-op function, one item per task), and simulation throughput with
   blocks of 1, 4, 8 and 32 episodes per task;
3. memory per worker (unique and resident set sizes of pool and Ray worker processes);
4. the driver's cost per episode (the writer alone) and bytes per episode (object store, disk);
5. throughput with 1 node (the second removed), against 2.

Then the cost model (docs/scale.md) projects 1e5 and 1e6 explorations and the study's grid
(`--grid-cells` cells of `--cell-seconds` CPU-seconds each, split into `--tasks-per-cell` tasks:
the study's own figures, filled in by whoever runs it) onto N nodes, and plots it (`--plot`).
`--model-only FILE` redoes only the model and plot from a saved `--json`.
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import tempfile
import threading
import time
from pathlib import Path

import hapticlog  # noqa: F401  (quiets torchcodec's FFmpeg traceback)
from hapticlog.dataset.reader import HapticDataset
from hapticlog.record.recorder import record_exploration
from hapticlog.record.workers import explore_episodes
from hapticlog.scale.ray_map import local_cluster, ordered_map, ray_session


def _noop(x: int) -> int:
    return x


class MemorySampler:
    """Largest unique (USS) and resident (RSS) set sizes, in MiB, of this process's pool workers
    (forked children) and of Ray workers (processes titled ray::), sampled while it runs."""

    def __init__(self) -> None:
        self.peak: dict[str, dict[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import psutil

        me = psutil.Process()
        while not self._stop.wait(0.5):
            for proc in me.children(recursive=True):
                try:
                    title = proc.cmdline()
                    if not title:
                        continue
                    if title[0].startswith("ray::"):
                        kind = "ray_worker"
                    elif proc.ppid() == me.pid and title == me.cmdline():
                        kind = "pool_worker"
                    else:
                        continue
                    mem = proc.memory_full_info()
                except psutil.Error:
                    continue
                peak = self.peak.setdefault(kind, {"uss_mib": 0.0, "rss_mib": 0.0})
                peak["uss_mib"] = max(peak["uss_mib"], round(mem.uss / 2**20, 1))
                peak["rss_mib"] = max(peak["rss_mib"], round(mem.rss / 2**20, 1))

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def timed_record(root: Path, episodes: int, seed: int, **kwargs) -> float:
    t0 = time.perf_counter()
    summary = record_exploration(root, episodes, seed, **kwargs)
    assert summary.total == episodes and not summary.interrupted
    return time.perf_counter() - t0


def sim_rate(address: str, n: int, block: int, seed: int) -> float:
    """Episodes per second simulated on the cluster, nothing written (workers already warm)."""
    t0 = time.perf_counter()
    count = sum(1 for _ in explore_episodes(seed, range(n), 1, ray=address, block=block))
    assert count == n
    return n / (time.perf_counter() - t0)


def measure(args) -> dict:
    fig: dict = {"episodes": args.episodes, "cpus": 2}
    with local_cluster(nodes=2, cpus=1) as cluster, tempfile.TemporaryDirectory() as tmp:
        import ray  # after local_cluster, which sets Ray's loopback switch before ray loads

        tmp = Path(tmp)
        address = cluster.address
        # warm-up: imports and the page cache, for both sides
        timed_record(tmp / "warm-local", 8, args.seed, workers=2)
        # a fresh Ray job of 8 episodes: connect, workers start and import, robots, dataset created
        fig["ray_8_episode_run_s"] = round(timed_record(tmp / "warm-ray", 8, args.seed, ray=address), 2)
        # 1. side by side, whole runs as the CLI makes them
        local_s, ray_s = [], []
        with MemorySampler() as memory:
            for rep in range(args.reps):
                local_s.append(timed_record(tmp / f"local{rep}", args.episodes, args.seed, workers=2))
                ray_s.append(timed_record(tmp / f"ray{rep}", args.episodes, args.seed, ray=address))
                print(f"rep {rep}: local pool {local_s[-1]:.1f} s, Ray {ray_s[-1]:.1f} s", flush=True)
        n = args.episodes
        fig["local_pool_episodes_per_s"] = [round(n / t, 1) for t in local_s]
        fig["ray_2_nodes_episodes_per_s"] = [round(n / t, 1) for t in ray_s]
        fig["ray_over_local"] = [round(a / b, 3) for a, b in zip(local_s, ray_s, strict=True)]
        fig["ray_over_local_best"] = round(min(local_s) / min(ray_s), 3)
        fig["memory"] = memory.peak
        ds = HapticDataset.open(tmp / "ray0")
        episode = ds.episode(0)
        fig["object_bytes_per_episode"] = len(pickle.dumps((0, episode), protocol=5))
        disk = sum(f.stat().st_size for f in (tmp / "ray0").rglob("*") if f.is_file())
        fig["disk_bytes_per_episode"] = round(disk / n)
        # 4. the driver's share: the writer alone, on the recorded episodes
        from bench_record import write_ours

        k = min(n, 200)
        fig["driver_write_ms_per_episode"] = round(
            1000 * write_ours(tmp / "write", [ds.episode(i) for i in range(k)], ds.sponges[:k]) / k, 2
        )

        with ray_session(address):  # one job from here on: its workers stay warm between calls
            list(ordered_map(_noop, range(64), address=address, block=1))  # start the workers
            t0 = time.perf_counter()
            list(ordered_map(_noop, range(args.overhead_tasks), address=address, block=1))
            fig["per_task_overhead_ms"] = round(1000 * (time.perf_counter() - t0) / args.overhead_tasks, 2)
            sim_rate(address, 16, 8, args.seed)  # the workers' robots
            # interleaved rounds, best of each: the shared machine's noise is larger than the effect
            rates: dict[str, list[float]] = {str(b): [] for b in (1, 4, 8, 32)}
            for _ in range(args.reps):
                for b in rates:
                    rates[b].append(round(sim_rate(address, args.sweep_episodes, int(b), args.seed), 1))
            fig["sim_episodes_per_s_by_block_rounds"] = rates
            fig["sim_episodes_per_s_by_block"] = {b: max(r) for b, r in rates.items()}
            print(f"per-task overhead {fig['per_task_overhead_ms']} ms; by block {fig['sim_episodes_per_s_by_block']}")
            # 5. one node: remove the second, the driver stays on the head
            cluster.remove_node(next(iter(cluster.worker_nodes)))
            deadline = time.monotonic() + 60
            while ray.cluster_resources().get("CPU", 0) > 1 and time.monotonic() < deadline:
                time.sleep(0.5)
            sim_rate(address, 8, 8, args.seed)
            one_node = max(sim_rate(address, args.sweep_episodes, 8, args.seed) for _ in range(args.reps))
            fig["sim_episodes_per_s_1_node"] = round(one_node, 1)
            fig["sim_episodes_per_s_2_nodes"] = fig["sim_episodes_per_s_by_block"]["8"]
    return fig


def model(fig: dict, args) -> dict:
    """Hours on N nodes of `args.cpus_per_node` CPUs, from the measured figures (docs/scale.md)."""
    from hapticlog.scale.ray_map import DEFAULT_BLOCK

    cpu_s_per_episode = 1.0 / fig["sim_episodes_per_s_1_node"]  # one CPU, block 8, overhead included
    driver_s_per_episode = fig["driver_write_ms_per_episode"] / 1000
    driver_cap = 1.0 / driver_s_per_episode  # episodes/s one driver can commit
    start_s = args.start_seconds
    nodes = [2**i for i in range(11)]

    def explore_hours(m: float, n: int) -> float:
        rate = min(n * args.cpus_per_node / cpu_s_per_episode, driver_cap)
        return (start_s + m / rate) / 3600

    tasks = args.grid_cells * args.tasks_per_cell
    task_s = args.cell_seconds / args.tasks_per_cell

    def grid_hours(n: int) -> float:
        return (start_s + math.ceil(tasks / (n * args.cpus_per_node)) * task_s) / 3600

    knee = cpu_s_per_episode * driver_cap / args.cpus_per_node  # nodes at which the driver saturates
    window_mib = 2 * knee * args.cpus_per_node * DEFAULT_BLOCK * fig["object_bytes_per_episode"] / 2**20
    return {
        "inputs": {
            "cpu_s_per_episode": round(cpu_s_per_episode, 4),
            "driver_s_per_episode": driver_s_per_episode,
            "cpus_per_node": args.cpus_per_node,
            "start_seconds": start_s,
            "grid_cells": args.grid_cells,
            "cell_seconds": args.cell_seconds,
            "tasks_per_cell": args.tasks_per_cell,
        },
        "nodes": nodes,
        "hours_1e5": [round(explore_hours(1e5, n), 3) for n in nodes],
        "hours_1e6": [round(explore_hours(1e6, n), 3) for n in nodes],
        "hours_grid": [round(grid_hours(n), 3) for n in nodes],
        "driver_cap_episodes_per_s": round(driver_cap),
        "driver_saturates_at_nodes": round(knee),
        "object_store_window_mib_at_knee": round(window_mib, 1),
        "driver_disk_mib_per_s_at_cap": round(driver_cap * fig["disk_bytes_per_episode"] / 2**20, 1),
        "grid_stops_scaling_at_nodes": math.ceil(tasks / args.cpus_per_node),
    }


def plot(projection: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nodes = projection["nodes"]
    inputs = projection["inputs"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(nodes, projection["hours_1e5"], "o-", label="1e5 explorations")
    ax.loglog(nodes, projection["hours_1e6"], "s-", label="1e6 explorations")
    ax.loglog(
        nodes,
        projection["hours_grid"],
        "^-",
        label=f"study grid: {inputs['grid_cells']} cells x {inputs['cell_seconds']:g} CPU-s",
    )
    ax.axvline(projection["driver_saturates_at_nodes"], color="grey", ls="--", lw=1)
    ax.text(
        projection["driver_saturates_at_nodes"] * 1.1,
        max(projection["hours_1e6"]) / 3,
        f"one driver's writer saturates\n({projection['driver_cap_episodes_per_s']} episodes/s)",
        fontsize=8,
        color="grey",
    )
    ax.set_xlabel(f"nodes ({inputs['cpus_per_node']} CPUs each)")
    ax.set_ylabel("hours")
    ax.set_title("Projected wall time on a Ray cluster (from scripts/bench_scale.py figures)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=600, help="per side-by-side run")
    parser.add_argument("--reps", type=int, default=2, help="interleaved local/Ray pairs")
    parser.add_argument("--sweep-episodes", type=int, default=160, help="per block size")
    parser.add_argument("--overhead-tasks", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the figures and the projection here")
    parser.add_argument("--plot", type=Path, help="write the projection's plot (PNG) here")
    parser.add_argument("--model-only", type=Path, help="skip measuring: take the figures from this --json")
    cost = parser.add_argument_group("cost model")
    cost.add_argument("--cpus-per-node", type=int, default=8)
    cost.add_argument("--start-seconds", type=float, default=30.0, help="job start: connect, workers import")
    cost.add_argument("--grid-cells", type=int, default=14, help="cells of the study's sensitivity grid")
    cost.add_argument("--cell-seconds", type=float, default=3600.0, help="CPU-seconds one cell costs")
    cost.add_argument("--tasks-per-cell", type=int, default=100, help="independent tasks a cell splits into")
    args = parser.parse_args()
    if args.model_only:
        fig = json.loads(args.model_only.read_text())["measured"]
    else:
        fig = measure(args)
    projection = model(fig, args)
    print(json.dumps({"measured": fig, "projection": projection}, indent=2))
    if args.json:
        args.json.write_text(json.dumps({"measured": fig, "projection": projection}, indent=2) + "\n")
    if args.plot:
        plot(projection, args.plot)


if __name__ == "__main__":
    main()

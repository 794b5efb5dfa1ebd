"""`record explore --ray` on a real two-node Ray cluster on this machine (issue 14).

The cluster is Ray's own `cluster_utils.Cluster` (hapticlog.scale.ray_map.local_cluster): two
raylets of 1 CPU each, on 127.0.0.1, started once for the module and shut down with all their
processes at the end. Every dataset is read back by LeRobot and compared, frame for frame, with
the same episodes recorded locally: after a worker is killed, after a node is removed mid-run,
after the driver is killed and the run resumed.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from hapticlog.scale.ray_map import local_cluster

pytestmark = pytest.mark.ray

HL = str(Path(sys.executable).with_name("hapticlog"))
SEED = 5
EPISODES = 48
BUSY = "ray::_run_block"  # the title Ray gives a worker process while it runs one of our blocks


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(nodes=2, cpus=1) as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The dataset a local, single-process run records: what every Ray run must equal."""
    from hapticlog.record.recorder import record_exploration

    root = tmp_path_factory.mktemp("local") / "explore"
    record_exploration(root, EPISODES, SEED)
    return _read(root)


def _read(root: Path) -> dict:
    """Every frame as LeRobot reads it back, plus the sponge each episode was recorded on."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset

    ds = LeRobotDataset("hapticlog/test", root=root)
    frames = ds.hf_dataset.with_format("numpy")[:]
    out = {k: frames[k] for k in ("observation.force", "observation.state", "action", "episode_index", "frame_index")}
    out["sponges"] = [s.values for s in HapticDataset.open(root).sponges]
    out["episodes"] = ds.meta.total_episodes
    return out


def _assert_same(got: dict, want: dict, episodes: int | None = None) -> None:
    n = want["episodes"] if episodes is None else episodes
    assert got["episodes"] == n
    assert got["sponges"] == want["sponges"][:n]
    rows = int(np.searchsorted(want["episode_index"], n))  # the frames of the first n episodes
    for key, value in want.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(got[key], value[:rows], err_msg=key)


def _committed(root: Path) -> int:
    try:
        return int(json.loads((root / "meta/info.json").read_text())["total_episodes"])
    except (OSError, ValueError, KeyError):
        return 0


def _busy_worker(node) -> psutil.Process | None:
    """A worker process of this cluster node that is running one of our blocks right now."""
    raylets = node.all_processes.get("raylet")
    if not raylets:  # the node has been removed
        return None
    raylet = psutil.Process(raylets[0].process.pid)
    for proc in raylet.children(recursive=True):
        title = proc.cmdline()
        if title and title[0].startswith(BUSY):
            return proc
    return None


def _when_busy(node, action, timeout: float = 120) -> threading.Thread:
    """In a thread: wait until `node` runs one of our blocks, then `action(worker process)`."""

    def watch():
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(psutil.Error):  # a worker may exit while we look at it
                worker = _busy_worker(node)
                if worker is not None:
                    action(worker)
                    return
            time.sleep(0.02)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_ordered_map_keeps_input_order_and_uses_both_nodes(cluster, tmp_path):
    from hapticlog.scale.ray_map import ordered_map

    seen = str(tmp_path)  # one file per node that has started a block: a barrier, not a sleep

    def where(x: int) -> tuple[int, str]:  # pickled by value: a test-local function
        import ray

        node = ray.get_runtime_context().get_node_id()
        Path(seen, node).touch()
        deadline = time.monotonic() + 120  # a node's first worker can take seconds to start under load
        while len(os.listdir(seen)) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)  # the head's one CPU is busy with this block, so the next must go to the other node
        return x * x, node, os.nice(0)

    out = list(ordered_map(where, range(40), address=cluster.address, block=2))
    assert [y for y, _, _ in out] == [x * x for x in range(40)]
    assert len({node for _, node, _ in out}) == 2
    # local_cluster's workers run at the driver's priority, not Ray's default niceness 15
    assert {nice for _, _, nice in out} == {os.nice(0)}


def test_ordered_map_raises_the_functions_own_error_not_a_ray_wrapper(cluster):
    from hapticlog.errors import HapticlogError
    from hapticlog.scale.ray_map import ordered_map

    def refuse(x: int) -> int:
        if x == 5:
            raise HapticlogError(f"item {x} is refused")
        return x

    results = ordered_map(refuse, range(12), address=cluster.address, block=2)
    got = [next(results) for _ in range(4)]  # the blocks before the failing one arrive first
    with pytest.raises(HapticlogError, match=r"^item 5 is refused$"):
        next(results)
    assert got == [0, 1, 2, 3]


def test_cli_record_with_ray_env_var_matches_local_run(cluster, reference, tmp_path):
    root = tmp_path / "explore"
    done = subprocess.run(
        [HL, "record", "explore", "--root", str(root), "-n", str(EPISODES), "--seed", str(SEED), "--block", "4"],
        env={**os.environ, "HAPTICLOG_RAY": cluster.address},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert f"recorded: {EPISODES} episodes" in done.stdout
    _assert_same(_read(root), reference)


def test_killed_worker_is_retried_by_ray_and_the_dataset_is_identical(cluster, reference, tmp_path):
    from hapticlog.record.recorder import record_exploration

    killed: list[int] = []

    def kill(proc: psutil.Process) -> None:
        killed.append(proc.pid)
        proc.send_signal(signal.SIGKILL)

    watcher = _when_busy(next(iter(cluster.worker_nodes)), kill)
    summary = record_exploration(tmp_path / "explore", EPISODES, SEED, ray=cluster.address, block=4)
    watcher.join(timeout=5)
    assert killed, "no worker was busy on the second node while recording"
    assert summary.recorded == EPISODES and not summary.interrupted
    _assert_same(_read(tmp_path / "explore"), reference)


def test_node_removed_mid_run_only_slows_the_run(cluster, reference, tmp_path):
    from hapticlog.record.recorder import record_exploration

    extra = cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    cluster.wait_for_nodes()
    removed: list[bool] = []

    def remove(_proc) -> None:
        cluster.remove_node(extra, allow_graceful=False)
        removed.append(True)

    watcher = _when_busy(extra, remove)
    summary = record_exploration(tmp_path / "explore", EPISODES, SEED, ray=cluster.address, block=4)
    watcher.join(timeout=30)
    assert removed, "the third node never ran a block before the recording ended"
    assert summary.recorded == EPISODES
    _assert_same(_read(tmp_path / "explore"), reference)


def _run_until(args: list[str], root: Path, committed: int, sig: int) -> subprocess.Popen:
    """Start `args`, send `sig` once `root` holds `committed` episodes, wait for the end."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while _committed(root) < committed and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the recording finished before the driver could be stopped"
    proc.send_signal(sig)
    proc.communicate(timeout=120)
    return proc


def test_driver_stopped_or_killed_leaves_a_valid_dataset_and_resume_with_ray_finishes_it(cluster, reference, tmp_path):
    root = tmp_path / "explore"
    args = [HL, "record", "explore", "--root", str(root), "-n", str(EPISODES), "--seed", str(SEED)]
    args += ["--ray", cluster.address, "--block", "2", "--commit-every", "4"]
    # SIGTERM: like Ctrl-C, everything received is committed, exit 130
    stopped = _run_until(args, root, 4, signal.SIGTERM)
    assert stopped.returncode == 130
    first = _read(root)  # LeRobot reads what the stopped driver left
    assert 4 <= first["episodes"] < EPISODES
    _assert_same(first, reference, first["episodes"])
    # SIGKILL of the resumed driver: at most the uncommitted episodes are lost
    killed = _run_until([*args, "--resume"], root, first["episodes"] + 8, signal.SIGKILL)
    assert killed.returncode == -signal.SIGKILL
    second = _read(root)
    assert first["episodes"] + 8 <= second["episodes"] < EPISODES
    _assert_same(second, reference, second["episodes"])

    done = subprocess.run([*args, "--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    _assert_same(_read(root), reference)


def test_unreachable_ray_address_is_one_line_and_writes_nothing(tmp_path):
    root = tmp_path / "explore"
    done = subprocess.run(
        [HL, "record", "explore", "--root", str(root), "-n", "4", "--ray", "127.0.0.1:1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hapticlog: error: --ray 127.0.0.1:1: no Ray cluster answers")
    assert not root.exists()


def test_a_local_run_never_imports_ray(tmp_path):
    script = (
        "import sys\n"
        "from hapticlog.record.recorder import record_exploration\n"
        f"record_exploration({str(tmp_path / 'explore')!r}, 2, 0, ray=None)\n"
        "assert 'ray' not in sys.modules, 'a local recording imported ray'\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


def test_experiment_on_the_cluster_gives_the_local_runs_per_case_results(cluster, tmp_path):
    """`hapticlog experiment --ray`: the replicate a Ray task; the pool recorded on the cluster's two
    nodes; every case's endpoints equal those of the same replicate computed locally. One replicate
    (each costs a minute of lab recording and playback on a quiet machine): spreading several over
    the nodes is ordered_map's job, tested above."""
    import dataclasses

    from hapticlog.study.registered.cells import CELLS
    from hapticlog.study.registered.replicate import draw_subsets, ensure_pool, run_replicate
    from hapticlog.study.registered.runner import run_cell

    cell = dataclasses.replace(CELLS["smoke"], name="smoke_ray", pool_size=40, m_values=(10, 20), probe_explorations=5)
    out = tmp_path / "ray_run"
    lines: list[str] = []
    results = run_cell(cell, out, workers=1, replicates=1, say=lines.append, ray=cluster.address)
    assert results is not None and results["replicates"] == 1 and "Ray cluster" in lines[0]
    local = run_replicate(cell, 0, draw_subsets(cell, 0, ensure_pool(cell, out, 1)))
    on_ray = json.loads((out / "replicates" / "r00.json").read_text())
    assert on_ray["seeds"] == local["seeds"]
    key = lambda c: (c["split"], c["model"], c["sponge"])  # noqa: E731
    assert sorted(on_ray["cases"], key=key) == sorted(local["cases"], key=key)  # every endpoint, bit for bit
    assert on_ray["probe_r2"] == local["probe_r2"]

"""kill -9 in the middle of `record demo` and of `import mcap` into an existing dataset (issue 10):
what was committed before the kill is still there, bit for bit, LeRobot reads the dataset, and
the next run (`--resume`, or a second import) finishes the job."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HL = str(Path(sys.executable).with_name("hapticlog"))


def _episodes(root: Path) -> int:
    try:
        return int(json.loads((root / "meta/info.json").read_text())["total_episodes"])
    except (OSError, ValueError, KeyError):
        return 0


def _frames(root: Path):
    from hapticlog.dataset.reader import HapticDataset

    ds = HapticDataset.open(root)
    return [ds.episode(i) for i in range(ds.num_episodes)], [s.name for s in ds.sponges]


def _lerobot_reads(root: Path, episodes: int) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert LeRobotDataset("hapticlog/test", root=root).meta.total_episodes == episodes


def test_kill_9_during_record_demo_keeps_committed_demos_and_resume_finishes(tmp_path):
    root = tmp_path / "demos"
    sponges = "k1-f1,k2-f2,k3-f3"
    proc = subprocess.Popen(
        [HL, "record", "demo", "--root", str(root), "--sponges", sponges, "--seed", "3"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while _episodes(root) < 1 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "record demo finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before, names = _frames(root)  # opens with the reader's checks: a valid dataset
    assert 1 <= len(before) < 3 and names == ["k1-f1", "k2-f2", "k3-f3"][: len(before)]
    _lerobot_reads(root, len(before))

    done = subprocess.run(
        [HL, "record", "demo", "--root", str(root), "--sponges", sponges, "--seed", "3", "--resume"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    after, names = _frames(root)
    assert names == ["k1-f1", "k2-f2", "k3-f3"]
    for a, b in zip(before, after, strict=False):  # what was committed before the kill is unchanged
        assert np.array_equal(a.force, b.force) and np.array_equal(a.state, b.state)
    _lerobot_reads(root, 3)


def test_kill_9_during_import_mcap_never_loses_the_committed_episodes(tmp_path):
    from hapticlog.dataset.writer import write_dataset
    from hapticlog.episode import DEMO_FRAMES, PHASES, Episode
    from hapticlog.mcap.write import episode_to_bag
    from hapticlog.sponges import GRID

    rng = np.random.default_rng(0)

    def episode(seed: int) -> Episode:
        r = np.random.default_rng(seed)
        phase = np.repeat([PHASES.index(p) for p in ("press", "lateral", "wipe")], (200, 200, DEMO_FRAMES - 400))
        state = 0.3 + 0.01 * r.standard_normal((DEMO_FRAMES, 3))
        return Episode(r.standard_normal((DEMO_FRAMES, 6)), state, state.copy(), phase)

    base = [episode(1), episode(2)]
    bag = episode_to_bag(episode(3), tmp_path / "ep.mcap", frame_id="world", start_time_ns=1_700_000_000_000_000_000)
    for delay in (0.0, 0.4, 0.8, 1.2, 1.6, 2.4):  # kill at several points of the import
        root = write_dataset(tmp_path / f"ds{delay}", "demo", base, [GRID["k1-f1"], GRID["k2-f2"]])
        proc = subprocess.Popen(
            [HL, "import", "mcap", str(bag), "--root", str(root), "--sponge", "k3-f3"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(delay + rng.uniform(0, 0.05))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # the next writer repairs what the kill left and appends; the committed two are intact
        again = subprocess.run(
            [HL, "import", "mcap", str(bag), "--root", str(root), "--sponge", "k2-f1"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert again.returncode == 0, (delay, again.stderr)
        eps, names = _frames(root)
        assert names[:2] == ["k1-f1", "k2-f2"] and names[-1] == "k2-f1" and len(eps) in (3, 4), (delay, names)
        for a, b in zip(base, eps, strict=False):
            assert np.array_equal(a.force.astype(np.float32), b.force), delay
    _lerobot_reads(root, len(eps))

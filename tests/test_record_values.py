"""Recorded exploration values do not change: episodes recorded now, through the recorder (in
process and by a worker pool, written and read back) and through the robot's dict API, equal the
arrays frozen from the code before the recording path was sped up (tests/data/exploration_episodes.npz,
made by scripts/exploration_fixture.py at 06a93ad; issue 26). Speed is measured by
scripts/bench_physics.py, not asserted here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from hapticlog.dataset.reader import HapticDataset
from hapticlog.record.recorder import record_exploration

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("exploration_fixture", ROOT / "scripts" / "exploration_fixture.py")
assert _spec is not None and _spec.loader is not None
fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixture)


@pytest.fixture(scope="module")
def frozen():
    with np.load(fixture.FIXTURE) as f:
        return {k: f[k] for k in f.files}


def assert_frozen(frozen, key: str, episode) -> None:
    # Exact, not within a tolerance: every value is PyBullet's double arithmetic (no run-time CPU
    # dispatch in its build) and the sensor's frame transform in Python floats, rounded once to
    # float32, so no CPU-dependent numpy kernel touches it (unlike the lab scene's exp/sin, which
    # tests/test_lab_speed.py compares to 1e-6). A faster path that reorders one sum changes a
    # float32 here and there, which a tolerance of a few float32 steps would let through.
    for field in fixture.FIELDS:
        ref = frozen[f"{key}/{field}"]
        assert ref.dtype == np.float32 and ref.shape[0] == 400, (key, field)
        np.testing.assert_array_equal(getattr(episode, field), ref, err_msg=f"{key} {field}")


@pytest.mark.parametrize("workers", [1, 2])
def test_recorded_dataset_holds_the_frozen_episodes(tmp_path, frozen, workers):
    n = len(fixture.RANDOM)
    record_exploration(tmp_path / "x", n, fixture.SEED, workers=workers, commit_every=3)
    ds = HapticDataset.open(tmp_path / "x")
    assert ds.num_episodes == n
    for i in fixture.RANDOM:
        assert_frozen(frozen, f"seed{fixture.SEED}/{i}", ds.episode(i))


def test_the_robot_api_explores_as_frozen(frozen):
    episodes = fixture.grid_episodes()
    assert np.abs(frozen["grid/k4-f3/force"][:, 0]).max() > 100  # the rough sponge drags: the hard solver rule
    for name, episode in episodes.items():
        assert_frozen(frozen, f"grid/{name}", episode)

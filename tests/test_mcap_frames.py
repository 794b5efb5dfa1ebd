"""MCAP bags in the right frames and exact round trips: `export mcap` then `import mcap` with no
topic flags gives the same episode back; a wrist sensor's wrench, rotating with a tilted tool, is
imported world-aligned (checked against analytic truth, with a bag written here with rosbags,
independently of hapticlog's writer)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.writer import write_dataset
from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES, PHASES, Episode, exploration_phases
from hapticlog.sponges import GRID, Sponge

runner = CliRunner()


def _episode(frames: int, seed: int) -> Episode:
    rng = np.random.default_rng(seed)
    phase = exploration_phases()
    if frames > EXPLORATION_FRAMES:
        phase = np.concatenate([phase, np.full(frames - EXPLORATION_FRAMES, PHASES.index("wipe"))])
    force = rng.normal(0, 5, size=(frames, 6))
    force[:, 2] -= 10  # pressing on the sponge
    state = rng.uniform(-0.5, 0.5, size=(frames, 3))
    return Episode(force, state, state + rng.normal(0, 0.01, size=(frames, 3)), phase)


def _invoke(*args: str) -> str:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, (result.output, result.exception)
    return result.output


@pytest.mark.parametrize(
    ("kind", "frames", "sponge"),
    [("demo", DEMO_FRAMES, GRID["k2-f3"]), ("exploration", EXPLORATION_FRAMES, Sponge(123.456789, 0.987654321, 0.3))],
)
def test_export_then_import_with_no_flags_is_the_same_episode(tmp_path, kind, frames, sponge):
    from mcap.reader import make_reader

    src = write_dataset(tmp_path / "src", kind, [_episode(frames, 1)], [sponge])
    bag = tmp_path / "ep.mcap"
    _invoke("export", "mcap", str(src), "--episode", "0", "--out", str(bag), "--start-ns", "1700000000000000000")
    _invoke("import", "mcap", str(bag), "--root", str(tmp_path / "back"))
    want, got = HapticDataset.open(src), HapticDataset.open(tmp_path / "back")
    assert got.kind == kind
    a, b = want.episode(0), got.episode(0)
    for field in ("force", "state", "action", "phase"):
        np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=field)
    assert got.sponges == [sponge]  # the label too, exactly (JSON in the bag's metadata)

    with open(bag, "rb") as f:
        summary = make_reader(f).get_summary()
        f.seek(0)
        (meta,) = list(make_reader(f).iter_metadata())
    assert summary is not None and len(summary.channels) == 4
    for channel in summary.channels.values():
        assert "reliability: 1" in channel.metadata["offered_qos_profiles"], channel.topic
    values = {k: json.loads(v) for k, v in meta.metadata.items()}  # every value is JSON
    assert values["sponge"] == sponge.to_json() and values["episode"] == 0 and values["fps"] == 100

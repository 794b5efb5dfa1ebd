"""The fast lab scene computes what the original one did: its readings over full scenarios (explore,
a 2000-frame demonstration, explore again, a 2000-frame playback; every sensor level, bench
variability on) match, to floating-point rounding, the readings frozen from the original
implementation (tests/data/lab_readings.npz, made by scripts/lab_speed_fixture.py at 6b15c7e).
Speed itself is measured by scripts/bench_lab.py, not asserted here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("lab_speed_fixture", ROOT / "scripts" / "lab_speed_fixture.py")
assert _spec is not None and _spec.loader is not None
fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixture)

# N (and N m): rounding, not modelling. The fixture was frozen on one machine; on another CPU model
# numpy's SIMD kernels (exp, sin, ...) round some last bits differently and 2000 frames of contact
# dynamics carry that to ~5e-8 N (measured on an AMD EPYC, issue 22), while any change of the model
# itself moves readings by far more than 1e-6 N.
TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def frozen():
    with np.load(fixture.FIXTURE) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize(("sponge", "sensor", "seed"), fixture.SCENARIOS)
def test_readings_match_the_original_implementation(frozen, sponge, sensor, seed):
    now = fixture.run_scenario(sponge, sensor, seed)
    for phase, force in now.items():
        ref = frozen[f"{sponge}/{sensor}/{seed}/{phase}"]
        assert force.shape == ref.shape, phase
        assert np.abs(ref).max() > 1.0, phase  # the scenario really touches the sponge
        err = float(np.abs(force - ref).max())
        assert err < TOLERANCE, f"{phase}: max |new - frozen| = {err:.3g}"

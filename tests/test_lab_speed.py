"""The fast lab scene computes what the original one did: its readings over full scenarios (explore,
a 2000-frame demonstration, explore again, a 2000-frame playback; every sensor level, bench
variability on) match, to floating-point rounding, the readings frozen from the original
implementation (tests/data/lab_readings.npz, made by scripts/lab_speed_fixture.py at 6b15c7e).
Speed itself is measured by scripts/bench_lab.py, not asserted here. The fast scene filters through
scipy's public functions only (issue 25: it had called their private kernels)."""

from __future__ import annotations

import ast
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


def private_scipy_uses(source: str) -> list[str]:
    """Private scipy names a module uses: imports of a `_`-module or `_`-name from scipy, and
    `_`-attributes of a name bound to a scipy module (`signal._sosfilt`, `scipy.signal._x`)."""
    tree = ast.parse(source)
    found, modules = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "scipy":
                    modules.add((alias.asname or alias.name).split(".")[0])
                    found += [alias.name for part in alias.name.split(".") if part.startswith("_")][:1]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "scipy":
            module = node.module or ""
            for alias in node.names:
                if any(p.startswith("_") for p in module.split(".")) or alias.name.startswith("_"):
                    found.append(f"{module}.{alias.name}")
                else:
                    modules.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in modules:
                found.append(ast.unparse(node))
    return found


def test_private_scipy_uses_are_found():
    """The check itself: each form the lab used, or could use, is caught; public use is not."""
    assert private_scipy_uses("from scipy.signal._sosfilt import _sosfilt") == ["scipy.signal._sosfilt._sosfilt"]
    assert private_scipy_uses("from scipy.signal import _sigtools") == ["scipy.signal._sigtools"]
    assert private_scipy_uses("import scipy.signal._sigtools as t") == ["scipy.signal._sigtools"]
    assert private_scipy_uses("from scipy import signal\nsignal._sigtools._linear_filter(b, a, x)") == [
        "signal._sigtools._linear_filter",
        "signal._sigtools",
    ]
    assert private_scipy_uses("import scipy\nscipy.signal._sosfilt") == ["scipy.signal._sosfilt"]
    public = "import scipy\nfrom scipy import signal\nsignal.sosfilt(s, x, zi=z)\nscipy.__version__\nself._zi"
    assert private_scipy_uses(public) == []


def test_hapticlog_calls_only_public_scipy():
    """No private scipy function in the product (hapticlog, its policy and plugins): the lab's
    sensor and contact filter through signal.sosfilt / signal.lfilter (bit-identical readings:
    test_readings_match_the_original_implementation above)."""
    files = [
        f
        for top in ("hapticlog", "policies", "plugins")
        for f in sorted((ROOT / top).rglob("*.py"))
        if ".venv" not in f.parts
    ]
    assert any(f.name == "sensor.py" for f in files) and len(files) > 50
    uses = {str(f.relative_to(ROOT)): u for f in files if (u := private_scipy_uses(f.read_text()))}
    assert uses == {}

"""`hapticlog demo`, the README's main job, run as a user types it: the registered primary design
small, its table with the method, the baseline, the controls and their failure counts, the Rerun
recording of the force profiles, and a second run that reuses the first."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HL = str(Path(sys.executable).with_name("hapticlog"))
MODELS = (
    "pretrained_200",
    "baseline",
    "baseline_pool_norm",
    "oracle",
    "mean_demo",
    "random_encoder",
    "pca5",
    "demonstration",
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "run"
    first = subprocess.run([HL, "demo", "--out", str(out)], capture_output=True, text=True, timeout=1200)
    assert first.returncode == 0, first.stderr
    return out, first.stdout


def test_the_table_shows_the_method_the_baseline_the_controls_and_their_failures(demo):
    out, stdout = demo
    results = json.loads((out / "results" / "results.json").read_text())
    summary = results["rule2"]["summary"]
    for model in MODELS:
        row = summary[model]["friction_extrapolation"]
        line = next(line for line in stdout.splitlines() if line.startswith(f"| {model} |"))
        # the failures printed are the run's own, out of the split's 4 test sponges
        assert line.endswith(f"| {row['failures']} of {row['cases']} |") and row["cases"] == 4
        force = line.split("|")[3].strip()
        if row["failures"] == row["cases"]:
            assert force == "n/a"  # no completed playback: no RMSE, not an imputed one
        else:
            assert float(force) == pytest.approx(row["force_rmse"]["mean"], abs=0.05)
    assert "How to read it: the oracle should beat the mean demonstration" in stdout
    assert results["cell"]["architecture"] == "literal" and results["cell"]["registration"] == 2
    # the demonstration played back is the floor: a fraction of a newton
    assert summary["demonstration"]["friction_extrapolation"]["force_rmse"]["mean"] < 1.0


def test_the_recording_holds_each_models_force_profile(demo):
    from rerun.experimental import RrdReader

    out, stdout = demo
    rrd = out / "results" / "demo.rrd"
    assert str(rrd) in stdout
    entities = {chunk.entity_path for chunk in RrdReader(rrd).store().stream()}
    with np.load(out / "replicates" / "r00_profiles.npz") as npz:
        want = {k for k in npz.files if k.count("/") == 2}
    assert want and {f"/profiles/{s}/{sp}/{m}" for s, m, sp in (k.split("/") for k in want)} <= entities


def test_a_second_run_reuses_the_first(demo):
    out, stdout = demo
    again = subprocess.run([HL, "demo", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert re.search(r"1 replicates \(1 already done, 0 to run", again.stdout)
    table = lambda text: [line for line in text.splitlines() if line.startswith("| ")]  # noqa: E731
    assert table(again.stdout) == table(stdout)

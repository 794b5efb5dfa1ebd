"""The pre-registered study (docs/preregistration.md): its statistics against hand-computed
values, its decision rule on constructed comparisons, and a tiny configuration (`smoke`, one
replicate) run end to end on the real lab domain, resumed, and refused where it should be."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from hapticlog.errors import HapticlogError
from hapticlog.study.registered import statistics as st
from hapticlog.study.registered.cells import CELLS, GRID_CELLS, PRIMARY, TEMPLATE, get_cell


def test_holm_matches_the_step_down_procedure_by_hand():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4*0.005, 3*0.01, max(that, 2*0.03), max(that, 1*0.04)
    assert st.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert st.holm_alpha([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.05 / 3, 0.05, 0.025, 0.0125])


def test_paired_bootstrap_and_hedges_g():
    res = st.paired(np.full(20, 2.0) + np.linspace(-0.1, 0.1, 20))
    assert res["p"] == 0.0 and 1.9 < res["ci"][0] < res["mean"] < res["ci"][1] < 2.1
    d = np.array([1.0, -1.0] * 10)
    assert st.paired(d)["p"] > 0.5
    x = np.random.default_rng(0).normal(1.0, 2.0, 20)
    assert st.hedges_g(x) == pytest.approx(x.mean() / x.std(ddof=1) * (1 - 3 / (4 * 19 - 1)))


def _records(values_by_model: dict[str, list[list[float | None]]], split: str = "friction_interpolation"):
    """Replicate records with one split, its test sponges, and the given per-replicate values."""
    R = len(next(iter(values_by_model.values())))
    out = []
    for r in range(R):
        cases = []
        for model, reps in values_by_model.items():
            for j, v in enumerate(reps[r]):
                cases.append(
                    {
                        "split": split,
                        "model": model,
                        "sponge": f"s{j}",
                        "force_rmse": v,
                        "z_rmse": v,
                        "xyz_rmse": v,
                        "failed": v is None,
                        "failure": None if v is not None else "refused: test",
                    }
                )
        out.append({"replicate": r, "cases": cases, "probe_r2": {}})
    return out


def test_a_failure_takes_the_worst_value_of_its_split_and_is_never_dropped():
    recs = _records({"a": [[1.0, None], [2.0, 3.0]], "b": [[9.0, 4.0], [5.0, 6.0]]})
    values, failed = st.impute(recs)
    assert values[("force_rmse", "friction_interpolation", "a")].tolist() == [[1.0, 9.0], [2.0, 3.0]]
    assert failed[("friction_interpolation", "a")].tolist() == [[False, True], [False, False]]


def test_decision_rule():
    def cmp(means, p, ci_hi, fa=0.0, fb=0.0):
        return {
            f"s{i}": {"mean": m, "p_holm": p, "ci": [m - 1, ci_hi], "failure_rate_a": fa, "failure_rate_b": fb}
            for i, m in enumerate(means)
        }

    assert st.verdict(cmp([3, 3, 3, 0], 0.001, 5), "force_rmse")["verdict"] == "supported"
    # significant but the method fails more often: not support
    assert st.verdict(cmp([3, 3, 3, 3], 0.001, 5, fa=0.5, fb=0.1), "force_rmse")["verdict"] == "refuted"
    assert st.verdict(cmp([0.1] * 4, 0.5, 0.5), "force_rmse")["verdict"] == "refuted"  # all below 1 N
    assert st.verdict(cmp([0.5] * 4, 0.5, 3.0), "force_rmse")["verdict"] == "inconclusive"


def test_m_trend_recovers_a_known_slope():
    cell = dataclasses.replace(PRIMARY, splits=("friction_interpolation",), m_values=(10, 100, 1000))
    values = {
        ("force_rmse", "friction_interpolation", f"pretrained_{m}"): np.full((5, 4), 10.0 - 2.0 * math.log10(m))
        for m in cell.m_values
    }
    trend = st.m_trend(values, cell, "force_rmse")
    assert trend["mean"] == pytest.approx(-2.0) and trend["supported"]


def test_named_configurations():
    assert len(GRID_CELLS) == 12
    assert {CELLS[n].sensor for n in GRID_CELLS} == {"none", "lab_grade", "low_cost"}
    # 12 distinct settings (registration 1's grid), and the template cell's are the template cell,
    # not a copy computed again
    settings = {(c.sensor, c.contact_variability, c.demonstrator_variability) for c in map(CELLS.get, GRID_CELLS)}
    assert len(settings) == 12 and "template" in GRID_CELLS
    assert not any(n.startswith("grid-") and dataclasses.replace(CELLS[n], name="template") == TEMPLATE for n in CELLS)
    assert TEMPLATE.architecture == "template" and TEMPLATE.replicates == 20 and TEMPLATE.lfd_epochs == 10000
    assert TEMPLATE.seed_base == 20261213 and TEMPLATE.registration == 1
    # registration 2's primary: the literal decoder on fresh seeds, otherwise the template cell
    assert PRIMARY.architecture == "literal" and PRIMARY.seed_base == 20261221 and PRIMARY.registration == 2
    assert (
        dataclasses.replace(PRIMARY, name="template", architecture="template", seed_base=20261213, registration=1)
        == TEMPLATE
    )
    assert CELLS["linear"].architecture == "linear" and CELLS["equal_steps"].pretrain_epochs_for(10) == 6400
    assert CELLS["equal_steps"].pretrain_epochs_for(1000) == 200
    with pytest.raises(HapticlogError, match="unknown configuration"):
        get_cell("nope")


def test_experiment_cli_refuses_mixed_flags_and_unknown_configurations(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args, message in (
        (["--config", "nope"], "unknown configuration 'nope'"),
        (["--config", "smoke", "--m", "10"], "--m belongs to --config previous"),
        (["--config", "smoke", "--plan", "--out", str(afile)], "is a file, not a folder"),
        (["--config", "smoke", "--plan", "--out", str(afile / "sub")], "is a file, not a folder"),
        (["--config", "smoke", "--out", str(tmp_path / "o"), "--docs", str(afile)], "--docs"),
        (["--config", "smoke", "--plan", "--out", str(tmp_path / "r"), "--ray", "127.0.0.1:1"], "--ray"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "hapticlog.cli", "experiment", *args], capture_output=True, text=True, timeout=60
        )
        assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert afile.read_text() == "x" and not (tmp_path / "o").exists() and not (tmp_path / "r").exists()


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    from hapticlog.study.registered.runner import run_cell

    out = tmp_path_factory.mktemp("smoke")
    lines: list[str] = []
    results = run_cell(CELLS["smoke"], out, workers=1, replicates=1, say=lines.append)
    return out, results, lines


def test_smoke_study_runs_every_model_and_control_with_playbacks_on_the_lab_bench(smoke_run):
    out, results, lines = smoke_run
    assert "estimated time" in lines[0]  # the plan, before anything runs
    split = "friction_interpolation"
    models = set(CELLS["smoke"].models())
    assert set(results["summary"]) == models
    cases = results["per_replicate_cases"][0]
    assert {c["model"] for c in cases} == models
    for c in cases:
        assert c["sponge"] in ("k1-f2", "k2-f2", "k3-f2", "k4-f2") and c["split"] == split
        if c["failed"]:
            assert c["failure"] and c["force_rmse"] is None  # the reason is kept; the value imputed later
        else:
            assert math.isfinite(c["force_rmse"]) and math.isfinite(c["z_rmse"])
    played = [c for c in cases if c["model"] in ("demonstration", "mean_demo")]
    assert len(played) == 8 and not any(c["failed"] for c in played)  # these playbacks complete
    demo = [c for c in cases if c["model"] == "demonstration"]
    assert all(c["z_rmse"] == 0.0 and c["force_rmse"] < 2.0 for c in demo)  # the floor
    # worst-value imputation: a failed case counts as the split's worst, never as missing
    worst = max(c["force_rmse"] for c in cases if c["force_rmse"] is not None)
    for m in models:
        fails = [c for c in cases if c["model"] == m and c["failed"]]
        s = results["summary"][m][split]
        assert s["failures"] == len(fails) and s["cases"] == 4
        if len(fails) == 4:
            assert s["force_rmse"]["mean"] == pytest.approx(worst)
    for key in ("h1_force", "h2_z_motion", "h4_trend", "h5_latent", "comparisons"):
        assert key in results
    assert results["h1_force"]["verdict"] in ("supported", "refuted", "inconclusive")
    r2 = results["probe_r2_per_replicate"][0]
    assert {"pretrained_40", "random_encoder", "pca5", "baseline"} <= set(r2)
    on_disk = json.loads((out / "results" / "results.json").read_text())
    assert on_disk["replicates"] == 1
    for png in ("endpoints", "m_trend", "failures", "probe_r2", "force_profiles", "latent_tsne"):
        assert (out / "results" / f"{png}.png").stat().st_size > 10_000


def test_smoke_study_resumes_without_recomputing_and_refuses_another_configuration(smoke_run):
    from hapticlog.study.registered.runner import run_cell

    out, first, _ = smoke_run
    rec = out / "replicates" / "r00.json"
    before = rec.stat().st_mtime_ns
    lines: list[str] = []
    again = run_cell(CELLS["smoke"], out, workers=1, replicates=1, say=lines.append)
    assert rec.stat().st_mtime_ns == before and "1 already done, 0 to run" in lines[0]
    assert again["summary"] == first["summary"]
    other = dataclasses.replace(CELLS["smoke"], name="smoke2", sensor="low_cost")
    with pytest.raises(HapticlogError, match="another configuration"):
        run_cell(other, out, workers=1, replicates=1, say=lines.append)


def test_plan_prints_the_estimate_and_makes_nothing(tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "hapticlog.cli",
            "experiment",
            "--config",
            "primary",
            "--plan",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert "20 replicates (0 already done, 20 to run" in res.stdout and "estimated time:" in res.stdout
    assert not (tmp_path / "x").exists()

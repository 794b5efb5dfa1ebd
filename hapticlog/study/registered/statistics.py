"""The pre-registered analysis (docs/preregistration.md, sections 5-7), on replicate records.

Failures are never dropped: for each endpoint a failed case takes the worst value observed for
that endpoint in its split over all models and replicates. Comparisons are paired by replicate:
d_r = mean over the split's test sponges of (E_B - E_A), positive when A is better.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np
import numpy.typing as npt

from hapticlog.study.registered.cells import BOOTSTRAP_SEED, PRETRAINED, Cell
from hapticlog.study.registered.records import ReplicateRecord

F64 = npt.NDArray[np.float64]
Values = dict[tuple[str, str, str], F64]  # (endpoint, split, model) -> (R, n_test)
Failed = dict[tuple[str, str], npt.NDArray[np.bool_]]  # (split, model) -> (R, n_test)


class Paired(TypedDict):
    """A paired comparison over replicates (`paired`)."""

    mean: float
    ci: list[float]  # [low, high]
    p: float
    g: float  # Hedges' g
    n: int


ENDPOINTS = ("force_rmse", "z_rmse", "xyz_rmse")
SESOI = {"force_rmse": 1.0, "z_rmse": 1.0, "xyz_rmse": 1.0}  # N, mm, mm
N_BOOT = 10_000


def case_table(records: list[ReplicateRecord]) -> tuple[Values, Failed]:
    """values[(endpoint, split, model)] -> (R, n_test) array, NaN where the case failed;
    failed[(split, model)] -> (R, n_test) bool. Records in replicate order, sponges sorted."""
    values: dict[tuple[str, str, str], list[list[float]]] = {}
    failed: dict[tuple[str, str], list[list[bool]]] = {}
    for rec in records:
        per: dict[tuple[str, str], dict[str, Any]] = {}
        for c in rec["cases"]:
            per.setdefault((c["split"], c["model"]), {})[c["sponge"]] = c
        for (split, model), by_sponge in per.items():
            cases = [by_sponge[s] for s in sorted(by_sponge)]
            failed.setdefault((split, model), []).append([bool(c["failed"]) for c in cases])
            for e in ENDPOINTS:
                row = [math.nan if c["failed"] or c[e] is None else float(c[e]) for c in cases]
                values.setdefault((e, split, model), []).append(row)
    return (
        {k: np.asarray(v, dtype=float) for k, v in values.items()},
        {k: np.asarray(v, dtype=bool) for k, v in failed.items()},
    )


def impute(records: list[ReplicateRecord]) -> tuple[Values, Failed]:
    """values[(endpoint, split, model)] -> (R, n_test) array with failures at the split's worst
    value (over all models and replicates); failed[(split, model)] -> (R, n_test) bool."""
    values, failed = case_table(records)
    worst: dict[tuple[str, str], float] = {}
    for (e, split, _), v in values.items():
        if (~np.isnan(v)).any():
            worst[(e, split)] = max(worst.get((e, split), -math.inf), float(np.nanmax(v)))
    return {
        (e, split, m): np.where(np.isnan(v), worst.get((e, split), math.nan), v) for (e, split, m), v in values.items()
    }, failed


def hedges_g(d: F64) -> float:
    R = len(d)
    if R < 3 or float(np.std(d, ddof=1)) == 0.0:
        return math.nan
    return float(np.mean(d) / np.std(d, ddof=1) * (1 - 3 / (4 * (R - 1) - 1)))


def bootstrap_means(d: F64, rng: np.random.Generator) -> F64:
    """N_BOOT means of d resampled with replacement. Not scipy.stats.bootstrap, which computes the
    same percentile interval (tests/test_formulas_statistics.py checks it against scipy's) but draws
    its resamples in another order: the registered analyses fixed this resampler and its seed, and
    every committed results.json reproduces bit for bit from it (scripts/reanalyse_results.py)."""
    idx = rng.integers(0, len(d), size=(N_BOOT, len(d)))
    means: F64 = d[idx].mean(axis=1)
    return means


def paired(d: F64, alpha: float = 0.05) -> Paired:
    """Mean paired difference, percentile bootstrap interval at level 1 - alpha, two-sided
    bootstrap p, Hedges' g."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    boot = bootstrap_means(d, rng)
    p = min(1.0, 2 * min(float(np.mean(boot <= 0)), float(np.mean(boot >= 0))))
    lo, hi = np.quantile(boot, [alpha / 2, 1 - alpha / 2])
    return {"mean": float(np.mean(d)), "ci": [float(lo), float(hi)], "p": p, "g": hedges_g(d), "n": len(d)}


def holm(ps: list[float]) -> list[float]:
    """Holm-adjusted p-values, in the input order."""
    m = len(ps)
    order = np.argsort(ps)
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * ps[i])
        adj[i] = min(1.0, running)
    adjusted: list[float] = adj.tolist()
    return adjusted


def holm_alpha(ps: list[float], alpha: float = 0.05) -> list[float]:
    """The per-test level Holm's step-down procedure applies to each test (alpha / (m - rank))."""
    order = np.argsort(ps)
    out = np.empty(len(ps))
    for rank, i in enumerate(order):
        out[i] = alpha / (len(ps) - rank)
    levels: list[float] = out.tolist()
    return levels


def compare(
    values: Values, failed: Failed, endpoint: str, a: str, b: str, splits: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """A against B in every split, Holm over the splits: mean difference (B - A), its interval at
    the Holm level of its test, p, adjusted p, Hedges' g, failure rates and their difference."""
    rows: dict[str, dict[str, F64]] = {}
    for split in splits:
        d = values[(endpoint, split, b)].mean(1) - values[(endpoint, split, a)].mean(1)
        rows[split] = {"d": d}
    ps = [paired(rows[s]["d"])["p"] for s in splits]
    adj, levels = holm(ps), holm_alpha(ps)
    out: dict[str, dict[str, Any]] = {}
    for j, split in enumerate(splits):
        d = rows[split]["d"]
        res = paired(d, alpha=levels[j])
        fa, fb = failed[(split, a)].mean(1), failed[(split, b)].mean(1)
        fdiff = paired(fa - fb)
        out[split] = {
            **res,
            "p_holm": adj[j],
            "ci_level": 1 - levels[j],
            "per_replicate": d.tolist(),
            "failure_rate_a": float(fa.mean()),
            "failure_rate_b": float(fb.mean()),
            "failure_rate_diff": {"mean": fdiff["mean"], "ci": fdiff["ci"]},
        }
    return out


def verdict(cmp: dict[str, dict[str, Any]], endpoint: str) -> dict[str, Any]:
    """The decision rule of section 7 for A (the method) against B, on one endpoint."""
    sig = [s for s, r in cmp.items() if r["p_holm"] < 0.05 and r["mean"] > 0]
    sig_ok = [s for s in sig if cmp[s]["failure_rate_a"] <= cmp[s]["failure_rate_b"]]
    below = [s for s, r in cmp.items() if r["ci"][1] < SESOI[endpoint]]
    more_fail = [s for s, r in cmp.items() if r["failure_rate_a"] > r["failure_rate_b"]]
    if len(sig_ok) >= 3:
        v = "supported"
    elif len(below) >= 3 or len(more_fail) >= 3:
        v = "refuted"
    else:
        v = "inconclusive"
    return {"verdict": v, "significant_splits": sig_ok, "splits_below_sesoi": below, "splits_more_failures": more_fail}


def m_trend(values: Values, cell: Cell, endpoint: str) -> dict[str, Any]:
    """H4: per replicate, the slope of E (mean over the 4 splits and their test sponges) against
    log10 M over the pretrained_M models; mean slope and bootstrap interval."""
    logm = np.log10(np.asarray(cell.m_values, dtype=float))
    per_m = np.stack(
        [
            np.mean([values[(endpoint, s, f"{PRETRAINED}_{m}")].mean(1) for s in cell.splits], axis=0)
            for m in cell.m_values
        ],
        axis=1,
    )  # (R, len(M))
    slopes = np.array([np.polyfit(logm, row, 1)[0] for row in per_m]) if len(logm) > 1 else np.zeros(len(per_m))
    # equal values at every M (e.g. all failed, all imputed alike) give a slope of rounding noise
    slopes = np.round(slopes, 9)
    res = paired(slopes)
    return {
        **res,
        "per_replicate": slopes.tolist(),
        "mean_by_m": per_m.mean(0).tolist(),
        "m_values": list(cell.m_values),
        "supported": bool(res["ci"][1] < 0),
    }


def latent_h5(records: list[ReplicateRecord], a: str = f"{PRETRAINED}_1000", b: str = "baseline") -> dict[str, Any]:
    """H5: probe R^2 of encoder A minus encoder B, per target (log k, log mu), over replicates."""
    out = {}
    for j, target in enumerate(("log_stiffness", "log_lateral_friction")):
        d = np.array([rec["probe_r2"][a][j] - rec["probe_r2"][b][j] for rec in records if a in rec["probe_r2"]])
        if len(d) == 0:
            continue
        res = paired(d)
        out[target] = {**res, "supported": bool(res["ci"][0] > 0)}
    return out


def summarise(values: Values, failed: Failed, cell: Cell) -> dict[str, Any]:
    """Per model, split and endpoint: mean over replicates of the per-replicate mean, its bootstrap
    interval, and the failure rate."""
    out: dict[str, Any] = {}
    for (endpoint, split, model), v in values.items():
        per_rep = v.mean(1)
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        boot = bootstrap_means(per_rep, rng)
        lo, hi = np.quantile(boot, [0.025, 0.975])
        out.setdefault(model, {}).setdefault(split, {})[endpoint] = {
            "mean": float(per_rep.mean()),
            "ci": [float(lo), float(hi)],
            "per_replicate": per_rep.tolist(),
        }
        out[model][split]["failure_rate"] = float(failed[(split, model)].mean())
        out[model][split]["failures"] = int(failed[(split, model)].sum())
        out[model][split]["cases"] = int(failed[(split, model)].size)
    return out


def analyse(records: list[ReplicateRecord], cell: Cell) -> dict[str, Any]:
    values, failed = impute(records)
    m_max = f"{PRETRAINED}_{cell.m_max}"
    comparisons = {}
    for endpoint in ENDPOINTS:
        for b in ("baseline", "random_encoder", "pca5", "baseline_pool_norm", "mean_demo"):
            comparisons[f"{endpoint}:{m_max}_vs_{b}"] = compare(values, failed, endpoint, m_max, b, cell.splits)
        comparisons[f"{endpoint}:oracle_vs_mean_demo"] = compare(
            values, failed, endpoint, "oracle", "mean_demo", cell.splits
        )
    # H3: Holm over the 4 splits x 2 controls
    h3: dict[str, dict[str, dict[str, Any]]] = {}
    for endpoint in ("force_rmse", "z_rmse"):
        keys = [(b, s) for b in ("random_encoder", "pca5") for s in cell.splits]
        ds = {(b, s): values[(endpoint, s, b)].mean(1) - values[(endpoint, s, m_max)].mean(1) for b, s in keys}
        ps = [paired(ds[k])["p"] for k in keys]
        adj, levels = holm(ps), holm_alpha(ps)
        h3[endpoint] = {
            f"{b}/{s}": {**paired(ds[(b, s)], alpha=levels[i]), "p_holm": adj[i]} for i, (b, s) in enumerate(keys)
        }
    h1 = verdict(comparisons[f"force_rmse:{m_max}_vs_baseline"], "force_rmse")
    h2 = verdict(comparisons[f"z_rmse:{m_max}_vs_baseline"], "z_rmse")
    for h, endpoint in ((h1, "force_rmse"), (h2, "z_rmse")):
        if h["verdict"] == "supported":
            beats = all(
                h3[endpoint][f"{b}/{s}"]["p_holm"] < 0.05 and h3[endpoint][f"{b}/{s}"]["mean"] > 0
                for b in ("random_encoder", "pca5")
                for s in h["significant_splits"]
            )
            h["attribution"] = (
                "attributable to the learned representation"
                if beats
                else "supported, but a fixed projection does as well"
            )
    return {
        "replicates": len(records),
        "summary": summarise(values, failed, cell),
        "comparisons": comparisons,
        "h1_force": h1,
        "h2_z_motion": h2,
        "h3": h3,
        "h4_trend": {e: m_trend(values, cell, e) for e in ("force_rmse", "z_rmse")},
        "h5_latent": latent_h5(records, a=m_max),
        "task_depends_on_sponge": {
            e: {s: r["mean"] > 0 and r["p_holm"] < 0.05 for s, r in comparisons[f"{e}:oracle_vs_mean_demo"].items()}
            for e in ("force_rmse", "z_rmse")
        },
    }

"""Registration 2's analysis (docs/preregistration2.md, section 3): the positive control as a gate,
failures as their own endpoint, and force/motion comparisons only where both models complete most
playbacks, on the pairs where both completed, so that no verdict rests on ties between failures.

The statistics themselves (paired percentile bootstrap over replicates, Holm, Hedges' g) are
registration 1's (hapticlog.study.registered.statistics); what differs is which values enter them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.study.registered.cells import PRETRAINED, Cell
from hapticlog.study.registered.records import ReplicateRecord
from hapticlog.study.registered.statistics import (
    ENDPOINTS,
    SESOI,
    Failed,
    Paired,
    Values,
    case_table,
    holm,
    holm_alpha,
    paired,
)

F64 = npt.NDArray[np.float64]

COMPLETION = 0.8  # F2: each model completes at least this share of its playbacks in the split
CONTROLS = ("random_encoder", "pca5")


def complete_pairs(va: F64, vb: F64) -> F64:
    """F3: per replicate, the mean over the sponges where both completed of (E_B - E_A); replicates
    with no such sponge are left out. va, vb: (R, n) with NaN at failures."""
    both = ~np.isnan(va) & ~np.isnan(vb)
    keep = both.any(axis=1)
    diff = np.where(both, vb - va, 0.0)
    d: F64 = diff[keep].sum(axis=1) / both[keep].sum(axis=1)
    return d


def _test(d: F64, alpha: float) -> Paired:
    """paired() where there are at least two replicates to resample; otherwise no test (p = 1)."""
    if len(d) < 2:
        return {
            "mean": float(np.mean(d)) if len(d) else math.nan,
            "ci": [math.nan, math.nan],
            "p": 1.0,
            "g": math.nan,
            "n": len(d),
        }
    return paired(d, alpha=alpha)


def compare(
    values: Values, failed: Failed, endpoint: str, a: str, b: str, splits: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """A against B in every split by F1-F3, Holm over the splits for the endpoint and, separately,
    for the failure proportions."""
    d = {s: complete_pairs(values[(endpoint, s, a)], values[(endpoint, s, b)]) for s in splits}
    f = {s: failed[(s, b)].mean(1) - failed[(s, a)].mean(1) for s in splits}  # positive: A fails less
    ps = [_test(d[s], 0.05)["p"] for s in splits]
    fps = [_test(f[s], 0.05)["p"] for s in splits]
    adj, levels, fadj = holm(ps), holm_alpha(ps), holm(fps)
    out: dict[str, dict[str, Any]] = {}
    for j, s in enumerate(splits):
        completed_a = 1.0 - float(failed[(s, a)].mean())
        completed_b = 1.0 - float(failed[(s, b)].mean())
        res = _test(d[s], levels[j])
        fres = _test(f[s], 0.05)
        out[s] = {
            **res,
            "p_holm": adj[j],
            "ci_level": 1 - levels[j],
            "per_replicate": d[s].tolist(),
            "interpretable": bool(completed_a >= COMPLETION and completed_b >= COMPLETION and len(d[s]) >= 2),
            "completed_a": completed_a,
            "completed_b": completed_b,
            "failure_diff": {"mean": fres["mean"], "ci": fres["ci"], "p_holm": fadj[j]},
            "a_fails_more": bool(fadj[j] < 0.05 and fres["mean"] < 0),
        }
    return out


def _beats(r: dict[str, Any]) -> bool:
    return bool(r["interpretable"] and r["p_holm"] < 0.05 and r["mean"] > 0)


def gate(cmp: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The positive control: oracle (A) better than mean_demo (B) in at least 3 of 4 splits."""
    better = [s for s, r in cmp.items() if _beats(r)]
    return {"passed": len(better) >= 3, "splits": better}


def verdict(cmp: dict[str, dict[str, Any]], endpoint: str, gate_passed: bool) -> dict[str, Any]:
    """The decision rule of registration 2 for A (the method) against B on one endpoint."""
    sig = [s for s, r in cmp.items() if _beats(r) and not r["a_fails_more"]]
    below = [s for s, r in cmp.items() if r["interpretable"] and r["ci"][1] < SESOI[endpoint]]
    more_fail = [s for s, r in cmp.items() if r["a_fails_more"]]
    interpretable = [s for s, r in cmp.items() if r["interpretable"]]
    against = sorted(set(below) | set(more_fail))
    if not gate_passed:
        v = "not testable (the positive control failed)"
    elif len(sig) >= 3:
        v = "supported"
    elif len(against) >= 3:
        v = "refuted"
    elif len(interpretable) < 3 and len(more_fail) < 3:
        v = "not testable (failures)"
    else:
        v = "inconclusive"
    return {
        "verdict": v,
        "significant_splits": sig,
        "splits_below_sesoi": below,
        "splits_more_failures": more_fail,
        "interpretable_splits": interpretable,
    }


def h3(
    values: Values, failed: Failed, endpoint: str, a: str, splits: Sequence[str], supported_in: list[str]
) -> dict[str, Any]:
    """A against each fixed projection in every split, Holm over the 8 comparisons; the attribution
    for the splits that supported H1 (H2)."""
    keys = [(b, s) for b in CONTROLS for s in splits]
    d = {(b, s): complete_pairs(values[(endpoint, s, a)], values[(endpoint, s, b)]) for b, s in keys}
    ps = [_test(d[k], 0.05)["p"] for k in keys]
    adj, levels = holm(ps), holm_alpha(ps)
    rows: dict[str, dict[str, Any]] = {}
    for i, (b, s) in enumerate(keys):
        interp = all(1.0 - float(failed[(s, m)].mean()) >= COMPLETION for m in (a, b)) and len(d[(b, s)]) >= 2
        rows[f"{b}/{s}"] = {**_test(d[(b, s)], levels[i]), "p_holm": adj[i], "interpretable": bool(interp)}
    beats = bool(supported_in) and all(_beats(rows[f"{b}/{s}"]) for b in CONTROLS for s in supported_in)
    attribution = (
        "attributable to the learned representation" if beats else "supported, but a fixed projection does as well"
    )
    return {"comparisons": rows, "attribution": attribution if supported_in else None}


def m_trend(values: Values, failed: Failed, cell: Cell, endpoint: str, gate_passed: bool) -> dict[str, Any]:
    """H4 on the (split, sponge) cases where all five pretrained_M completed, and the failure
    proportion's slope on all cases, both against log10 M."""
    logm = np.log10(np.asarray(cell.m_values, dtype=float))
    models = [f"{PRETRAINED}_{m}" for m in cell.m_values]
    # (R, cases, M): every split's test sponges side by side
    v = np.stack([np.concatenate([values[(endpoint, s, m)] for s in cell.splits], axis=1) for m in models], axis=2)
    fail = np.stack([np.concatenate([failed[(s, m)] for s in cell.splits], axis=1) for m in models], axis=2)
    all_ok = ~np.isnan(v).any(axis=2)  # (R, cases)
    keep = all_ok.any(axis=1)
    per_m = np.where(all_ok[..., None], v, 0.0)[keep].sum(axis=1) / all_ok[keep].sum(axis=1)[:, None]

    def slope(rows: F64) -> F64:  # no slope from a single M (hapticlog demo)
        s: F64 = np.round([np.polyfit(logm, row, 1)[0] for row in rows], 9) if len(logm) > 1 else np.zeros(len(rows))
        return s

    slopes, fail_slopes = slope(per_m), slope(fail.mean(axis=1))
    res = _test(np.asarray(slopes), 0.05)
    supported = bool(len(slopes) >= 2 and res["ci"][1] < 0)
    return {
        **res,
        "per_replicate": list(map(float, slopes)),
        "replicates_with_complete_cases": int(keep.sum()),
        "mean_by_m": per_m.mean(0).tolist() if len(per_m) else [],
        "m_values": list(cell.m_values),
        "failure_slope": _test(np.asarray(fail_slopes), 0.05),
        "failure_rate_by_m": fail.mean(axis=(0, 1)).tolist(),
        "supported": supported if gate_passed else None,
    }


def summary(values: Values, failed: Failed) -> dict[str, Any]:
    """Per model and split: failures, and each endpoint's mean over completed playbacks (per
    replicate, then over the replicates that completed any) with its bootstrap interval."""
    out: dict[str, Any] = {}
    for (endpoint, split, model), v in values.items():
        ok = ~np.isnan(v)
        keep = ok.any(axis=1)
        per_rep = np.where(ok, v, 0.0)[keep].sum(axis=1) / ok[keep].sum(axis=1)
        row = out.setdefault(model, {}).setdefault(split, {})
        row[endpoint] = {**_test(per_rep, 0.05), "replicates": int(keep.sum())}
        row["failures"] = int(failed[(split, model)].sum())
        row["cases"] = int(failed[(split, model)].size)
        row["failure_rate"] = float(failed[(split, model)].mean())
    return out


def analyse(records: list[ReplicateRecord], cell: Cell) -> dict[str, Any]:
    values, failed = case_table(records)
    a = f"{PRETRAINED}_{cell.m_max}"
    control = {e: compare(values, failed, e, "oracle", "mean_demo", cell.splits) for e in ("force_rmse", "z_rmse")}
    the_gate = gate(control["force_rmse"])
    comparisons = {
        f"{e}:{a}_vs_{b}": compare(values, failed, e, a, b, cell.splits)
        for e in ENDPOINTS
        for b in ("baseline", "random_encoder", "pca5", "baseline_pool_norm", "mean_demo")
    }
    out: dict[str, Any] = {
        "rule": "registration 2 (docs/preregistration2.md, section 3)",
        "completion_threshold": COMPLETION,
        "positive_control": {"gate": the_gate, "force_rmse": control["force_rmse"], "z_rmse": control["z_rmse"]},
        "summary": summary(values, failed),
        "comparisons": comparisons,
    }
    for key, e in (("h1_force", "force_rmse"), ("h2_z_motion", "z_rmse")):
        h = verdict(comparisons[f"{e}:{a}_vs_baseline"], e, the_gate["passed"])
        supported_in = h["significant_splits"] if h["verdict"] == "supported" else []
        h["h3"] = h3(values, failed, e, a, cell.splits, supported_in)
        out[key] = h
    out["h4_trend"] = {e: m_trend(values, failed, cell, e, the_gate["passed"]) for e in ("force_rmse", "z_rmse")}
    return out

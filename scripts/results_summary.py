"""The figures docs/results.md quotes, printed from a study's results.json (registration 2's rule),
so every number in the report can be checked against the file the run wrote:

    .venv/bin/python scripts/results_summary.py docs/results/results.json

Prints the positive control, the failure counts, H1/H2 per split (completion, interpretable, the
paired difference and its Holm p), H3's descriptive comparisons, H4's slope, H5's probe R^2, the
Table II comparison and the replicate wall times.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SPLITS = ("stiffness_interpolation", "stiffness_extrapolation", "friction_interpolation", "friction_extrapolation")
PAPER = {  # Table II, normal-force RMSE (N): baseline, pre-trained
    "stiffness_interpolation": (12.5, 5.6),
    "stiffness_extrapolation": (25.1, 6.4),
    "friction_interpolation": (9.0, 5.4),
    "friction_extrapolation": (13.2, 4.4),
}
MODELS = (
    "pretrained_10",
    "pretrained_30",
    "pretrained_100",
    "pretrained_300",
    "pretrained_1000",
    "baseline",
    "baseline_pool_norm",
    "random_encoder",
    "pca5",
    "oracle",
    "mean_demo",
    "demonstration",
)


def _ci(c: dict, unit: str = "", scale: float = 1.0, digits: int = 1) -> str:
    lo, hi = (scale * v for v in c["ci"])
    return f"{scale * c['mean']:+.{digits}f}{unit} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def main(path: str) -> None:
    r = json.loads(Path(path).read_text())
    rule = r["rule2"]
    n = len(r["replicates"]) if isinstance(r["replicates"], list) else r["replicates"]
    print(f"# {path}: {n} replicates\n")
    pc = rule["positive_control"]
    print(f"positive control gate passed: {pc['gate']['passed']} (splits {', '.join(pc['gate']['splits'])})")
    for split in SPLITS:
        c = pc["force_rmse"][split]
        print(f"  {split}: d = mean_demo - oracle {_ci(c, ' N')}, Holm p {c['p_holm']:.3g}, n {c['n']}")
    print("\nfailures over the 4 splits:")
    total_models = [0, 0]
    for model in MODELS:
        rows = [rule["summary"][model][s] for s in SPLITS]
        fails, cases = sum(x["failures"] for x in rows), sum(x["cases"] for x in rows)
        if model not in ("oracle", "mean_demo", "demonstration", "random_encoder"):
            total_models[0] += fails
            total_models[1] += cases
        print(f"  {model} {fails}/{cases} ({fails / cases:.2f})")
    print(f"  model playbacks refused (pretrained_*, baselines, pca5): {total_models[0]}/{total_models[1]}")
    for hyp, metric, unit, scale in (("h1_force", "force_rmse", " N", 1.0), ("h2_z_motion", "z_rmse", " mm", 1.0)):
        h = rule[hyp]
        print(
            f"\n{hyp}: verdict {h['verdict']!r}; interpretable {h['interpretable_splits']}; significant {h['significant_splits']}"
        )
        print(
            "  | split | completed A / B | interpretable | d = baseline - pretrained_1000 | p (Holm) | n | failure diff B - A |"
        )
        for split in SPLITS:
            c = rule["comparisons"][f"{metric}:pretrained_1000_vs_baseline"][split]
            print(
                f"  | {split.replace('_', ' ')} | {c['completed_a']:.2f} / {c['completed_b']:.2f} | "
                f"{'yes' if c['interpretable'] else 'no'} | {_ci(c, unit, scale)} | {c['p_holm']:.3f} | {c['n']} | "
                f"{_ci(c['failure_diff'], digits=2)} |"
            )
        for key, c in h["h3"]["comparisons"].items():
            print(f"  h3 {key}: {_ci(c, unit, scale)}, Holm p {c['p_holm']:.3g}, interpretable {c['interpretable']}")
    h4 = rule["h4_trend"]
    for metric in ("force_rmse", "z_rmse"):
        c = h4[metric]
        print(
            f"\nh4 {metric}: slope per decade of M {_ci(c)} over {c['n']} replicates; mean by M {[round(v, 2) for v in c.get('mean_by_m', [])]}"
        )
        if "failure_slope" in c:
            print(f"  failure rate slope per decade of M {_ci(c['failure_slope'], digits=3)}")
    for prop, c in r["h5_latent"].items():
        print(f"h5 {prop}: {c['mean']:+.3f} [{c['ci'][0]:+.3f}, {c['ci'][1]:+.3f}] supported {c['supported']}")
    print(
        "\n| split | paper baseline / pre-trained | baseline (failed) | pretrained_1000 (failed) | oracle | mean_demo | random_encoder |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for split in SPLITS:
        row = [f"{PAPER[split][0]} / {PAPER[split][1]}"]
        for model in ("baseline", "pretrained_1000", "oracle", "mean_demo", "random_encoder"):
            s = rule["summary"][model][split]
            force = s["force_rmse"]["mean"] if s.get("force_rmse") else float("nan")
            row.append(
                f"{force:.1f}"
                + (f" ({s['failures']}/{s['cases']})" if model in ("baseline", "pretrained_1000") else "")
            )
        print(f"| {split.replace('_', ' ')} | " + " | ".join(row) + " |")
    times = r["timing_s"]["per_replicate"]
    totals = [t["total"] for t in times]
    step2 = [t["step2"] for t in times]
    print(
        f"\nreplicate wall time: {sum(totals):.0f} s in all, {min(totals):.0f}-{max(totals):.0f} s each "
        f"(step 2 {min(step2):.0f}-{max(step2):.0f} s), side by side {sorted({t.get('side_by_side') for t in times})}"
    )


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/results/results.json")

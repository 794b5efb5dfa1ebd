"""The pre-registered study's report: its tables (tables.md) from results.json's content, and
`write_all`, which writes them and the figures (hapticlog.study.registered.figures)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hapticlog.study.config import PAPER_FORCE_RMSE
from hapticlog.study.registered.figures import write_figures
from hapticlog.study.registered.results import TITLES, UNITS, Results, cell_models, model_order, registration


def _fmt(x: float | None, spec: str = "+.2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, spec)


def rule2_md(results: Results) -> list[str]:
    """Registration 2's analysis (docs/preregistration2.md): the positive control, failures, verdicts."""
    r2 = results["rule2"]
    models = cell_models(results)
    splits = results["cell"]["splits"]
    m_max = f"pretrained_{max(results['cell']['m_values'])}"
    g = r2["positive_control"]["gate"]
    primary = registration(results) == 2
    lines = [
        f"## Registration 2's rule{' (the verdict of this cell)' if primary else ' (for comparison; not this cell' + chr(39) + 's verdict)'}",
        "",
        "Failures are their own endpoint; a force or motion comparison counts only in a split where both models "
        f"complete at least {100 * r2['completion_threshold']:.0f} % of their playbacks, on the test sponges where "
        "both completed (docs/preregistration2.md, section 3).",
        "",
        _gate_line(g, int(results["replicates"])),
    ]
    for key, title in (("h1_force", "H1 normal-force RMSE"), ("h2_z_motion", "H2 z-motion RMSE")):
        v = r2[key]
        attribution = v["h3"]["attribution"]
        lines.append(
            f"* **{title}** ({m_max} vs baseline): **{v['verdict']}**"
            + (f" ({attribution})" if attribution else "")
            + f"; interpretable in {', '.join(v['interpretable_splits']) or 'no split'}; "
            f"significant in {', '.join(v['significant_splits']) or 'no split'}; "
            f"the pre-trained model fails more often in {', '.join(v['splits_more_failures']) or 'no split'}"
        )
    for e in ("force_rmse", "z_rmse"):
        t = r2["h4_trend"][e]
        verdict = {True: "supported", False: "not supported", None: "not testable"}[t["supported"]]
        lines.append(
            f"* **H4 trend** ({TITLES[e]}, cases where every M completed; {t['replicates_with_complete_cases']} "
            f"replicates): slope {_fmt(t['mean'], '+.3f')} {UNITS[e]}/decade [{_fmt(t['ci'][0], '+.3f')}, "
            f"{_fmt(t['ci'][1], '+.3f')}]: {verdict}; failure rate by M "
            + ", ".join(f"{x:.2f}" for x in t["failure_rate_by_m"])
        )
    lines += [
        "",
        "### Positive control and H1, per split (normal-force RMSE; d = E_B - E_A on complete pairs, positive: A better)",
        "",
        "| A vs B | split | completed A / B | interpretable | replicates | mean d (N) | CI (Holm level) | p (Holm) | failure diff B - A [CI] | A fails more |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    pairs = (
        ("oracle vs mean_demo", r2["positive_control"]["force_rmse"]),
        (f"{m_max} vs baseline", r2["comparisons"][f"force_rmse:{m_max}_vs_baseline"]),
        (f"{m_max} vs random_encoder", r2["comparisons"][f"force_rmse:{m_max}_vs_random_encoder"]),
        (f"{m_max} vs mean_demo", r2["comparisons"][f"force_rmse:{m_max}_vs_mean_demo"]),
    )
    for name, per in pairs:
        for split in splits:
            r = per[split]
            f = r["failure_diff"]
            lines.append(
                f"| {name} | {split} | {r['completed_a']:.2f} / {r['completed_b']:.2f} | {'yes' if r['interpretable'] else 'no'} "
                f"| {r['n']} | {_fmt(r['mean'])} | [{_fmt(r['ci'][0])}, {_fmt(r['ci'][1])}] | {r['p_holm']:.4f} "
                f"| {_fmt(f['mean'])} [{_fmt(f['ci'][0])}, {_fmt(f['ci'][1])}] | {'yes' if r['a_fails_more'] else 'no'} |"
            )
    lines += ["", "### Completed playbacks only: mean endpoint (replicates with any) and failures", ""]
    for split in splits:
        lines += [
            f"**{split}**",
            "",
            "| model | normal-force RMSE (N) | z-motion RMSE (mm) | failures |",
            "| --- | --- | --- | --- |",
        ]
        for m in models:
            row = r2["summary"][m][split]
            cells = [
                f"{_fmt(row[e]['mean'], '.2f')} [{_fmt(row[e]['ci'][0], '.2f')}, {_fmt(row[e]['ci'][1], '.2f')}]"
                for e in ("force_rmse", "z_rmse")
            ]
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {row['failures']}/{row['cases']} |")
        lines.append("")
    return lines


DEMO_MODELS = ("baseline", "baseline_pool_norm", "oracle", "mean_demo", "random_encoder", "pca5", "demonstration")


def _gate_line(g: dict[str, Any], replicates: int) -> str:
    """The positive control's line. With one replicate there is no paired difference to test, so the
    gate cannot pass; that is said as such, not as a failed control (`hapticlog demo` runs one)."""
    head = "* **Positive control first** (oracle vs mean_demo, normal-force RMSE): "
    if replicates < 2:
        return head + (
            "**not testable with 1 replicate** (the rule compares paired differences over 2 or more replicates; "
            "the per-model errors are in the tables)"
        )
    return (
        head
        + f"**{'passes' if g['passed'] else 'fails'}**; the oracle is better in {', '.join(g['splits']) or 'no split'}"
        + ("" if g["passed"] else ": the task as run cannot test the claim, so H1-H4 are not testable")
    )


def demo_md(results: Results) -> str:
    """`hapticlog demo`'s table: per split, the pre-trained model, the baseline, the controls and
    their failures, completed playbacks only (registration 2's reading), with how to read it."""
    r2 = results["rule2"]
    m_max = f"pretrained_{max(results['cell']['m_values'])}"
    lines = []
    for split in results["cell"]["splits"]:
        lines += [
            f"{split}, {results['replicates']} replicate(s): normal-force RMSE of the playback against the "
            "demonstration on each test sponge (N), over completed playbacks only",
            "",
            "| model | what it is | normal-force RMSE (N) | z-motion RMSE (mm) | failed playbacks |",
            "| --- | --- | --- | --- | --- |",
        ]
        roles = {
            m_max: "pre-trained encoder (frozen) + motion decoder: the method",
            "baseline": "encoder + decoder trained on the demonstrations only (the paper's baseline)",
            "baseline_pool_norm": "the baseline with the sim pool's force statistics (a sensitivity model)",
            "oracle": "the true sponge properties instead of an encoder: the positive control",
            "mean_demo": "the mean training demonstration, whatever the sponge",
            "random_encoder": "an untrained encoder (frozen) + decoder",
            "pca5": "PCA-5 of the explorations + decoder",
            "demonstration": "the test sponge's own demonstration, played back: the floor",
        }
        for m in (m_max, *DEMO_MODELS):
            row = r2["summary"][m][split]
            lines.append(
                f"| {m} | {roles[m]} | {_fmt(row['force_rmse']['mean'], '.1f')} | {_fmt(row['z_rmse']['mean'], '.1f')} "
                f"| {row['failures']} of {row['cases']} |"
            )
        lines.append("")
    lines += [
        "How to read it: the oracle should beat the mean demonstration (otherwise the task does not depend on the",
        "sponge enough to test anything); then the pre-trained model is compared with the baseline. A failed",
        "playback (refused by the replay plan check) has no RMSE and is counted, not averaged in. One replicate",
        "decides nothing: the registered study (`./hl experiment`, docs/results.md) runs 20 on four splits.",
    ]
    return "\n".join(lines) + "\n"


def tables_md(results: Results) -> str:
    models = cell_models(results)
    s = results["summary"]
    R, planned = results["replicates"], results["cell"]["replicates"]
    counted = f"{R} of {planned} replicates" if planned >= R else f"{R} replicates; the design asks for {planned}"
    lines = [f"# Results of configuration `{results['cell']['name']}` ({counted})", ""]
    if planned > R:
        lines += [
            f"**Provisional**: {R} of the {planned} replicates the design asks for (pre-registration, Amendment 1).",
            "",
        ]
    if "rule2" in results and registration(results) == 2:
        lines += [
            *rule2_md(results),
            "## Registration 1's rule (failures imputed at the split's worst value), for comparison",
            "",
        ]
    dep = results["task_depends_on_sponge"]
    for e, label in (("force_rmse", "normal-force"), ("z_rmse", "z-motion")):
        better = [s for s, ok in dep[e].items() if ok]
        lines.append(
            f"* **Control first** ({label} RMSE): the oracle beats the mean demonstration in "
            f"{', '.join(better) if better else 'no split'}"
            + ("" if better else ": the task as run does not depend on the sponge enough to test the claim")
        )
    for key, title in (("h1_force", "H1 normal-force RMSE"), ("h2_z_motion", "H2 z-motion RMSE")):
        v = results[key]
        lines.append(
            f"* **{title}**: {v['verdict']}"
            + (f" ({v['attribution']})" if "attribution" in v else "")
            + f"; significant in {', '.join(v['significant_splits']) or 'no split'}"
        )
    for e in ("force_rmse", "z_rmse"):
        t = results["h4_trend"][e]
        lines.append(
            f"* **H4 trend** ({TITLES[e]}): slope {t['mean']:+.3f} {UNITS[e]}/decade of M, 95% CI "
            f"[{t['ci'][0]:+.3f}, {t['ci'][1]:+.3f}]: {'supported' if t['supported'] else 'not supported'}"
        )
    for target, h in results["h5_latent"].items():
        lines.append(
            f"* **H5 probe R^2** ({target}), pre-trained minus baseline: {h['mean']:+.3f} "
            f"[{h['ci'][0]:+.3f}, {h['ci'][1]:+.3f}]: {'supported' if h['supported'] else 'not supported'}"
        )
    lines.append("")
    for split in results["cell"]["splits"]:
        paper = PAPER_FORCE_RMSE.get(split)
        lines += [
            f"## {split}"
            + (f" (paper Table II force RMSE: baseline {paper[0][0]} N, pre-trained {paper[1][0]} N)" if paper else ""),
            "",
            "| model | normal-force RMSE (N) | z-motion RMSE (mm) | xyz-motion RMSE (mm) | failures |",
            "| --- | --- | --- | --- | --- |",
        ]
        for m in models:
            row = s[m][split]
            cells = [f"{row[e]['mean']:.2f} [{row[e]['ci'][0]:.2f}, {row[e]['ci'][1]:.2f}]" for e in UNITS]
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {row['failures']}/{row['cases']} |")
        lines.append("")
    lines += [
        "## Paired comparisons (d = E_B - E_A, positive: A better; Holm over the 4 splits)",
        "",
        "| endpoint: A vs B | split | mean d | CI (Holm level) | p (Holm) | Hedges' g | failure rate A / B |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, per in results["comparisons"].items():
        for split, r in per.items():
            lines.append(
                f"| {key} | {split} | {r['mean']:+.2f} | [{r['ci'][0]:+.2f}, {r['ci'][1]:+.2f}] ({100 * r['ci_level']:.1f}%) "
                f"| {r['p_holm']:.4f} | {r['g']:+.2f} | {r['failure_rate_a']:.2f} / {r['failure_rate_b']:.2f} |"
            )
    lines.append("")
    lines += [
        "## Linear-probe R^2 of lab explorations (mean over replicates)",
        "",
        "| encoder | log k | log mu |",
        "| --- | --- | --- |",
    ]
    per = results["probe_r2_per_replicate"]
    for name in sorted(per[0], key=model_order):
        vals = np.array([rec[name] for rec in per if name in rec])
        lines.append(f"| {name} | {vals[:, 0].mean():.3f} | {vals[:, 1].mean():.3f} |")
    if "rule2" in results and registration(results) != 2:
        lines += ["", *rule2_md(results)]
    return "\n".join(lines) + "\n"


def write_all(results: Results, out: Path, replicates_dir: Path) -> None:
    import matplotlib  # inside the function for start-up time, as in hapticlog.study.registered.figures

    matplotlib.use("Agg")
    (out / "tables.md").write_text(tables_md(results))
    write_figures(results, out, replicates_dir)

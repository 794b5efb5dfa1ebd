"""Tables (tables.md) and figures (PNG) of the pre-registered study, from results.json's content
and the first replicate's profiles (replicates/r00_profiles.npz)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hapticlog.study.config import PAPER_FORCE_RMSE

UNITS = {"force_rmse": "N", "z_rmse": "mm", "xyz_rmse": "mm"}
TITLES = {"force_rmse": "normal-force RMSE", "z_rmse": "z-motion RMSE", "xyz_rmse": "xyz-motion RMSE"}


def _models(results: dict) -> list[str]:
    from hapticlog.study.cells import Cell

    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in results["cell"].items()}
    cell = Cell(**fields)
    return [m for m in cell.models() if m in results["summary"]]


def _model_order(name: str) -> tuple[str, int]:
    """pretrained_10 < pretrained_30 < ... < pretrained_1000: by the number when a name ends in one."""
    stem, _, tail = name.rpartition("_")
    return (stem, int(tail)) if stem and tail.isdigit() else (name, 0)


def _registration(results: dict) -> int:
    return int(results["cell"].get("registration", 1))


def _fmt(x: float, spec: str = "+.2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, spec)


def rule2_md(results: dict) -> list[str]:
    """Registration 2's analysis (docs/preregistration2.md): the positive control, failures, verdicts."""
    r2 = results["rule2"]
    models = _models(results)
    splits = results["cell"]["splits"]
    m_max = f"pretrained_{max(results['cell']['m_values'])}"
    g = r2["positive_control"]["gate"]
    primary = _registration(results) == 2
    lines = [
        f"## Registration 2's rule{' (the verdict of this cell)' if primary else ' (for comparison; not this cell' + chr(39) + 's verdict)'}",
        "",
        "Failures are their own endpoint; a force or motion comparison counts only in a split where both models "
        f"complete at least {100 * r2['completion_threshold']:.0f} % of their playbacks, on the test sponges where "
        "both completed (docs/preregistration2.md, section 3).",
        "",
        f"* **Positive control first** (oracle vs mean_demo, normal-force RMSE): **{'passes' if g['passed'] else 'fails'}**; "
        f"the oracle is better in {', '.join(g['splits']) or 'no split'}"
        + ("" if g["passed"] else ": the task as run cannot test the claim, so H1-H4 are not testable"),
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


DEMO_MODELS = ("baseline", "oracle", "mean_demo", "random_encoder", "pca5", "demonstration")


def demo_md(results: dict) -> str:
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


def tables_md(results: dict) -> str:
    models = _models(results)
    s = results["summary"]
    R, planned = results["replicates"], results["cell"]["replicates"]
    counted = f"{R} of {planned} replicates" if planned >= R else f"{R} replicates; the design asks for {planned}"
    lines = [f"# Results of configuration `{results['cell']['name']}` ({counted})", ""]
    if planned > R:
        lines += [
            f"**Provisional**: {R} of the {planned} replicates the design asks for (pre-registration, Amendment 1).",
            "",
        ]
    if "rule2" in results and _registration(results) == 2:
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
    for name in sorted(per[0], key=_model_order):
        vals = np.array([rec[name] for rec in per if name in rec])
        lines.append(f"| {name} | {vals[:, 0].mean():.3f} | {vals[:, 1].mean():.3f} |")
    if "rule2" in results and _registration(results) != 2:
        lines += ["", *rule2_md(results)]
    return "\n".join(lines) + "\n"


def write_all(results: dict, out: Path, replicates_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    (out / "tables.md").write_text(tables_md(results))
    _endpoints_png(results, out / "endpoints.png")
    _trend_png(results, out / "m_trend.png")
    _failures_png(results, out / "failures.png")
    _probe_png(results, out / "probe_r2.png")
    profiles = replicates_dir / "r00_profiles.npz"
    if profiles.is_file():
        with np.load(profiles) as npz:
            data = {k: npz[k] for k in npz.files}
        _profiles_png(results, data, out / "force_profiles.png")
        _tsne_png(results, data, out / "latent_tsne.png")


def _endpoints_png(results: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    models = _models(results)
    rule2 = "rule2" in results and _registration(results) == 2
    s = results["rule2"]["summary"] if rule2 else results["summary"]
    splits = results["cell"]["splits"]
    fig, axes = plt.subplots(2, len(splits), figsize=(4.5 * len(splits), 8), sharey=True, squeeze=False)
    for row, e in enumerate(("force_rmse", "z_rmse")):
        for col, split in enumerate(splits):
            ax = axes[row, col]
            mean = np.array([s[m][split][e]["mean"] for m in models], dtype=float)
            lo = np.nan_to_num(mean - np.array([s[m][split][e]["ci"][0] for m in models], dtype=float))
            hi = np.nan_to_num(np.array([s[m][split][e]["ci"][1] for m in models], dtype=float) - mean)
            mean = np.nan_to_num(mean)  # no completed playback: no bar (its failures are in failures.png)
            y = np.arange(len(models))
            colors = ["C3" if s[m][split]["failure_rate"] > 0 else "C0" for m in models]
            ax.barh(y, mean, xerr=[lo, hi], color=colors, alpha=0.8)
            if e == "force_rmse" and split in PAPER_FORCE_RMSE:
                ax.axvline(PAPER_FORCE_RMSE[split][0][0], color="k", ls="--", lw=1, label="paper baseline")
                ax.axvline(PAPER_FORCE_RMSE[split][1][0], color="g", ls="--", lw=1, label="paper pre-trained")
            ax.set_yticks(y, models)
            ax.set_title(f"{split}\n{TITLES[e]} ({UNITS[e]})", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"{results['cell']['name']}: mean over {results['replicates']} replicates, 95% bootstrap CI; red: some playbacks failed "
        + ("(completed playbacks only)" if rule2 else "(imputed worst)")
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _trend_png(results: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    s = results["summary"]
    for ax, e in zip(axes, ("force_rmse", "z_rmse"), strict=True):
        t = results["h4_trend"][e]
        ax.plot(t["m_values"], t["mean_by_m"], "o-", label="pre-trained (mean of splits)")
        base = np.mean([s["baseline"][sp][e]["mean"] for sp in results["cell"]["splits"]])
        ax.axhline(base, color="C3", ls="--", label="baseline")
        ax.set_xscale("log")
        ax.set_xlabel("M (sim explorations for step 1)")
        ax.set_ylabel(f"{TITLES[e]} ({UNITS[e]})")
        ax.set_title(f"slope {t['mean']:+.2f} [{t['ci'][0]:+.2f}, {t['ci'][1]:+.2f}] per decade")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _failures_png(results: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    models = _models(results)
    splits = results["cell"]["splits"]
    rate = np.array([[results["summary"][m][sp]["failure_rate"] for sp in splits] for m in models])
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(models) + 1.5))
    im = ax.imshow(rate, vmin=0, vmax=1, cmap="Reds", aspect="auto")
    ax.set_xticks(range(len(splits)), [s.replace("_", "\n") for s in splits], fontsize=8)
    ax.set_yticks(range(len(models)), models)
    for i in range(rate.shape[0]):
        for j in range(rate.shape[1]):
            ax.text(j, i, f"{rate[i, j]:.2f}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, label="failure rate (refused or stopped playbacks, diverged trainings)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _probe_png(results: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    per = results["probe_r2_per_replicate"]
    names = sorted(per[0], key=_model_order)
    fig, ax = plt.subplots(figsize=(10, 4))
    for j, target in enumerate(("log k", "log mu")):
        vals = [np.mean([rec[n][j] for rec in per if n in rec]) for n in names]
        ax.bar(np.arange(len(names)) + 0.4 * j, vals, width=0.4, label=target)
    ax.set_xticks(np.arange(len(names)) + 0.2, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("5-fold CV R^2 (lab explorations)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _profiles_png(results: dict, data: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    m_max = f"pretrained_{max(results['cell']['m_values'])}"
    splits = results["cell"]["splits"]
    fig, axes = plt.subplots(len(splits), 1, figsize=(11, 3 * len(splits)), sharex=True, squeeze=False)
    for ax, split in zip(axes[:, 0], splits, strict=True):
        keys = [k for k in data if k.startswith(f"{split}/")]
        sponge = keys[0].split("/")[-1] if keys else "?"
        for model, style in (
            ("reference", "k-"),
            ("demonstration", "k:"),
            (m_max, "C0-"),
            ("baseline", "C3-"),
            ("mean_demo", "C2-"),
        ):
            key = f"{split}/{model}/{sponge}"
            if key in data:
                ax.plot(np.arange(len(data[key])) / 100, data[key], style, lw=1, label=model)
        ax.set_title(f"{split}: sponge {sponge} (replicate 0)", fontsize=9)
        ax.set_ylabel("fz (N)")
        ax.legend(fontsize=7, ncol=5)
    axes[-1, 0].set_xlabel("wipe time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _tsne_png(results: dict, data: dict, path: Path) -> None:
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    labels = data["labels"]
    m_max = f"pretrained_{max(results['cell']['m_values'])}"
    names = [n for n in (m_max, "baseline", "random_encoder", "pca5") if f"latent/{n}" in data]
    fig, axes = plt.subplots(2, len(names), figsize=(4 * len(names), 7.5), squeeze=False)
    for col, name in enumerate(names):
        z = data[f"latent/{name}"]
        emb = TSNE(2, perplexity=min(30.0, (len(z) - 1) / 3), random_state=0, init="pca").fit_transform(z)
        for row, (j, label) in enumerate(((0, "log k"), (1, "log mu"))):
            ax = axes[row, col]
            sc = ax.scatter(emb[:, 0], emb[:, 1], c=labels[:, j], s=8, cmap="viridis")
            ax.scatter(emb[:12, 0], emb[:12, 1], facecolors="none", edgecolors="r", s=40, label="grid sponges")
            ax.set_title(f"{name}: colour {label}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            fig.colorbar(sc, ax=ax)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("t-SNE of lab explorations' latent means (replicate 0)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

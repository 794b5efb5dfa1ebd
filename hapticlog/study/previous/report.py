"""Tables and figures of an experiment's results (results.json -> Markdown and PNG)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.study.previous.records import Case, Playback

Results = dict[str, Any]  # results.json's content (hapticlog.study.previous.pipeline.run_experiment)


def _variants(split_table: dict[str, Any]) -> list[str]:
    return [k for k in split_table if k != "significance"]


def _fmt(entry: dict[str, Any], digits: int = 1) -> str:
    return f"{entry['mean']:.{digits}f} ± {entry['std']:.{digits}f}"


def _failures(entry: dict[str, Any]) -> str:
    total = entry.get("playbacks")
    of = f" of {total}" if total is not None else ""
    return f"{entry['refused_playbacks']} refused, {entry['force_stopped_playbacks']} stopped{of}"


def markdown_table(results: Results) -> str:
    splits = results["splits"]
    lines = ["# Results", ""]
    cfg = results.get("config", {})
    lines.append(
        f"{len(cfg.get('seeds', []))} seed(s); M in {cfg.get('m_values')}; mean ± std over seeds of the mean over "
        "each split's test sponges. Force RMSE: playback of the generated motion vs playback of the "
        "demonstrated motion on the same sponge (simulation). p: two-sided Wilcoxon signed-rank, "
        "pre-trained (largest M) vs baseline, paired over (seed, test sponge)."
    )
    for metric, title, unit in (
        ("motion_rmse_mm", "Motion RMSE (paper Fig. 4)", "mm"),
        ("normal_force_rmse_n", "Normal-force RMSE on playback (paper Table II)", "N"),
        ("force_rmse_n", "Force-vector RMSE on playback", "N"),
    ):
        lines += ["", f"## {title}, {unit}", ""]
        names = list(splits)
        lines.append("| | " + " | ".join(n.replace("_", " ") for n in names) + " |")
        lines.append("|---" * (len(names) + 1) + "|")
        for variant in _variants(splits[names[0]]):
            cells = [_fmt(splits[n][variant][metric], 2) for n in names]
            lines.append(f"| {variant} | " + " | ".join(cells) + " |")
        sig = [splits[n]["significance"].get(metric) for n in names]
        if all(sig):
            lines.append(
                "| p (best M vs baseline) | "
                + " | ".join(f"{s.get('wilcoxon_p', float('nan')):.2g}" for s in sig)
                + " |"
            )
        if metric == "normal_force_rmse_n":
            paper = results.get("paper_force_rmse", {})
            if paper:
                lines.append(
                    "| paper, baseline (real robot) | "
                    + " | ".join(f"{paper[n][0][0]} ± {paper[n][0][1]}" for n in names)
                    + " |"
                )
                lines.append(
                    "| paper, pre-trained M=1000 | "
                    + " | ".join(f"{paper[n][1][0]} ± {paper[n][1][1]}" for n in names)
                    + " |"
                )
    # The force rows above average only the playbacks that ran: say how many did not.
    names = list(splits)
    lines += [
        "",
        "## Playbacks refused by the plan check or stopped by the force monitor",
        "",
        "Left out of the force RMSE rows above; the pre-registered study counts them as failures.",
        "",
    ]
    lines.append("| | " + " | ".join(n.replace("_", " ") for n in names) + " |")
    lines.append("|---" * (len(names) + 1) + "|")
    for variant in _variants(splits[names[0]]):
        cells = [_failures(splits[n][variant]) for n in names]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    probe = results.get("latent", {}).get("probe", {})
    if probe:
        lines += [
            "",
            "## Latent-space organisation: 5-fold cross-validated linear-probe R²",
            "",
            "| encoder | log stiffness | log lateral friction |",
            "|---|---|---|",
        ]
        for name, r in probe.items():
            lines.append(f"| {name} | {r['log_stiffness_r2']:.3f} | {r['log_lateral_friction_r2']:.3f} |")
    timing = results.get("timing_s")
    if timing:
        lines += [
            "",
            "## Time per stage, s",
            "",
            "| " + " | ".join(timing) + " |",
            "|---" * len(timing) + "|",
            "| " + " | ".join(str(v) for v in timing.values()) + " |",
        ]
    return "\n".join(lines) + "\n"


def _plt() -> ModuleType:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_rmse(results: Results, metric: str, ylabel: str, path: Path, paper: bool = False) -> None:
    plt = _plt()
    splits = results["splits"]
    names = list(splits)
    variants = _variants(splits[names[0]])
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / (len(variants) + (2 if paper else 0))
    colours = ["tab:blue", "#fdd49e", "#fc8d59", "tab:orange", "tab:red"]
    for j, v in enumerate(variants):
        means = [splits[n][v][metric]["mean"] for n in names]
        stds = [splits[n][v][metric]["std"] for n in names]
        ax.bar(
            np.arange(len(names)) + j * width,
            means,
            width,
            yerr=stds,
            capsize=3,
            label=v,
            color=colours[j % len(colours)],
        )
    if paper and results.get("paper_force_rmse"):
        for j, (label, idx, hatch) in enumerate(
            (("paper baseline (real)", 0, "//"), ("paper pre-trained (real)", 1, ".."))
        ):
            vals = [results["paper_force_rmse"][n][idx] for n in names]
            ax.bar(
                np.arange(len(names)) + (len(variants) + j) * width,
                [v[0] for v in vals],
                width,
                yerr=[v[1] for v in vals],
                capsize=3,
                label=label,
                color="white",
                edgecolor="grey",
                hatch=hatch,
            )
    ax.set_xticks(np.arange(len(names)) + width * (len(variants) - 1) / 2)
    ax.set_xticklabels([n.replace("_", "\n") for n in names])
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tsne(results: Results, names: list[str], path: Path, title: str) -> None:
    plt = _plt()
    latent = results["latent"]
    levels = latent["levels"]
    names = [n for n in names if n in latent["tsne"]]
    if not names:
        return
    fig, axes = plt.subplots(1, len(names), figsize=(max(3.2 * len(names), 7.0), 3.6), squeeze=False)
    cmap = {1: "tab:green", 2: "tab:orange", 3: "tab:red"}
    for ax, name in zip(axes[0], names, strict=True):
        xy = np.asarray(latent["tsne"][name])
        for (x, y), (k, f), label in zip(xy, levels, latent["grid"], strict=True):
            ax.scatter(x, y, s=25 + 45 * (k - 1), color=cmap[f], alpha=0.8, edgecolor="k")
            ax.annotate(label, (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
        probe = latent.get("probe", {}).get(name)
        sub = f"\nprobe R² k {probe['log_stiffness_r2']:.2f}, μ {probe['log_lateral_friction_r2']:.2f}" if probe else ""
        ax.set_title(name + sub, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        title + "\nmarker size: stiffness level 1-4; colour: friction level 1 green, 2 orange, 3 red", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_force_profile(
    played: dict[Case, Playback], generated: dict[Case, npt.NDArray[np.float64]], results: Results, path: Path
) -> None:
    """Paper Fig. 5: normal force and z motion on playback for one unseen sponge of the friction
    extrapolation split (low stiffness, high friction: k1-f3), first seed."""
    plt = _plt()
    cfg = results["config"]
    split = "friction_extrapolation" if "friction_extrapolation" in cfg["splits"] else cfg["splits"][0]
    sponge = "k1-f3" if split == "friction_extrapolation" else None
    keys = [
        k
        for k in generated
        if k.split == split and k.seed == cfg["seeds"][0] and (sponge is None or k.sponge == sponge)
    ]
    if not keys:
        return
    sponge = keys[0].sponge
    m = max(cfg["m_values"])
    ref_force, ref_state = played[Case.demonstration(sponge)].frames
    t = np.arange(len(ref_force)) / 100.0
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(t, ref_force[:, 2], "k", lw=1.2, label="demonstrated motion, played back")
    a2.plot(t, 1000 * ref_state[:, 2], "k", lw=1.2)
    for method, mm, colour in (("pretrained", m, "tab:orange"), ("baseline", None, "tab:blue")):
        key = Case(split, method, mm, cfg["seeds"][0], sponge)
        if key in played and played[key].played:
            force, state = played[key].frames
            tt = np.arange(len(force)) / 100.0
            label = f"pre-trained M={m}" if method == "pretrained" else "baseline (no pre-training)"
            a1.plot(tt, force[:, 2], color=colour, lw=1, label=label)
            a2.plot(tt, 1000 * state[:, 2], color=colour, lw=1)
    a1.set_ylabel("normal force fz, N")
    a2.set_ylabel("end-effector z, mm")
    a2.set_xlabel("time in wipe, s")
    a1.legend(fontsize=8)
    a1.set_title(f"unseen sponge {sponge} ({split.replace('_', ' ')}), seed {cfg['seeds'][0]}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(
    results: Results,
    out: Path,
    *,
    played: dict[Case, Playback] | None = None,
    generated: dict[Case, npt.NDArray[np.float64]] | None = None,
) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(markdown_table(results))
    plot_rmse(results, "motion_rmse_mm", "motion RMSE, mm", out / "motion_rmse.png")
    plot_rmse(results, "normal_force_rmse_n", "normal-force RMSE on playback, N", out / "force_rmse.png", paper=True)
    if "latent" in results:
        variants = ["baseline"] + [k for k in results["latent"]["tsne"] if k.startswith("pretrained_M")]
        plot_tsne(
            results, variants, out / "tsne_latent.png", "t-SNE of encoder latents of the 12 grid sponges (paper Fig. 6)"
        )
        plot_tsne(
            results,
            ["pressing_only", "lateral_only"],
            out / "tsne_exploratory_actions.png",
            "t-SNE, encoders pre-trained on one exploratory action (paper Fig. 7)",
        )
    if played is not None and generated is not None:
        plot_force_profile(played, generated, results, out / "force_profile.png")

"""The figures (PNG) of the pre-registered study's report, from results.json's content and the
first replicate's profiles (replicates/r00_profiles.npz); the tables are hapticlog.study.registered.report.
matplotlib and scikit-learn are imported inside the functions for start-up time: nothing else of
the study needs them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.study.config import PAPER_FORCE_RMSE
from hapticlog.study.registered.results import TITLES, UNITS, Results, cell_models, model_order, registration


def write_figures(results: Results, out: Path, replicates_dir: Path) -> None:
    """Every figure into `out`; the force profiles and the t-SNE only when replicate 0's profiles exist."""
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


def _endpoints_png(results: Results, path: Path) -> None:
    import matplotlib.pyplot as plt

    models = cell_models(results)
    rule2 = "rule2" in results and registration(results) == 2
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


def _trend_png(results: Results, path: Path) -> None:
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


def _failures_png(results: Results, path: Path) -> None:
    import matplotlib.pyplot as plt

    models = cell_models(results)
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


def _probe_png(results: Results, path: Path) -> None:
    import matplotlib.pyplot as plt

    per = results["probe_r2_per_replicate"]
    names = sorted(per[0], key=model_order)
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


def _profiles_png(results: Results, data: dict[str, npt.NDArray[np.floating[Any]]], path: Path) -> None:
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


def _tsne_png(results: Results, data: dict[str, npt.NDArray[np.floating[Any]]], path: Path) -> None:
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

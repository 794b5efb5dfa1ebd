"""Stage 5 of the study: force RMSEs and significance tests per case, and the latent-space
analysis (encodings, linear probes, t-SNE) that the report draws."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from hapticlog.episode import EXPLORATION_FRAMES, PRESS_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.replay.metrics import rmse
from hapticlog.sponges import GRID
from hapticlog.study.config import PAPER_FORCE_RMSE
from hapticlog.study.previous.records import Case, Playback, Run

if TYPE_CHECKING:
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.study.config import ExperimentConfig

Floats = npt.NDArray[np.floating[Any]]  # float32 (datasets, encoders) or float64


class MeanStd(TypedDict):
    mean: float
    std: float
    n: int


class Significance(TypedDict):
    pairs: int
    pretrained_better_fraction: float
    wilcoxon_p: NotRequired[float]  # only with two or more pairs that differ


# -- latent space ------------------------------------------------------------------------------


def encode(checkpoint: Path, forces: Floats) -> npt.NDArray[np.float32]:
    """Posterior means (E, latent) of explorations (E, frames, 6) under a checkpoint's encoder."""
    import torch

    from hapticlog.train.checkpoints import load_checkpoint

    policy, pre, _ = load_checkpoint(checkpoint)
    with torch.no_grad():
        batch = pre({"observation.force": torch.from_numpy(np.ascontiguousarray(forces, dtype=np.float32))})
        mu, _ = policy.encode(batch["observation.force"].float())
    z: npt.NDArray[np.float32] = mu.numpy()
    return z


def linear_probe_r2(z: Floats, target: npt.NDArray[np.float64], folds: int = 5) -> float:
    """Cross-validated R^2 of a ridge regression from latents to a property."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import cross_val_score

    scores = cross_val_score(RidgeCV(alphas=np.logspace(-3, 3, 13)), z, target, cv=folds, scoring="r2")
    return float(np.mean(scores))


def tsne_2d(z: Floats, seed: int = 0) -> Floats:
    from sklearn.manifold import TSNE

    perplexity = max(2.0, min(5.0, (len(z) - 1) / 3))
    xy: Floats = TSNE(n_components=2, perplexity=perplexity, random_state=seed, init="pca").fit_transform(z)
    return xy


# -- statistics ---------------------------------------------------------------------------------


def mean_std(values: Sequence[float]) -> MeanStd:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": float("nan"), "std": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0, "n": len(v)}


def compare(pre: list[float], base: list[float]) -> Significance:
    """Pre-trained vs baseline on paired (seed, test sponge) values: Wilcoxon signed-rank
    (two-sided) and the fraction of pairs where pre-training is better."""
    from scipy.stats import wilcoxon

    a, b = np.asarray(pre, dtype=float), np.asarray(base, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)  # a refused playback has no force profile
    a, b = a[keep], b[keep]
    out: Significance = {
        "pairs": len(a),
        "pretrained_better_fraction": float(np.mean(a < b)) if len(a) else float("nan"),
    }
    if len(a) >= 2 and np.any(a != b):
        out["wilcoxon_p"] = float(wilcoxon(a, b).pvalue)
    return out


def _nanmean(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def analyse(
    cfg: ExperimentConfig,
    runs: list[Run],
    generated: dict[Case, npt.NDArray[np.float64]],
    played: dict[Case, Playback],
    grid_names: list[str],
    grid_motion: Floats,
    by_name: dict[str, int],
) -> dict[str, Any]:
    """Per (split, method, M): motion RMSE (generated vs demonstrated, mm), force-profile RMSE on
    playback (normal force and 3-D force, N, vs the demonstration's own playback)."""
    per_case = []
    for key, motion in generated.items():
        n = key.sponge
        ref, gen = played[Case.demonstration(n)], played[key]
        if not ref.played:
            raise HapticlogError(f"the demonstration of {n} could not be played back: {ref.refused}")
        case: dict[str, Any] = {
            "split": key.split,
            "method": key.method,
            "M": key.m,
            "seed": key.seed,
            "sponge": n,
            "motion_rmse_mm": 1000 * rmse(motion, grid_motion[by_name[n]]),
            "completed": bool(gen.completed),
            "refused": gen.refused,
            "played_motion_rmse_mm": float("nan"),
            "normal_force_rmse_n": float("nan"),
            "force_rmse_n": float("nan"),
            "peak_normal_force_n": float("nan"),
        }
        if gen.played:
            (gen_force, gen_state), (ref_force, ref_state) = gen.frames, ref.frames
            case.update(
                {
                    "played_motion_rmse_mm": 1000 * rmse(gen_state, ref_state),
                    "normal_force_rmse_n": rmse(gen_force[:, 2:3], ref_force[:, 2:3]),
                    "force_rmse_n": rmse(gen_force[:, :3], ref_force[:, :3]),
                    "peak_normal_force_n": float(gen.peak_normal_force),
                }
            )
        per_case.append(case)
    table: dict[str, dict[str, Any]] = {}
    for split in cfg.splits:
        table[split] = {}
        variants = [("baseline", None)] + [("pretrained", m) for m in cfg.m_values]
        for method, m in variants:
            rows = [r for r in per_case if r["split"] == split and r["method"] == method and r["M"] == m]
            label = "baseline" if method == "baseline" else f"pretrained_M{m}"
            entry: dict[str, Any] = {}
            for metric in ("motion_rmse_mm", "normal_force_rmse_n", "force_rmse_n", "played_motion_rmse_mm"):
                per_seed = [_nanmean([r[metric] for r in rows if r["seed"] == s]) for s in cfg.seeds]
                entry[metric] = mean_std(per_seed)
            entry["playbacks"] = len(rows)
            entry["refused_playbacks"] = int(sum(bool(r["refused"]) for r in rows))
            entry["force_stopped_playbacks"] = int(sum(not r["completed"] and not r["refused"] for r in rows))
            table[split][label] = entry
        best = f"pretrained_M{max(cfg.m_values)}"
        pair = lambda r: (r["seed"], r["sponge"])  # noqa: E731
        pre = sorted((r for r in per_case if r["split"] == split and r["M"] == max(cfg.m_values)), key=pair)
        base = sorted((r for r in per_case if r["split"] == split and r["method"] == "baseline"), key=pair)
        table[split]["significance"] = {
            metric: compare([r[metric] for r in pre], [r[metric] for r in base])
            for metric in ("motion_rmse_mm", "normal_force_rmse_n")
        }
        table[split]["significance"]["compared"] = f"{best} vs baseline, paired over (seed, test sponge)"
    demo_force = {
        n: {"mean_normal_force_n": float(played[Case.demonstration(n)].frames[0][:, 2].mean())} for n in grid_names
    }
    return {"splits": table, "per_case": per_case, "demo_playback": demo_force, "paper_force_rmse": PAPER_FORCE_RMSE}


def latent_analysis(
    cfg: ExperimentConfig,
    enc_dirs: dict[tuple[int, int], Path],
    action_dirs: dict[str, Path],
    runs: list[Run],
    grid_names: list[str],
    grid_forces: Floats,
    probe_ds: HapticDataset | None,
) -> dict[str, Any]:
    """Latents of the 12 grid sponges (t-SNE, Figs. 6-7) and cross-validated linear probes on the
    held-out labelled probe explorations (R^2 for log stiffness and log lateral friction)."""
    seed0 = cfg.seeds[0]
    encoders = {
        "baseline": next(
            r.model_dir for r in runs if r.method == "baseline" and r.seed == seed0 and r.split == cfg.splits[0]
        )
    }
    if "stiffness_extrapolation" in cfg.splits:  # the paper's Fig. 6a uses this split's baseline
        encoders["baseline"] = next(
            r.model_dir
            for r in runs
            if r.method == "baseline" and r.seed == seed0 and r.split == "stiffness_extrapolation"
        )
    encoders.update({f"pretrained_M{m}": enc_dirs[(m, seed0)] for m in cfg.m_values})
    slices = {name: slice(0, EXPLORATION_FRAMES) for name in encoders}
    for name, d in action_dirs.items():
        encoders[f"{name}_only"] = d
        slices[f"{name}_only"] = (
            slice(0, PRESS_FRAMES) if name == "pressing" else slice(PRESS_FRAMES, EXPLORATION_FRAMES)
        )
    levels = [GRID[n].levels for n in grid_names]
    out: dict[str, Any] = {
        "encoders": {k: str(v) for k, v in encoders.items()},
        "grid": grid_names,
        "levels": levels,
        "tsne": {},
        "probe": {},
    }
    if probe_ds is not None:
        probe_forces = probe_ds.exploration_forces()
        log_k = np.log([s.stiffness for s in probe_ds.sponges])
        log_mu = np.log([s.lateral_friction for s in probe_ds.sponges])
    for name, d in encoders.items():
        z = encode(d, grid_forces[:, slices[name]])
        out["tsne"][name] = tsne_2d(z).tolist()
        if probe_ds is not None:
            zp = encode(d, probe_forces[:, slices[name]])
            out["probe"][name] = {
                "log_stiffness_r2": linear_probe_r2(zp, log_k),
                "log_lateral_friction_r2": linear_probe_r2(zp, log_mu),
            }
    return out

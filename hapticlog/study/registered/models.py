"""The registered study's models (docs/preregistration2.md): step 1 and the frozen controls as
encoders of raw explorations (pretrained_M, the untrained random encoder, PCA-5, the oracle's true
labels), step 2 for every model of every split in batched loops (frozen encoders in one, the joint
baselines in another), and generation of each test sponge's motion. Data, playback, endpoints and
the replicate record are hapticlog.study.registered.replicate's."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from hapticlog.sponges import GRID
from hapticlog.study.config import split_sponges
from hapticlog.study.registered.cells import PRETRAINED, Cell
from hapticlog.train.inference import MotionModel

if TYPE_CHECKING:
    import torch

    from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy

GRID_NAMES = list(GRID)
FIXED_LOGVAR = -30.0  # a fixed projection's "posterior": std 3e-7, so sampling z changes nothing

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
Floats = npt.NDArray[np.floating[Any]]  # float32 or float64
Stats = dict[str, dict[str, "torch.Tensor"]]  # the plugin's compute_stats: key -> {"min", "max"}
# raw explorations (E, 400, 6) -> (mu, logvar) side by side (E, 2L); Encoder.posterior makes it float32
PosteriorFn = Callable[[F32], Floats]
Pre = Callable[[dict[str, Any]], dict[str, Any]]  # the plugin's pre-processor pipeline, called on a batch


class LabData(TypedDict):
    """A replicate's lab recordings (hapticlog.study.registered.replicate.lab_data)."""

    grid_force: F32  # (12, 400, 6) the grid sponges' explorations
    demo_state: F64  # (12, 2000, 3) their demonstrations' measured wipe, m
    demo_force: F64  # (12, 2000, 6)
    grid_labels: F64  # (12, 2) log k, log mu
    probe_force: F32  # (P, 400, 6) random sponges' explorations
    probe_labels: F64  # (P, 2)


class DecoderJob(TypedDict):
    """One model of step 2: its training pairs, test inputs and seed (see train_decoders)."""

    split: str
    model: str
    x: F32  # (N, 2L) posteriors of a frozen encoder, or (N, 2400) scaled explorations (joint)
    y: F32  # (N, 6000) scaled motions
    test: list[str]  # the split's test sponges
    stats: Stats
    seed: int
    z_test: NotRequired[F32]  # frozen: the test sponges' latent means
    x_test: NotRequired[F32]  # joint: the test sponges' raw explorations


# -- encoders: step 1 and the frozen controls ------------------------------------------------------


class Encoder:
    """What a frozen encoder gives step 2: (mu, logvar) of raw explorations, and its statistics."""

    def __init__(self, name: str, posterior_fn: PosteriorFn, force_stats: Stats | None) -> None:
        self.name = name
        self._fn = posterior_fn
        self.force_stats = force_stats

    def posterior(self, forces: npt.ArrayLike) -> F32:
        return np.asarray(self._fn(np.asarray(forces, np.float32)), np.float32)


def policy_config(cell: Cell, **extra: Any) -> HapticLfdConfig:
    import lerobot_policy_haptic_lfd as plugin

    fields = {**plugin.architecture_fields(cell.architecture), "hidden_dim": cell.hidden_dim}
    return plugin.HapticLfdConfig(device="cpu", lfd_epochs=cell.lfd_epochs, **fields, **extra)


def scaled_forces(config: HapticLfdConfig, stats: Stats, forces: npt.ArrayLike) -> F32:
    """Explorations through the plugin's own pre-processor (low-pass, min-max to [0, 0.9])."""
    from hapticlog.train.api import scale_batch

    x: F32 = scale_batch(_pre(config, stats), np.asarray(forces, np.float32))[0].numpy()
    return x


def build_encoders(cell: Cell, subsets: dict[int, F32], seeds: dict[str, int], workdir: Path) -> dict[str, Encoder]:
    """pretrained_M for every M (step 1 on the replicate's M explorations), the untrained random
    encoder and PCA-5 (both with the M_max set's statistics). The oracle needs labels, not
    explorations: see `oracle_posterior`."""
    from sklearn.decomposition import PCA

    import lerobot_policy_haptic_lfd as plugin
    from hapticlog.train.api import pretrain_batched
    from hapticlog.train.core import init_policies

    config = policy_config(cell)
    over = {**plugin.architecture_fields(cell.architecture), "hidden_dim": cell.hidden_dim}
    encoders: dict[str, Encoder] = {}
    for j, m in enumerate(cell.m_values):
        path = workdir / f"pretrain_M{m}"
        pretrain_batched(
            [subsets[m]],
            [path],
            [seeds["init"] + j],
            epochs=cell.pretrain_epochs_for(m),
            batch_size=cell.pretrain_batch_size,
            config_overrides=over,
            progress=False,
        )
        model = MotionModel.load(path)
        stats = plugin.compute_stats(model.policy.config, forces=subsets[m])  # what its `pre` scales with
        encoders[f"{PRETRAINED}_{m}"] = Encoder(f"{PRETRAINED}_{m}", model.posterior, stats)
    big = subsets[cell.m_max]
    stats = plugin.compute_stats(config, forces=big)
    untrained = init_policies(config, [seeds["init"] + 101])[0].eval()
    encoders["random_encoder"] = Encoder("random_encoder", MotionModel.from_policy(untrained, stats).posterior, stats)
    # whiten: unit-variance components, the scale of a VAE latent under its N(0, I) prior
    pca = PCA(n_components=config.latent_dim, whiten=True, random_state=0).fit(scaled_forces(config, stats, big))

    def pca_posterior(forces: F32) -> Floats:
        mu = pca.transform(scaled_forces(config, stats, forces))
        out: Floats = np.concatenate([mu, np.full_like(mu, FIXED_LOGVAR)], -1)
        return out

    encoders["pca5"] = Encoder("pca5", pca_posterior, stats)
    return encoders


def oracle_posterior(labels: F64, train_labels: F64, latent: int) -> F32:
    """The true (log k, log mu), standardised on the split's training sponges, zero-padded to the
    latent size, as a fixed posterior."""
    mu = (labels - train_labels.mean(0)) / train_labels.std(0)
    mu = np.concatenate([mu, np.zeros((len(mu), latent - mu.shape[1]))], -1)
    posterior: F32 = np.concatenate([mu, np.full_like(mu, FIXED_LOGVAR)], -1).astype(np.float32)
    return posterior


# -- step 2 and generation -------------------------------------------------------------------------


def train_decoders(
    config: HapticLfdConfig, jobs: list[DecoderJob], joint: bool
) -> tuple[list[HapticLfdPolicy | None], set[int]]:
    """Train the jobs' motion decoders in one batched loop (each job: x (N, 2400) scaled
    explorations or posterior (N, 2L), y (N, 6000) scaled motions, seed). A model whose loss becomes
    non-finite is a failure: it is dropped and the rest retrained without it."""
    import torch

    from hapticlog.train.core import DivergedError, init_policies, lfd_core

    failed: set[int] = set()
    while True:
        live = [i for i in range(len(jobs)) if i not in failed]
        if not live:
            return [None] * len(jobs), failed
        n = max(len(jobs[i]["y"]) for i in live)
        K = len(live)
        width = config.exploration_dim if joint else 2 * config.latent_dim
        x = torch.zeros(K, n, width)
        y = torch.zeros(K, n, config.motion_dim)
        w = torch.zeros(K, n)
        for k, i in enumerate(live):
            rows = len(jobs[i]["y"])
            x[k, :rows] = torch.from_numpy(jobs[i]["x"])
            y[k, :rows] = torch.from_numpy(jobs[i]["y"])
            w[k, :rows] = 1.0
        seeds = [jobs[i]["seed"] for i in live]
        policies = init_policies(config, seeds)
        try:
            lfd_core(
                config,
                policies,
                x,
                y,
                w,
                seeds,
                config.lfd_epochs,
                config.lfd_lr,
                joint,
                False,
                posteriors=None if joint else x,
            )
        except DivergedError as err:
            failed.add(live[err.model_index])
            continue
        out: list[HapticLfdPolicy | None] = [None] * len(jobs)
        for k, i in enumerate(live):
            out[i] = policies[k].eval()
        return out, failed


def scaled_motion(config: HapticLfdConfig, stats: Stats, forces: npt.ArrayLike, motion: npt.ArrayLike) -> F32:
    """Motions (N, 2000, 3) in metres scaled by the plugin's pre-processor, as step 2 sees them."""
    from hapticlog.train.api import scale_batch

    f32 = np.float32
    y: F32 = scale_batch(_pre(config, stats), np.asarray(forces, f32), np.asarray(motion, f32))[1].numpy()
    return y


def generate_all(
    cell: Cell, encoders: dict[str, Encoder], lab: LabData, seeds: dict[str, int]
) -> tuple[dict[tuple[str, str, str], F64], dict[tuple[str, str], str], dict[tuple[str, str], Floats]]:
    """Every model's generated motion on every test sponge of every split, the failures of
    training, and the trained joint encoders' latent means of the lab explorations (grid, then
    probe): ({(split, model, sponge): motion (2000, 3)}, {(split, model): reason},
    {(split, model): z})."""
    import lerobot_policy_haptic_lfd as plugin

    config = policy_config(cell)
    L = config.latent_dim
    motions: dict[tuple[str, str, str], F64] = {}
    failures: dict[tuple[str, str], str] = {}
    joint_latents: dict[tuple[str, str], Floats] = {}
    all_lab = np.concatenate([lab["grid_force"], lab["probe_force"]])
    index = {n: i for i, n in enumerate(GRID_NAMES)}
    frozen_jobs: list[DecoderJob] = []
    joint_jobs: list[DecoderJob] = []
    for s_i, split in enumerate(cell.splits):
        train, test = split_sponges(split)
        tr, te = [index[n] for n in train], [index[n] for n in test]
        demo_stats = plugin.compute_stats(config, forces=lab["grid_force"][tr], motion=lab["demo_state"][tr])
        mstats = {k: v for k, v in demo_stats.items() if k != "observation.force"}
        y = scaled_motion(config, demo_stats, lab["grid_force"][tr], lab["demo_state"][tr])
        for e_i, (name, enc) in enumerate(encoders.items()):
            post = enc.posterior(lab["grid_force"])
            frozen_jobs.append(
                {
                    "split": split,
                    "model": name,
                    "x": post[tr],
                    "y": y,
                    "z_test": post[te, :L],
                    "test": test,
                    "stats": mstats,
                    "seed": seeds["init"] + 1000 * (s_i + 1) + e_i,
                }
            )
        oracle = oracle_posterior(lab["grid_labels"], lab["grid_labels"][tr], L)
        frozen_jobs.append(
            {
                "split": split,
                "model": "oracle",
                "x": oracle[tr],
                "y": y,
                "z_test": oracle[te, :L],
                "test": test,
                "stats": mstats,
                "seed": seeds["init"] + 1000 * (s_i + 1) + 99,
            }
        )
        pool_stats = encoders[f"{PRETRAINED}_{cell.m_max}"].force_stats or {}
        pool_force = {"observation.force": pool_stats["observation.force"]}
        for j_i, (name, stats) in enumerate(
            (("baseline", demo_stats), ("baseline_pool_norm", {**pool_force, **mstats}))
        ):
            joint_jobs.append(
                {
                    "split": split,
                    "model": name,
                    "x": scaled_forces(config, stats, lab["grid_force"][tr]),
                    "y": y,
                    "x_test": lab["grid_force"][te],
                    "test": test,
                    "stats": stats,
                    "seed": seeds["init"] + 1000 * (s_i + 1) + 50 + j_i,
                }
            )
        mean = lab["demo_state"][tr].mean(0)
        for n in test:
            motions[(split, "mean_demo", n)] = mean
            motions[(split, "demonstration", n)] = lab["demo_state"][index[n]]
    for jobs, joint in ((frozen_jobs, False), (joint_jobs, True)):
        policies, failed = train_decoders(config, jobs, joint)
        for i, job in enumerate(jobs):
            policy = policies[i]
            if i in failed or policy is None:  # None only for a failed job
                failures[(job["split"], job["model"])] = "training diverged (non-finite loss)"
                continue
            model = MotionModel.from_policy(policy, job["stats"])  # processors built once per model
            if joint:
                z = model.posterior(np.asarray(job["x_test"], np.float32))[:, :L]
                joint_latents[(job["split"], job["model"])] = model.posterior(all_lab)[:, :L]
            else:
                z = job["z_test"]
            for n, motion in zip(job["test"], model.decode(z), strict=True):
                motions[(job["split"], job["model"], n)] = motion
    return motions, failures, joint_latents


def _pre(config: HapticLfdConfig, stats: Stats) -> Pre:
    import lerobot_policy_haptic_lfd as plugin

    pre: Pre = plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=stats)[0]
    return pre

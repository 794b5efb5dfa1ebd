"""Training of the haptic_lfd policy: step 1 (VAE pre-training on explorations), step 2 (motion
decoder on a few demonstrations, frozen encoder) and the no-pre-training baseline (encoder and
motion decoder trained jointly on the demonstrations).

Public API:
    pretrain(forces, out_dir, epochs=None, seed=0, ...) -> Path
    pretrain_batched(forces_list, out_dirs, seeds, ...) -> list[Path]
    train_lfd(encoder_dir | None, demo_forces, demo_motion, out_dir, epochs=None, seed=0, ...) -> Path
    train_lfd_batched(encoder_dirs, demo_forces_list, demo_motion_list, out_dirs, seeds, ...) -> list[Path]
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from torch import Tensor

    from lerobot_policy_haptic_lfd import HapticLfdPolicy
    from lerobot_policy_haptic_lfd.processor_haptic_lfd import PostPipeline, PrePipeline
from hapticlog.train.checkpoints import (
    as_forces,
    as_motion,
    call_plugin,
    check_output_folders,
    config_fields,
    config_kwargs,
    load_checkpoint,
    load_plugin,
    minmax_step,
    save_checkpoint,
)
from hapticlog.train.core import init_policies, lfd_core, pretrain_core, torch_threads


@overload
def scale_batch(pre: PrePipeline, forces: npt.NDArray[np.float32], motion: None = None) -> tuple[Tensor, None]: ...
@overload
def scale_batch(
    pre: PrePipeline, forces: npt.NDArray[np.float32], motion: npt.NDArray[np.float32]
) -> tuple[Tensor, Tensor]: ...
def scale_batch(
    pre: PrePipeline, forces: npt.NDArray[np.float32], motion: npt.NDArray[np.float32] | None = None
) -> tuple[Tensor, Tensor | None]:
    """Raw explorations (and motions) through a haptic_lfd pre-processor: the scaled wrench
    (N, 2400) and motion (N, 6000) as float32 tensors (motion None when not given)."""
    import torch

    batch = {"observation.force": torch.from_numpy(np.ascontiguousarray(forces))}
    if motion is not None:
        batch["action"] = torch.from_numpy(np.ascontiguousarray(motion))
    out = pre(batch)
    f = out["observation.force"].reshape(len(forces), -1).float()
    m = out["action"].reshape(len(motion), -1).float() if motion is not None else None
    return f, m


# ------------------------------------------------------------------------------------------------
# Step 1
# ------------------------------------------------------------------------------------------------
def pretrain(
    forces: npt.NDArray[np.floating[Any]],
    out_dir: str | Path,
    epochs: int | None = None,
    seed: int = 0,
    *,
    batch_size: int | None = None,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    overwrite: bool = True,
) -> Path:
    """Step 1: train the haptic VAE on raw exploration wrenches (M, 400, 6) in N / N·m and save a
    checkpoint folder (stage "pretrain") at out_dir. Defaults: the paper's 200 epochs, lr 1e-4.
    out_dir must be new, empty or (with overwrite) a hapticlog checkpoint; see check_output_folder."""
    return pretrain_batched(
        [forces],
        [out_dir],
        [seed],
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        config_overrides=config_overrides,
        progress=progress,
        overwrite=overwrite,
    )[0]


# A training seed seeds torch's generator (torch.manual_seed takes at most 2^64 - 1) and numpy's
# SeedSequence (no negatives): one range for both, checked before any work.
MAX_SEED = 2**64 - 1


def check_seeds(seeds: Sequence[int]) -> None:
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 0 <= int(s) <= MAX_SEED:
            raise HapticlogError(f"--seed {s} is out of range: a training seed is a whole number in [0, 2^64 - 1]")


def pretrain_batched(
    forces_list: Sequence[npt.NDArray[np.floating[Any]]],
    out_dirs: Sequence[str | Path],
    seeds: Sequence[int],
    *,
    epochs: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    threads: int | None = 1,
    overwrite: bool = True,
) -> list[Path]:
    """K independent pre-trainings (one per forces array / out_dir / seed) in as few batched loops
    as possible: models whose datasets have the same number of explorations train together."""
    import torch

    plugin = load_plugin()
    if not (len(forces_list) == len(out_dirs) == len(seeds)) or not seeds:
        raise HapticlogError("pretrain_batched needs as many force arrays, output folders and seeds")
    check_seeds(seeds)
    check_output_folders(out_dirs, overwrite)
    config = call_plugin(lambda: plugin.HapticLfdConfig(device="cpu", **(config_overrides or {})))
    epochs = config.pretrain_epochs if epochs is None else int(epochs)
    batch_size = config.pretrain_batch_size if batch_size is None else int(batch_size)
    lr = config.pretrain_lr if lr is None else float(lr)
    if epochs < 1 or batch_size < 1:
        raise HapticlogError("epochs and batch size must be at least 1")
    config.pretrain_epochs, config.pretrain_batch_size, config.pretrain_lr = epochs, batch_size, lr
    config.stage = "pretrain"
    forces_list = [as_forces(f, config) for f in forces_list]

    stats, scaled = [], []
    for f in forces_list:
        st = call_plugin(plugin.compute_stats, config, forces=f)
        pre, _ = plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=st)
        stats.append(st)
        scaled.append(call_plugin(scale_batch, pre, f)[0])

    groups: dict[int, list[int]] = {}
    for k, f in enumerate(forces_list):
        groups.setdefault(len(f), []).append(k)
    out: list[Path | None] = [None] * len(seeds)
    for idx in groups.values():
        x = torch.stack([scaled[k] for k in idx])
        with torch_threads(threads):
            res = pretrain_core(config, x, [seeds[k] for k in idx], epochs, batch_size, lr, progress)
        for j, k in enumerate(idx):
            hist = {
                "stage": "pretrain",
                "seed": int(seeds[k]),
                "epochs": epochs,
                "batch_size": batch_size,
                "lr": lr,
                "explorations": len(forces_list[k]),
                "train_seconds_batch": res.seconds,
                "models_in_batch": len(idx),
            }
            losses = {
                "loss": res.history[:, j],
                "reconstruction": res.parts["reconstruction"][:, j],
                "kl": res.parts["kl"][:, j],
            }
            out[k] = save_checkpoint(res.policies[j], stats[k], Path(out_dirs[k]), hist, losses, overwrite)
    return [p for p in out if p is not None]


# ------------------------------------------------------------------------------------------------
# Step 2
# ------------------------------------------------------------------------------------------------
def train_lfd(
    encoder_dir: str | Path | None,
    demo_forces: npt.NDArray[np.floating[Any]],
    demo_motion: npt.NDArray[np.floating[Any]],
    out_dir: str | Path,
    epochs: int | None = None,
    seed: int = 0,
    *,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    overwrite: bool = True,
) -> Path:
    """Step 2: with encoder_dir, load that pre-trained checkpoint, freeze its encoder and train
    the motion decoder on the demonstrations (raw wrench (N, 400, 6), motion (N, 2000, 3) in m);
    with encoder_dir=None, the no-pre-training baseline trains encoder and motion decoder jointly
    on the demonstrations only. Saves a checkpoint folder at out_dir."""
    return train_lfd_batched(
        [encoder_dir],
        [demo_forces],
        [demo_motion],
        [out_dir],
        [seed],
        epochs=epochs,
        lr=lr,
        config_overrides=config_overrides,
        progress=progress,
        overwrite=overwrite,
    )[0]


@overload
def train_lfd_batched(
    encoder_dirs: Sequence[str | Path | None],
    demo_forces_list: Sequence[npt.NDArray[np.floating[Any]]],
    demo_motion_list: Sequence[npt.NDArray[np.floating[Any]]],
    out_dirs: Sequence[str | Path] | None,
    seeds: Sequence[int],
    *,
    epochs: int | None = None,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    save: Literal[True] = True,
    threads: int | None = 1,
    overwrite: bool = True,
) -> list[Path]: ...


@overload
def train_lfd_batched(
    encoder_dirs: Sequence[str | Path | None],
    demo_forces_list: Sequence[npt.NDArray[np.floating[Any]]],
    demo_motion_list: Sequence[npt.NDArray[np.floating[Any]]],
    out_dirs: Sequence[str | Path] | None,
    seeds: Sequence[int],
    *,
    epochs: int | None = None,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    save: Literal[False],
    threads: int | None = 1,
    overwrite: bool = True,
) -> list[HapticLfdPolicy]: ...


def train_lfd_batched(
    encoder_dirs: Sequence[str | Path | None],
    demo_forces_list: Sequence[npt.NDArray[np.floating[Any]]],
    demo_motion_list: Sequence[npt.NDArray[np.floating[Any]]],
    out_dirs: Sequence[str | Path] | None,
    seeds: Sequence[int],
    *,
    epochs: int | None = None,
    lr: float | None = None,
    config_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    save: bool = True,
    threads: int | None = 1,
    overwrite: bool = True,
) -> list[Path] | list[HapticLfdPolicy]:
    """K independent step-2 trainings in one loop (model k: encoder_dirs[k], its demonstrations,
    seeds[k]). Either every encoder_dir is a checkpoint (frozen encoders) or every one is None (the
    joint baseline). Demonstration counts may differ: shorter sets are padded and masked out of
    the loss. Returns the saved folders, or the policies themselves when save=False."""
    import torch

    plugin = load_plugin()
    K = len(seeds)
    if not K or not (len(encoder_dirs) == len(demo_forces_list) == len(demo_motion_list) == K):
        raise HapticlogError("train_lfd_batched needs as many encoders, demo sets and seeds")
    check_seeds(seeds)
    if out_dirs is not None and len(out_dirs) != K:
        raise HapticlogError("train_lfd_batched needs one output folder per model")
    if save:
        if out_dirs is None:
            raise HapticlogError("train_lfd_batched needs output folders to save into (or save=False)")
        check_output_folders(out_dirs, overwrite, inputs=encoder_dirs)
    joint_flags = {d is None for d in encoder_dirs}
    if len(joint_flags) != 1:
        raise HapticlogError("train_lfd_batched cannot mix pre-trained encoders and the no-pretrain baseline")
    joint = joint_flags.pop()

    policies, stats, base_configs = [], [], []
    if joint:
        config = call_plugin(lambda: plugin.HapticLfdConfig(device="cpu", **(config_overrides or {})))
        policies = init_policies(config, seeds)
        base_configs = [config] * K
    else:
        cache: dict[str, tuple[HapticLfdPolicy, PrePipeline, PostPipeline]] = {}
        checkpoints = [d for d in encoder_dirs if d is not None]  # all of them: not joint
        for k, d in enumerate(checkpoints):
            key = str(Path(d).resolve())
            if key not in cache:
                cache[key] = load_checkpoint(d)
            enc, enc_pre, _ = cache[key]
            if enc.config.stage not in ("pretrain", "lfd"):
                raise HapticlogError(f"{d} is a {enc.config.stage!r} checkpoint, not a pre-trained haptic encoder")
            fields = {**config_kwargs(enc.config), **(config_overrides or {}), "device": "cpu"}
            cfg = call_plugin(plugin.HapticLfdConfig, **fields)
            # Same initial motion decoder as a fresh model with this seed; pre-trained encoder
            # and haptic decoder copied bit for bit.
            p = init_policies(cfg, [seeds[k]])[0]
            with torch.no_grad():
                for layer in ("encoder", "haptic_decoder"):
                    getattr(p, layer).load_state_dict(getattr(enc, layer).state_dict())
            mm = minmax_step(enc_pre)
            stats.append({"observation.force": {"min": mm.force_min.clone(), "max": mm.force_max.clone()}})
            policies.append(p)
            base_configs.append(cfg)
        config = base_configs[0]
        for cfg in base_configs[1:]:
            if config_fields(cfg) != config_fields(config):
                raise HapticlogError("batched step-2 models must share one architecture and training config")

    epochs = config.lfd_epochs if epochs is None else int(epochs)
    lr = config.lfd_lr if lr is None else float(lr)
    if epochs < 1:
        raise HapticlogError("epochs must be at least 1")

    xs: list[Tensor] = []
    ys: list[Tensor] = []
    ns: list[int] = []
    for k in range(K):
        f = as_forces(demo_forces_list[k], config, "demonstration exploration wrench")
        m = as_motion(demo_motion_list[k], config, len(f))
        if joint:
            st = call_plugin(plugin.compute_stats, config, forces=f, motion=m)
            stats.append(st)
        else:
            st = stats[k]
            st.update(call_plugin(plugin.compute_stats, config, motion=m))
        pre, _ = plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=st)
        x, y = call_plugin(scale_batch, pre, f, m)
        xs.append(x)
        ys.append(y)
        ns.append(len(f))
    n_max = max(ns)
    x = torch.zeros(K, n_max, config.exploration_dim)
    y = torch.zeros(K, n_max, config.motion_dim)
    w = torch.zeros(K, n_max)
    for k in range(K):
        x[k, : ns[k]], y[k, : ns[k]], w[k, : ns[k]] = xs[k], ys[k], 1.0

    with torch_threads(threads):
        res = lfd_core(config, policies, x, y, w, seeds, epochs, lr, joint, progress)
    stage = "joint" if joint else "lfd"
    for p in policies:
        p.config.stage = stage
        p.config.lfd_epochs, p.config.lfd_lr = epochs, lr
        p.eval()
    if not save:
        return policies
    assert out_dirs is not None  # refused above when saving
    out = []
    for k, p in enumerate(policies):
        hist = {
            "stage": stage,
            "seed": int(seeds[k]),
            "epochs": epochs,
            "lr": lr,
            "demonstrations": ns[k],
            "encoder_dir": None if joint else str(encoder_dirs[k]),
            "train_seconds_batch": res.seconds,
            "models_in_batch": K,
        }
        out.append(save_checkpoint(p, stats[k], Path(out_dirs[k]), hist, {"motion_mse": res.history[:, k]}, overwrite))
    return out

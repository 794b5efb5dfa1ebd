"""Training's inputs and outputs: the forces and motions checked (one HapticlogError line each),
output folders checked before any work, checkpoints loaded and verified, and saved atomically
with their loss history and curve (docs/policy.md)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hapticlog.dataset.files import (
    fsync_dir as _fsync,  # opens read-only and fsyncs: files too
)
from hapticlog.dataset.files import refuse_inside_dataset
from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from torch import Tensor

    from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy
    from lerobot_policy_haptic_lfd.processor_haptic_lfd import HapticMinMaxScaleStep, PostPipeline, PrePipeline


LOSS_HISTORY_FILE = "loss_history.json"
LOSS_CURVE_FILE = "loss_curve.png"


# ------------------------------------------------------------------------------------------------
# Input checks (HapticlogError with one sentence)
# ------------------------------------------------------------------------------------------------
def load_plugin() -> ModuleType:
    import lerobot_policy_haptic_lfd as plugin

    return plugin


def as_forces(forces: Any, config: HapticLfdConfig, what: str = "exploration wrench") -> npt.NDArray[np.float32]:
    if np.ndim(forces) != 3:  # training takes episode batches only, never one bare episode
        raise HapticlogError(
            f"{what} must have shape (episodes, {config.exploration_frames}, "
            f"{config.force_channels}), got {np.shape(forces)}"
        )
    checked: npt.NDArray[Any] = call_plugin(lambda: load_plugin().check_exploration(forces, config, what))
    return checked.astype(np.float32, copy=False)


def as_motion(motion: Any, config: HapticLfdConfig, n: int) -> npt.NDArray[np.float32]:
    if np.ndim(motion) != 3:
        raise HapticlogError(
            f"demonstrated motion must have shape (episodes, {config.motion_frames}, "
            f"{config.motion_channels}), got {np.shape(motion)}"
        )
    m: npt.NDArray[Any] = call_plugin(lambda: load_plugin().check_motion(motion, config, "demonstrated motion"))
    if m.shape[0] != n:
        raise HapticlogError(f"{n} demonstration explorations but {m.shape[0]} demonstrated motions")
    return m.astype(np.float32, copy=False)


def load_checkpoint(path: str | Path) -> tuple[HapticLfdPolicy, PrePipeline, PostPipeline]:
    """(policy, preprocessor, postprocessor) of a haptic_lfd checkpoint folder, on CPU, eval mode.
    The folder is verified first and nothing in it is executed (the plugin's load_checkpoint:
    allow-listed processor steps only, safetensors and JSON only); any defect is one
    HapticlogError."""
    plugin = load_plugin()
    path = Path(path)
    if not path.is_dir():
        raise HapticlogError(f"policy checkpoint {path} does not exist")
    # LeRobot's from_pretrained print()s "Loading weights from local directory" every time.
    with contextlib.redirect_stdout(io.StringIO()):
        policy, pre, post = call_plugin(lambda: plugin.load_checkpoint(path))
    policy.to("cpu").eval()
    return policy, pre, post


def minmax_step(pipeline: PrePipeline) -> HapticMinMaxScaleStep:
    plugin = load_plugin()
    from lerobot_policy_haptic_lfd.processor_haptic_lfd import HapticMinMaxScaleStep

    del plugin
    for step in pipeline.steps:
        if isinstance(step, HapticMinMaxScaleStep):
            return step
    raise HapticlogError("checkpoint pre-processor has no haptic_lfd min-max step")


# ------------------------------------------------------------------------------------------------
# Saving
# ------------------------------------------------------------------------------------------------
# Everything a saved checkpoint folder holds; a folder with anything else in it is not replaced.
CHECKPOINT_FILES = frozenset(
    {
        "config.json",
        "model.safetensors",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "policy_preprocessor_step_1_haptic_lfd_minmax.safetensors",
        "policy_postprocessor_step_0_haptic_lfd_motion_unscale.safetensors",
        LOSS_HISTORY_FILE,
        LOSS_CURVE_FILE,
        "README.md",
        "train_config.json",  # hub-ready: what push_to_hub adds (lerobot_policy_haptic_lfd.hub_haptic_lfd)
    }
)


def check_output_folder(out_dir: str | Path, overwrite: bool) -> Path:
    """Refuse an --out that is a file, a non-empty folder that is not a hapticlog checkpoint, or
    (without overwrite) an existing checkpoint; create its parent. Called before training and
    again just before the new checkpoint is moved into place."""
    out = Path(out_dir)
    refuse_inside_dataset(out, "the checkpoint --out")
    if out.exists() and not out.is_dir():
        raise HapticlogError(f"--out {out} is an existing file, not a checkpoint folder")
    if out.is_dir() and any(out.iterdir()):
        names = {p.name for p in out.iterdir()}
        try:
            is_ckpt = json.loads((out / "config.json").read_text()).get("type") == "haptic_lfd"
        except (OSError, ValueError, AttributeError):
            is_ckpt = False
        if not is_ckpt or not names <= CHECKPOINT_FILES:
            others = sorted(names - CHECKPOINT_FILES) if is_ckpt else sorted(names)
            raise HapticlogError(
                f"--out {out} is a non-empty folder that is not a hapticlog checkpoint (it holds "
                f"{', '.join(others[:3])}{', ...' if len(others) > 3 else ''}); choose an empty or new folder"
            )
        if not overwrite:
            raise HapticlogError(f"--out {out} already holds a checkpoint; pass --overwrite to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        # Writable? Known now, not after hours of training (read-only, full, a name too long).
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".probe", dir=out.parent))
    except OSError as err:
        raise HapticlogError(f"cannot create the folder for --out {out}: {err.strerror or err}") from None
    return out


def check_output_folders(
    out_dirs: Sequence[str | Path], overwrite: bool, inputs: Sequence[str | Path | None] = ()
) -> None:
    resolved = [Path(d).resolve() for d in out_dirs]
    if len(set(resolved)) != len(resolved):
        raise HapticlogError("two models would be saved into the same output folder")
    taken = {Path(d).resolve() for d in inputs if d is not None}
    for d, r in zip(out_dirs, resolved, strict=True):
        if r in taken:
            raise HapticlogError(f"--out {d} is the pre-trained encoder being read; choose another folder")
        check_output_folder(d, overwrite)


def _move_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished folder `tmp` to `out`. An old checkpoint is first renamed aside and
    deleted only after the new one is in place: a kill leaves the old or the new checkpoint at
    `out` (or, between the two renames, the old one under its hidden `.old` name), never a mix."""
    old = None
    if out.is_dir() and any(out.iterdir()):
        old = out.with_name(f".{out.name}.old-{os.getpid()}-{secrets.token_hex(4)}")
        os.rename(out, old)
    try:
        os.replace(tmp, out)  # replaces an empty folder, atomically
    except OSError:
        if old is not None:
            os.rename(old, out)
        raise
    _fsync(out.parent)
    if old is not None:
        shutil.rmtree(old)


def save_checkpoint(
    policy: HapticLfdPolicy,
    stats: dict[str, dict[str, Tensor]],
    out_dir: Path,
    history: dict[str, Any],
    losses: dict[str, npt.NDArray[np.float32]],
    overwrite: bool = True,
) -> Path:
    """Write the whole checkpoint into a hidden sibling folder, fsync it, then rename it to
    out_dir (see _move_into_place); on any error the partial folder is removed."""
    import torch
    from lerobot.policies.factory import make_pre_post_processors

    out_dir = Path(out_dir)
    for name, t in policy.state_dict().items():
        if not torch.isfinite(t).all():
            raise HapticlogError(f"trained {name} contains NaN or inf values; not saving {out_dir}")
    check_output_folder(out_dir, overwrite)
    tmp = out_dir.with_name(f".{out_dir.name}.partial-{os.getpid()}-{secrets.token_hex(4)}")
    tmp.mkdir()
    try:
        policy.eval()
        policy.save_pretrained(tmp)
        pre, post = make_pre_post_processors(policy.config, dataset_stats=stats)
        pre.save_pretrained(tmp)
        post.save_pretrained(tmp)
        _write_hub_files(policy, tmp, history, losses)
        record = dict(history)
        record["loss"] = {k: [float(v) for v in arr] for k, arr in losses.items()}
        (tmp / LOSS_HISTORY_FILE).write_text(json.dumps(record, indent=1))
        _plot(tmp / LOSS_CURVE_FILE, losses, history.get("stage", ""))
        for f in tmp.iterdir():
            _fsync(f)
        _fsync(tmp)
        check_output_folder(out_dir, overwrite)  # it may have changed while we were training
        _move_into_place(tmp, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _write_hub_files(
    policy: HapticLfdPolicy, folder: Path, history: dict[str, Any], losses: dict[str, npt.NDArray[np.float32]]
) -> None:
    from lerobot_policy_haptic_lfd.hub_haptic_lfd import train_config_for, write_hub_files

    samples = history.get("explorations", history.get("demonstrations", 1))
    cfg = train_config_for(
        policy.config, steps=history["epochs"], batch_size=history.get("batch_size") or samples, seed=history["seed"]
    )
    training = {
        k: history[k]
        for k in ("epochs", "lr", "explorations", "demonstrations", "encoder_dir", "seed")
        if history.get(k) is not None
    }
    write_hub_files(policy, folder, cfg, training, {f"final {k}": float(v[-1]) for k, v in losses.items() if len(v)})


def _plot(path: Path, losses: dict[str, npt.NDArray[np.float32]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(losses), figsize=(5 * len(losses), 3.5), squeeze=False)
    for ax, (name, arr) in zip(axes[0], losses.items(), strict=True):
        ax.plot(np.arange(1, len(arr) + 1), arr)
        ax.set_xlabel("epoch")
        ax.set_ylabel(name)
        if np.all(np.asarray(arr) > 0):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    fig.suptitle(f"haptic_lfd {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def call_plugin[**P, T](fn: Callable[P, T], *args: P.args, **kwargs: P.kwargs) -> T:
    """Run fn(*args, **kwargs) turning the plugin's HapticLfdError into a HapticlogError."""
    plugin = load_plugin()
    try:
        return fn(*args, **kwargs)
    except plugin.HapticLfdError as err:
        raise HapticlogError(str(err)) from None


def config_kwargs(config: HapticLfdConfig) -> dict[str, Any]:
    """Constructor keyword arguments reproducing a HapticLfdConfig (features and device aside)."""
    import dataclasses

    skip = {"input_features", "output_features", "device", "pretrained_path"}
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.init and f.name not in skip}


def config_fields(config: HapticLfdConfig) -> dict[str, Any]:
    """The fields that must agree between models trained together in step 2 (pre-training
    settings and bookkeeping may differ)."""
    return {
        k: v
        for k, v in config_kwargs(config).items()
        if k not in ("stage", "tags", "repo_id") and not k.startswith("pretrain")
    }

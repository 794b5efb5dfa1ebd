"""Generate a wiping motion from exploration wrenches with a trained haptic_lfd checkpoint,
without touching LeRobot's processor plumbing."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from torch import Tensor

    from lerobot_policy_haptic_lfd import HapticLfdPolicy
    from lerobot_policy_haptic_lfd.processor_haptic_lfd import PostPipeline, PrePipeline

    Checkpoint = tuple[HapticLfdPolicy, PrePipeline, PostPipeline]


def _load(policy_dir: str | Path) -> Checkpoint:
    path = Path(policy_dir)
    cfg = path / "config.json"
    return _load_once(str(path.resolve()), cfg.stat().st_mtime if cfg.is_file() else 0.0)


@functools.lru_cache(maxsize=1)  # one checkpoint at a time is enough; keeps memory flat in sweeps
def _load_once(resolved: str, config_mtime: float) -> Checkpoint:
    """The checkpoint at `resolved`, loaded again when its config.json changes (the mtime is in the key)."""
    from hapticlog.train.checkpoints import load_checkpoint

    return load_checkpoint(Path(resolved))


def generate_motion(policy_dir: str | Path, forces: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Raw exploration wrenches (B, 400, 6) in N / N·m (or one (400, 6)) -> generated end-effector
    positions (B, 2000, 3) in metres, float32. Raises HapticlogError for a checkpoint that is not a
    trained haptic_lfd motion policy, or an exploration of the wrong shape or with NaNs."""
    import torch

    import lerobot_policy_haptic_lfd as plugin

    policy, pre, post = _load(policy_dir)
    if policy.config.stage not in ("lfd", "joint"):
        raise HapticlogError(
            f"{policy_dir} is a {policy.config.stage!r} checkpoint whose motion decoder is untrained; "
            "train one with `hapticlog train lfd`"
        )
    f = np.asarray(forces, dtype=np.float32)
    if f.ndim == 2:
        f = f[None]
    try:
        with torch.no_grad():
            batch = pre({"observation.force": torch.from_numpy(np.ascontiguousarray(f))})
            motion: Tensor = post(policy.predict_action_chunk(batch))
    except plugin.HapticLfdError as err:
        raise HapticlogError(str(err)) from None
    return motion.numpy().astype(np.float32, copy=False)

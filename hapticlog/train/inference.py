"""Inference with a haptic_lfd policy, without touching LeRobot's processor plumbing: `MotionModel`
holds a policy and its pre- and post-processors, built once, and is what every caller encodes and
generates through (hapticlog replay and the LeRobot teleoperator via `generate_motion`, the
registered study via `MotionModel.from_policy`)."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from typing import Any

    from torch import Tensor

    from lerobot_policy_haptic_lfd import HapticLfdPolicy
    from lerobot_policy_haptic_lfd.processor_haptic_lfd import PostPipeline, PrePipeline


@dataclasses.dataclass(frozen=True)
class MotionModel:
    """A haptic_lfd policy with its processors: raw explorations in, posteriors or motions in metres
    out, with the statistics the policy was trained with."""

    policy: HapticLfdPolicy
    pre: PrePipeline
    post: PostPipeline

    @classmethod
    def load(cls, policy_dir: str | Path) -> MotionModel:
        """The checkpoint at `policy_dir` (LeRobot's layout, verified), cached: loaded again only
        when its config.json changes."""
        path = Path(policy_dir)
        cfg = path / "config.json"
        return _load_once(str(path.resolve()), cfg.stat().st_mtime if cfg.is_file() else 0.0)

    @classmethod
    def from_policy(cls, policy: HapticLfdPolicy, stats: dict[str, Any]) -> MotionModel:
        """An in-memory policy with processors for `stats` (the plugin's compute_stats layout)."""
        import lerobot_policy_haptic_lfd as plugin

        pre, post = plugin.make_haptic_lfd_pre_post_processors(policy.config, dataset_stats=stats)
        return cls(policy, pre, post)

    def posterior(self, forces: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Raw exploration wrenches (B, 400, 6) -> the encoder's (mu, logvar), concatenated (B, 2L)."""
        import torch

        f = np.ascontiguousarray(forces, dtype=np.float32)
        with torch.no_grad():
            x = self.pre({"observation.force": torch.from_numpy(f)})["observation.force"]
            out: npt.NDArray[np.float32] = torch.cat(self.policy.encode(x.float()), -1).numpy()
            return out

    def decode(self, z: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Latents (B, L) -> motions in metres (B, 2000, 3): the motion decoder without dropout, then
        the post-processor."""
        import torch

        with torch.no_grad():
            scaled = self.policy.decode_motion(torch.from_numpy(np.ascontiguousarray(z, np.float32)), dropout=False)
            motion: npt.NDArray[np.float64] = self.post(scaled).numpy().astype(np.float64)
            return motion

    def generate(self, forces: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Raw exploration wrenches (B, 400, 6) in N / N·m (or one (400, 6)) -> generated end-effector
        positions (B, 2000, 3) in metres, float32 (the policy's own predict_action_chunk). Raises
        HapticlogError for a policy whose motion decoder is untrained, or an exploration of the
        wrong shape or with NaNs."""
        import torch

        import lerobot_policy_haptic_lfd as plugin

        if self.policy.config.stage not in ("lfd", "joint"):
            raise HapticlogError(
                f"a {self.policy.config.stage!r} checkpoint's motion decoder is untrained; "
                "train one with `hapticlog train lfd`"
            )
        f = np.asarray(forces, dtype=np.float32)
        if f.ndim == 2:
            f = f[None]
        try:
            with torch.no_grad():
                batch = self.pre({"observation.force": torch.from_numpy(np.ascontiguousarray(f))})
                motion: Tensor = self.post(self.policy.predict_action_chunk(batch))
        except plugin.HapticLfdError as err:
            raise HapticlogError(str(err)) from None
        return motion.numpy().astype(np.float32, copy=False)


@functools.lru_cache(maxsize=1)  # one checkpoint at a time is enough; keeps memory flat in sweeps
def _load_once(resolved: str, config_mtime: float) -> MotionModel:
    """The checkpoint at `resolved`, loaded again when its config.json changes (the mtime is in the key)."""
    from hapticlog.train.checkpoints import load_checkpoint

    return MotionModel(*load_checkpoint(Path(resolved)))


def generate_motion(policy_dir: str | Path, forces: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """`MotionModel.load(policy_dir).generate(forces)`, naming the checkpoint in its refusals."""
    try:
        return MotionModel.load(policy_dir).generate(forces)
    except HapticlogError as err:
        raise HapticlogError(f"{policy_dir}: {err}") from None

"""Pre/post-processing of the `haptic_lfd` policy, as LeRobot processor steps.

Pre-processor: check the exploration -> Butterworth filter on the wrench (zero-phase) -> min-max
scale wrench (and, when training, the motion) to [0, 0.9] with the training statistics -> device
-> LeRobot's rename step (empty map; see RENAME_STEP).
Post-processor: map the generated motion from [0, 0.9] back to metres -> cpu.

The statistics live in the min-max step's state (saved as safetensors next to the pipeline JSON),
so a checkpoint folder needs nothing else to turn raw newtons into a motion in metres. The checks,
the filter and the statistics themselves are preprocessing_haptic_lfd.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, TypedDict

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    DeviceProcessorStep,
    EnvTransition,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
    TransitionKey,
)
from lerobot.processor.converters import (
    batch_to_transition,
    policy_action_to_transition,
    transition_to_policy_action,
)
from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError
from .preprocessing_haptic_lfd import check_exploration, filter_wrench


# ------------------------------------------------------------------------------------------------
# Processor steps
# ------------------------------------------------------------------------------------------------
@ProcessorStepRegistry.register(name="haptic_lfd_exploration_filter")
@dataclass
class HapticExplorationFilterStep(ProcessorStep):
    """Validate `observation.force` (B, 400, 6) or (400, 6), add the batch dim, low-pass it."""

    exploration_frames: int = 400
    force_channels: int = 6
    filter_enabled: bool = True
    filter_sample_rate: float = 100.0
    filter_passband_hz: float = 10.0
    filter_stopband_hz: float = 25.0
    filter_gpass_db: float = 3.0
    filter_gstop_db: float = 40.0

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        new = transition.copy()
        obs = new.get(TransitionKey.OBSERVATION)
        if not isinstance(obs, dict) or FORCE_KEY not in obs:
            got = f"only {', '.join(sorted(obs))}" if isinstance(obs, dict) and obs else "no observation feature"
            raise HapticLfdError(
                f"the haptic_lfd policy needs {FORCE_KEY!r}, the 400-frame exploration wrench, and got {got}: "
                "LeRobot 0.6.1's lerobot-rollout hands a policy only a robot's .pos/.vel features, one frame "
                "at a time; run it on the arm with `lerobot-record --teleop.type=hapticlog_policy "
                "--teleop.policy=POL` or `hapticlog replay --policy POL`"
            )
        obs = dict(obs)
        raw = obs[FORCE_KEY]
        device = raw.device if isinstance(raw, torch.Tensor) else torch.device("cpu")
        f = check_exploration(raw, self)
        obs[FORCE_KEY] = torch.as_tensor(filter_wrench(f, self), dtype=torch.float32, device=device)
        new[TransitionKey.OBSERVATION] = obs
        return new

    def get_config(self) -> dict[str, Any]:
        return {
            "exploration_frames": self.exploration_frames,
            "force_channels": self.force_channels,
            "filter_enabled": self.filter_enabled,
            "filter_sample_rate": self.filter_sample_rate,
            "filter_passband_hz": self.filter_passband_hz,
            "filter_stopband_hz": self.filter_stopband_hz,
            "filter_gpass_db": self.filter_gpass_db,
            "filter_gstop_db": self.filter_gstop_db,
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@dataclass
class _MinMaxState:
    """Per-channel min/max for the wrench and the motion, kept as the step's safetensors state;
    the configuration both min-max steps (scale, unscale) share."""

    force_channels: int = 6
    motion_channels: int = 3
    low: float = 0.0
    high: float = 0.9
    eps: float = 1e-8
    stats: dict[str, dict[str, Any]] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._init_stats(self.stats)
        self.stats = None

    def get_config(self) -> dict[str, Any]:
        return {
            "force_channels": self.force_channels,
            "motion_channels": self.motion_channels,
            "low": self.low,
            "high": self.high,
            "eps": self.eps,
        }

    def transform_features(self, features):
        return features

    def _init_stats(self, stats: dict[str, dict[str, Any]] | None) -> None:
        nan6 = torch.full((self.force_channels,), float("nan"))
        nan3 = torch.full((self.motion_channels,), float("nan"))
        stats = stats or {}
        f, a = stats.get(FORCE_KEY, {}), stats.get(ACTION_KEY, {})
        self.force_min = torch.as_tensor(f.get("min", nan6), dtype=torch.float32).clone()
        self.force_max = torch.as_tensor(f.get("max", nan6), dtype=torch.float32).clone()
        self.action_min = torch.as_tensor(a.get("min", nan3), dtype=torch.float32).clone()
        self.action_max = torch.as_tensor(a.get("max", nan3), dtype=torch.float32).clone()

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "force_min": self.force_min,
            "force_max": self.force_max,
            "action_min": self.action_min,
            "action_max": self.action_max,
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for key in ("force_min", "force_max", "action_min", "action_max"):
            if key not in state:
                raise HapticLfdError(f"haptic_lfd normalisation state lacks {key!r}")
            setattr(self, key, state[key].to(torch.float32).clone())

    def _range(self, lo: torch.Tensor, hi: torch.Tensor, what: str, x: torch.Tensor):
        if torch.isnan(lo).any() or torch.isnan(hi).any():
            raise HapticLfdError(
                f"the processor has no {what} min/max statistics: build it with dataset_stats "
                "(see compute_stats) or load a trained checkpoint"
            )
        lo, hi = lo.to(x.device, x.dtype), hi.to(x.device, x.dtype)
        span = torch.clamp(hi - lo, min=self.eps)
        return lo, span

    def _scale(self, x, lo, hi, what):
        lo, span = self._range(lo, hi, what, x)
        return self.low + (self.high - self.low) * (x - lo) / span

    def _unscale(self, x, lo, hi, what):
        lo, span = self._range(lo, hi, what, x)
        return lo + (x - self.low) / (self.high - self.low) * span


@ProcessorStepRegistry.register(name="haptic_lfd_minmax")
@dataclass
class HapticMinMaxScaleStep(_MinMaxState, ProcessorStep):
    """Scale `observation.force` and, if present, `action` per channel to [low, high]."""

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        new = transition.copy()
        obs = new.get(TransitionKey.OBSERVATION)
        if isinstance(obs, dict) and FORCE_KEY in obs:
            obs = dict(obs)
            obs[FORCE_KEY] = self._scale(obs[FORCE_KEY], self.force_min, self.force_max, "wrench")
            new[TransitionKey.OBSERVATION] = obs
        action = new.get(TransitionKey.ACTION)
        if isinstance(action, torch.Tensor):
            new[TransitionKey.ACTION] = self._scale(action, self.action_min, self.action_max, "motion")
        return new


@ProcessorStepRegistry.register(name="haptic_lfd_motion_unscale")
@dataclass
class HapticMotionUnscaleStep(_MinMaxState, ProcessorStep):
    """Map a generated motion (..., 3) from [low, high] back to metres."""

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        new = transition.copy()
        action = new.get(TransitionKey.ACTION)
        if not isinstance(action, torch.Tensor):
            raise HapticLfdError("the haptic_lfd post-processor expects the motion as a tensor")
        new[TransitionKey.ACTION] = self._unscale(action, self.action_min, self.action_max, "motion")
        return new


# ------------------------------------------------------------------------------------------------
# Factory (resolved by lerobot.policies.factory by naming convention)
# ------------------------------------------------------------------------------------------------
# LeRobot's loaders override this step by name when they load a checkpoint's pre-processor
# (lerobot/rollout/context.py, lerobot-train --policy.path), and refuse a pipeline without it
# (KeyError). haptic_lfd reads only observation.force, so the map stays empty: the step is last, so
# the earlier steps keep their indices and with them their state file names
# (policy_preprocessor_step_1_haptic_lfd_minmax.safetensors) in every checkpoint, old or new.
RENAME_STEP = "rename_observations_processor"


class _MinMaxArgs(TypedDict):
    """The configuration the two min-max steps are made with (the fields of _MinMaxState but eps)."""

    force_channels: int
    motion_channels: int
    low: float
    high: float
    stats: dict[str, dict[str, Any]] | None


def make_haptic_lfd_pre_post_processors(
    config: HapticLfdConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Pipelines for `haptic_lfd`. `dataset_stats` holds per-channel "min"/"max" for
    `observation.force` (of the filtered wrench) and `action` (see compute_stats). Given with a
    config naming a `pretrained_encoder` (lerobot-train's step 2), the wrench statistics are the
    encoder's own, whatever the dataset's say: the frozen encoder only knows its own scaling. For a
    config prepared for lerobot-train (prepare_for_lerobot_train sets its `episode_windows`), the
    pre-processor first replaces each sample's single frame with its exploration and wipe
    (lerobot_train_haptic_lfd.EpisodeWindows); that is its batch converter, not a step, so the
    saved pipeline is the same as any other checkpoint's."""
    if dataset_stats is not None and config.pretrained_encoder:
        from .lerobot_train_haptic_lfd import encoder_stats

        dataset_stats = {**dataset_stats, FORCE_KEY: encoder_stats(config.pretrained_encoder)}
    windows = getattr(config, "episode_windows", None) if dataset_stats is not None else None
    filt = HapticExplorationFilterStep(
        exploration_frames=config.exploration_frames,
        force_channels=config.force_channels,
        filter_enabled=config.filter_enabled,
        filter_sample_rate=config.filter_sample_rate,
        filter_passband_hz=config.filter_passband_hz,
        filter_stopband_hz=config.filter_stopband_hz,
        filter_gpass_db=config.filter_gpass_db,
        filter_gstop_db=config.filter_gstop_db,
    )
    common: _MinMaxArgs = {
        "force_channels": config.force_channels,
        "motion_channels": config.motion_channels,
        "low": config.scale_low,
        "high": config.scale_high,
        "stats": dataset_stats,
    }
    pre = PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](
        steps=[
            filt,
            HapticMinMaxScaleStep(**common),
            DeviceProcessorStep(device=config.device),
            RenameObservationsProcessorStep(rename_map={}),
        ],
        name=POLICY_PREPROCESSOR_DEFAULT_NAME,
        to_transition=batch_to_transition if windows is None else lambda batch: batch_to_transition(windows(batch)),
    )
    post = PolicyProcessorPipeline[PolicyAction, PolicyAction](
        steps=[HapticMotionUnscaleStep(**common), DeviceProcessorStep(device="cpu")],
        name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post

"""Pre/post-processing of the `haptic_lfd` policy, as LeRobot processor steps.

Pre-processor: check the exploration -> Butterworth filter on the wrench (zero-phase) -> min-max
scale wrench (and, when training, the motion) to [0, 0.9] with the training statistics -> device
-> LeRobot's rename step (empty map; see RENAME_STEP).
Post-processor: map the generated motion from [0, 0.9] back to metres -> cpu.

The statistics live in the min-max step's state (saved as safetensors next to the pipeline JSON),
so a checkpoint folder needs nothing else to turn raw newtons into a motion in metres. The checks,
the filter and the statistics themselves are preprocessing_haptic_lfd. `load_processors` rebuilds a
checkpoint's two pipelines with this module's factory and loads only their checked statistics
(checkpoint_haptic_lfd reads the files); `encoder_stats` is a pre-trained encoder's wrench scaling.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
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

from .checkpoint_haptic_lfd import PROCESSOR_FILES, first_difference, open_safetensors, read_config, read_json
from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError
from .preprocessing_haptic_lfd import MIN_STAT_SPAN, check_exploration, filter_wrench


# ------------------------------------------------------------------------------------------------
# Processor steps
# ------------------------------------------------------------------------------------------------
@ProcessorStepRegistry.register(name="haptic_lfd_exploration_filter")
@dataclass
class HapticExplorationFilterStep(ProcessorStep):  # type: ignore[misc]  # LeRobot ships no type information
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

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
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

    def _range(
        self, lo: torch.Tensor, hi: torch.Tensor, what: str, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if torch.isnan(lo).any() or torch.isnan(hi).any():
            raise HapticLfdError(
                f"the processor has no {what} min/max statistics: build it with dataset_stats "
                "(see compute_stats) or load a trained checkpoint"
            )
        lo, hi = lo.to(x.device, x.dtype), hi.to(x.device, x.dtype)
        span = torch.clamp(hi - lo, min=self.eps)
        return lo, span

    def _scale(self, x: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, what: str) -> torch.Tensor:
        lo, span = self._range(lo, hi, what, x)
        return self.low + (self.high - self.low) * (x - lo) / span

    def _unscale(self, x: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, what: str) -> torch.Tensor:
        lo, span = self._range(lo, hi, what, x)
        return lo + (x - self.low) / (self.high - self.low) * span


@ProcessorStepRegistry.register(name="haptic_lfd_minmax")
@dataclass
class HapticMinMaxScaleStep(_MinMaxState, ProcessorStep):  # type: ignore[misc]  # LeRobot ships no type information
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
class HapticMotionUnscaleStep(_MinMaxState, ProcessorStep):  # type: ignore[misc]  # LeRobot ships no type information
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

# The two pipelines the factory makes: raw batch -> policy batch, generated motion -> metres.
type PrePipeline = PolicyProcessorPipeline[dict[str, Any], dict[str, Any]]
type PostPipeline = PolicyProcessorPipeline[PolicyAction, PolicyAction]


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
) -> tuple[PrePipeline, PostPipeline]:
    """Pipelines for `haptic_lfd`. `dataset_stats` holds per-channel "min"/"max" for
    `observation.force` (of the filtered wrench) and `action` (see compute_stats). Given with a
    config naming a `pretrained_encoder` (lerobot-train's step 2), the wrench statistics are the
    encoder's own, whatever the dataset's say: the frozen encoder only knows its own scaling. For a
    config prepared for lerobot-train (prepare_for_lerobot_train sets its `episode_windows`), the
    pre-processor first replaces each sample's single frame with its exploration and wipe
    (lerobot_train_haptic_lfd.EpisodeWindows); that is its batch converter, not a step, so the
    saved pipeline is the same as any other checkpoint's."""
    if dataset_stats is not None and config.pretrained_encoder:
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


# ------------------------------------------------------------------------------------------------
# A checkpoint's processors (checkpoint_haptic_lfd reads the files)
# ------------------------------------------------------------------------------------------------
# The only processor steps a haptic_lfd checkpoint may name (registry names; never a `class`).
# LeRobot's rename step is data only (a str -> str map) and must equal the factory's: empty.
ALLOWED_STEPS = frozenset(
    {"haptic_lfd_exploration_filter", "haptic_lfd_minmax", "haptic_lfd_motion_unscale", "device_processor", RENAME_STEP}
)
_STAT_KEYS = ("force_min", "force_max", "action_min", "action_max")


def _check_steps_allowed(raw: Any, file: Path) -> None:
    steps = raw.get("steps") if isinstance(raw, dict) else None
    if not isinstance(steps, list):
        raise HapticLfdError(f"{file} has no list of processor steps")
    for i, step in enumerate(steps):
        name = step.get("registry_name") if isinstance(step, dict) else None
        if not isinstance(step, dict) or "class" in step or name not in ALLOWED_STEPS:
            shown = step.get("class", name) if isinstance(step, dict) else step
            raise HapticLfdError(
                f"{file} step {i} is {shown!r}, not one of the haptic_lfd processor steps "
                f"({', '.join(sorted(ALLOWED_STEPS))}); refusing to load it"
            )


def _check_stats(state: dict[str, torch.Tensor], file: Path, config: HapticLfdConfig) -> None:
    if set(state) != set(_STAT_KEYS):
        raise HapticLfdError(f"{file} must hold exactly {', '.join(_STAT_KEYS)}, has {', '.join(sorted(state))}")
    for key in _STAT_KEYS:
        n = config.force_channels if key.startswith("force") else config.motion_channels
        t = state[key]
        if tuple(t.shape) != (n,) or t.dtype != torch.float32:
            raise HapticLfdError(f"{file}: {key} is {t.dtype} {tuple(t.shape)}, expected float32 ({n},)")
    for what, required in (("force", True), ("action", config.stage in ("lfd", "joint"))):
        lo, hi = state[f"{what}_min"].numpy(), state[f"{what}_max"].numpy()
        if not required and np.isnan(lo).all() and np.isnan(hi).all():
            continue  # a pre-trained encoder has seen no motion yet
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise HapticLfdError(f"{file}: {what} statistics contain NaN or inf values")
        if not (hi - lo > MIN_STAT_SPAN).all():
            ch = int(np.argmin(hi - lo))
            raise HapticLfdError(
                f"{file}: {what} channel {ch} has max {hi[ch]:.6g} not above min {lo[ch]:.6g}: it cannot be scaled"
            )


def load_processors(path: str | Path, config: HapticLfdConfig) -> tuple[PrePipeline, PostPipeline]:
    """(preprocessor, postprocessor) of checkpoint `path` for its verified `config`."""
    path = Path(path)
    pipelines = make_haptic_lfd_pre_post_processors(config)
    states: list[dict[str, dict[str, torch.Tensor]]] = []
    for pipeline, name in zip(pipelines, PROCESSOR_FILES, strict=True):
        file = path / name
        raw = read_json(file)
        _check_steps_allowed(raw, file)
        want = pipeline.get_config()
        diff = first_difference(raw, want, name)
        # A checkpoint saved before the rename step was added holds the same steps without it.
        legacy = {**want, "steps": [s for s in want["steps"] if s.get("registry_name") != RENAME_STEP]}
        if diff and legacy != want and first_difference(raw, legacy, name) is None:
            diff = None
        if diff:
            raise HapticLfdError(f"checkpoint {path}: {diff}")
        state: dict[str, dict[str, torch.Tensor]] = {}
        for step in want["steps"]:
            if "state_file" in step:  # a plain file name: want came from our own factory
                tensors = open_safetensors(path / step["state_file"])
                _check_stats(tensors, path / step["state_file"], config)
                state[step["state_file"].removesuffix(".safetensors")] = tensors
        states.append(state)
    flat = [s for state in states for s in state.values()]
    if any(not np.array_equal(flat[0][k].numpy(), s[k].numpy(), equal_nan=True) for s in flat for k in _STAT_KEYS):
        raise HapticLfdError(f"checkpoint {path}: the pre- and post-processor statistics differ")
    for pipeline, state in zip(pipelines, states, strict=True):
        pipeline.load_state_dict(state)
    return pipelines


@functools.lru_cache(maxsize=4)
def _encoder_preprocessor(path: str) -> PrePipeline:
    config = read_config(path)
    pre, _ = load_processors(path, config)  # verified: never runs code from the folder
    if config.stage not in ("pretrain", "lfd"):
        raise HapticLfdError(
            f"--policy.pretrained_encoder={path} is a {config.stage!r} checkpoint, "
            "not a pre-trained haptic encoder (make one with `hapticlog train pretrain`)"
        )
    return pre


def encoder_stats(path: str) -> dict[str, torch.Tensor]:
    """The wrench min/max the pre-trained encoder at `path` was trained with, from its verified
    processor files (lerobot-train's step 2 scales the wrench with them)."""
    pre = _encoder_preprocessor(str(Path(path)))
    step = next(s for s in pre.steps if hasattr(s, "force_min"))
    return {"min": step.force_min.clone(), "max": step.force_max.clone()}

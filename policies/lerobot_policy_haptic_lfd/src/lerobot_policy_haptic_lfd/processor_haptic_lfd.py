"""Pre/post-processing of the `haptic_lfd` policy, as LeRobot processor steps.

Pre-processor: check the exploration -> Butterworth filter on the wrench (zero-phase) -> min-max
scale wrench (and, when training, the motion) to [0, 0.9] with the training statistics -> device
-> LeRobot's rename step (empty map; see RENAME_STEP).
Post-processor: map the generated motion from [0, 0.9] back to metres -> cpu.

The statistics live in the min-max step's state (saved as safetensors next to the pipeline JSON),
so a checkpoint folder needs nothing else to turn raw newtons into a motion in metres.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field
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

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError


# ------------------------------------------------------------------------------------------------
# Butterworth filter
# ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def design_butterworth(
    sample_rate: float, passband_hz: float, stopband_hz: float, gpass_db: float, gstop_db: float
) -> tuple[np.ndarray, str, int]:
    """Second-order sections of the minimum-order Butterworth filter meeting the spec.

    scipy's buttord infers the type from the band edges: passband below stopband is a low-pass,
    above is a high-pass (the paper's literal values). Returns (sos, btype, order).
    """
    from scipy import signal

    nyquist = sample_rate / 2
    for label, f in (("passband", passband_hz), ("stopband", stopband_hz)):
        if not 0 < f < nyquist:
            raise HapticLfdError(f"filter {label} {f} Hz must lie between 0 and the Nyquist frequency {nyquist} Hz")
    if passband_hz == stopband_hz:
        raise HapticLfdError("filter passband and stopband frequencies must differ")
    btype = "lowpass" if passband_hz < stopband_hz else "highpass"
    if btype != "lowpass":
        warnings.warn(
            f"filter passband {passband_hz} Hz is above the stopband {stopband_hz} Hz: buttord designs a "
            "high-pass filter, not a low-pass (this is what the paper's literal values give)",
            stacklevel=2,
        )
    order, wn = signal.buttord(passband_hz, stopband_hz, gpass_db, gstop_db, fs=sample_rate)
    sos = signal.butter(order, wn, btype=btype, output="sos", fs=sample_rate)
    return sos, btype, int(order)


def filter_wrench(force: np.ndarray, config: HapticLfdConfig) -> np.ndarray:
    """Zero-phase Butterworth filtering of (..., T, C) wrench along time (axis -2).

    `config` is anything with the filter_* fields (a HapticLfdConfig or the filter step)."""
    if not config.filter_enabled:
        return np.asarray(force)
    from scipy import signal

    sos, _, _ = design_butterworth(
        float(config.filter_sample_rate),
        float(config.filter_passband_hz),
        float(config.filter_stopband_hz),
        float(config.filter_gpass_db),
        float(config.filter_gstop_db),
    )
    return np.ascontiguousarray(signal.sosfiltfilt(sos, np.asarray(force, dtype=np.float64), axis=-2))


# ------------------------------------------------------------------------------------------------
# Statistics
# ------------------------------------------------------------------------------------------------
# A channel that varies less than this (N, N·m or m) over all training data carries no
# information, and min-max scaling by it multiplies its noise by ~1e8: refuse it.
MIN_STAT_SPAN = 1e-6


def _minmax(a: np.ndarray, what: str, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
    lo, hi = a.min(axis=(0, 1)), a.max(axis=(0, 1))
    flat = np.flatnonzero(hi - lo <= MIN_STAT_SPAN)
    if len(flat):
        c = int(flat[0])
        name = names[c] if c < len(names) else f"channel {c}"
        raise HapticLfdError(
            f"{what} channel {name} is constant ({lo[c]:.6g}) over all training episodes: min-max "
            "scaling would divide by zero"
        )
    return {"min": torch.as_tensor(lo, dtype=torch.float32), "max": torch.as_tensor(hi, dtype=torch.float32)}


def compute_stats(
    config: HapticLfdConfig, forces: np.ndarray | None = None, motion: np.ndarray | None = None
) -> dict[str, dict[str, torch.Tensor]]:
    """Per-channel min/max in LeRobot's dataset_stats layout: forces after filtering (E, 400, 6),
    motion as given (E, 2000, 3)."""
    stats: dict[str, dict[str, torch.Tensor]] = {}
    if forces is not None:
        f = filter_wrench(check_exploration(forces, config), config)
        stats[FORCE_KEY] = _minmax(f, "exploration wrench", _WRENCH_NAMES)
    if motion is not None:
        stats[ACTION_KEY] = _minmax(check_motion(motion, config), "demonstrated motion", tuple("xyz"))
    return stats


# Plausibility bounds on raw inputs: far above anything real, far below the float spikes a broken
# sensor or file produces (1e30 N). The iiwa's strongest joints give 320 N·m and its wrist F/T
# ranges end at a few kN, so no real wrench reaches 10 kN or 1 kN·m; it reaches 0.82 m from its
# base, so an end-effector 10 m from the world origin is a unit error (mm read as m), not a motion.
MAX_ABS_FORCE_N = 1e4
MAX_ABS_TORQUE_NM = 1e3
MAX_ABS_POSITION_M = 10.0
_WRENCH_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")


def _check_batch(
    x: Any,
    frames: int,
    channels: int,
    what: str,
    layout: str,
    bounds: np.ndarray,
    names: tuple[str, ...],
    units: tuple[str, ...],
) -> np.ndarray:
    """(E, T, C) or (T, C) -> (E, T, C) array with the expected (T, C), non-empty, finite and
    within the per-channel plausibility `bounds`."""
    a = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (frames, channels):
        raise HapticLfdError(f"{what} must have shape (batch, {frames}, {channels}) ({layout}), got {tuple(a.shape)}")
    if a.shape[0] == 0:
        raise HapticLfdError(f"{what} batch is empty")
    if not np.isfinite(a).all():
        raise HapticLfdError(f"{what} contains NaN or inf values")
    peak = np.abs(a).max(axis=(0, 1))
    if (peak > bounds).any():
        c = int(np.argmax(peak / bounds))
        raise HapticLfdError(
            f"{what} has an implausible {names[c]} of {peak[c]:.3g} {units[c]} (the bound is "
            f"{bounds[c]:.0f} {units[c]}): a sensor spike or a unit error, not a real measurement"
        )
    return a


def check_exploration(forces: Any, config: HapticLfdConfig, what: str = "exploration wrench") -> np.ndarray:
    """(E, T, C) or (T, C) exploration wrench -> (E, T, C) float array, or one clear error."""
    frames, c = config.exploration_frames, config.force_channels
    names = tuple(_WRENCH_NAMES[i] if i < 6 else f"channel {i}" for i in range(c))
    bounds = np.array([MAX_ABS_FORCE_N if i < 3 else MAX_ABS_TORQUE_NM for i in range(c)])
    units = tuple("N" if i < 3 else "N·m" for i in range(c))
    return _check_batch(forces, frames, c, what, f"{frames} frames of fx,fy,fz,tx,ty,tz", bounds, names, units)


def check_motion(motion: Any, config: HapticLfdConfig, what: str = "wiping motion") -> np.ndarray:
    c = config.motion_channels
    names = tuple("xyz"[i] if i < 3 else f"channel {i}" for i in range(c))
    return _check_batch(
        motion, config.motion_frames, c, what, "x,y,z in m", np.full(c, MAX_ABS_POSITION_M), names, ("m",) * c
    )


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

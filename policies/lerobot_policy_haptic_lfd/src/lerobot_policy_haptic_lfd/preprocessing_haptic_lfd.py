"""The numerics of the `haptic_lfd` processor steps (processor_haptic_lfd), also called directly
by hapticlog's trainers: the checks on raw inputs (shape, finite, plausible), the zero-phase
Butterworth filter on the wrench, and the per-channel min/max statistics the scaling uses.
numpy, scipy and torch only (no LeRobot); scipy is imported inside the filter functions, for
start-up time only (a policy without the filter never needs scipy.signal)."""

from __future__ import annotations

import functools
import warnings
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import torch

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError


class WrenchSpec(Protocol):
    """The fields the wrench check and filter read: a HapticLfdConfig's, or the filter step's own."""

    exploration_frames: int
    force_channels: int
    filter_enabled: bool
    filter_sample_rate: float
    filter_passband_hz: float
    filter_stopband_hz: float
    filter_gpass_db: float
    filter_gstop_db: float


# ------------------------------------------------------------------------------------------------
# Butterworth filter
# ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def design_butterworth(
    sample_rate: float, passband_hz: float, stopband_hz: float, gpass_db: float, gstop_db: float
) -> tuple[npt.NDArray[np.float64], str, int]:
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


def filter_wrench(force: npt.ArrayLike, config: WrenchSpec) -> npt.NDArray[Any]:
    """Zero-phase Butterworth filtering of (..., T, C) wrench along time (axis -2).

    `config` is anything with the filter_* fields (a HapticLfdConfig or the filter step); float64
    when filtered, the input's dtype when the filter is off."""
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


def _minmax(a: npt.NDArray[Any], what: str, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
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
    config: HapticLfdConfig, forces: npt.ArrayLike | None = None, motion: npt.ArrayLike | None = None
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
    bounds: npt.NDArray[np.float64],
    names: tuple[str, ...],
    units: tuple[str, ...],
) -> npt.NDArray[Any]:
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


def check_exploration(forces: Any, config: WrenchSpec, what: str = "exploration wrench") -> npt.NDArray[Any]:
    """(E, T, C) or (T, C) exploration wrench -> (E, T, C) float array, or one clear error."""
    frames, c = config.exploration_frames, config.force_channels
    names = tuple(_WRENCH_NAMES[i] if i < 6 else f"channel {i}" for i in range(c))
    bounds = np.array([MAX_ABS_FORCE_N if i < 3 else MAX_ABS_TORQUE_NM for i in range(c)])
    units = tuple("N" if i < 3 else "N·m" for i in range(c))
    return _check_batch(forces, frames, c, what, f"{frames} frames of fx,fy,fz,tx,ty,tz", bounds, names, units)


def check_motion(motion: Any, config: HapticLfdConfig, what: str = "wiping motion") -> npt.NDArray[Any]:
    c = config.motion_channels
    names = tuple("xyz"[i] if i < 3 else f"channel {i}" for i in range(c))
    return _check_batch(
        motion, config.motion_frames, c, what, "x,y,z in m", np.full(c, MAX_ABS_POSITION_M), names, ("m",) * c
    )

"""What a haptic_lfd checkpoint folder must hold, verified before anything in it is used.

Loading never runs code from the folder: LeRobot's DataProcessorPipeline.from_pretrained imports
and calls whatever `class` a processor JSON names, so the processor files are never given to it.
Instead the pipelines are rebuilt from the (checked) config.json with this plugin's own factory,
the processor JSON must equal what that factory would have written (so only the allow-listed steps
below can appear), and only the statistics are read from the folder, through safetensors.
Weights are read through safetensors only after their names, shapes and dtypes match config.json
(so a tampered size cannot allocate more than the file holds). Every file read must be the folder's
own: a symlink resolving outside the folder is refused. Every defect is one HapticLfdError.

    read_config(path) -> HapticLfdConfig
    check_weights(path, config)
    load_processors(path, config) -> (preprocessor, postprocessor)
    load_checkpoint(path) -> (policy, preprocessor, postprocessor)

LeRobot's own make_pre_post_processors(config, pretrained_path=...) still trusts the JSON: load a
haptic_lfd checkpoint you did not write yourself with load_checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError
from .preprocessing_haptic_lfd import MIN_STAT_SPAN
from .processor_haptic_lfd import RENAME_STEP, make_haptic_lfd_pre_post_processors

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"  # lerobot.utils.constants.SAFETENSORS_SINGLE_FILE
PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")
# The only processor steps a haptic_lfd checkpoint may name (registry names; never a `class`).
# LeRobot's rename step is data only (a str -> str map) and must equal the factory's: empty.
ALLOWED_STEPS = frozenset(
    {"haptic_lfd_exploration_filter", "haptic_lfd_minmax", "haptic_lfd_motion_unscale", "device_processor", RENAME_STEP}
)
_STAT_KEYS = ("force_min", "force_max", "action_min", "action_max")
# Fields a checkpoint written before they existed lacks; their defaults apply.
_FIELDS_ADDED_LATER = frozenset({"pretrained_encoder", "architecture", "hidden_dim", "motion_decoder"})


def _own_file(path: Path) -> Path:
    """`path`, a file of the checkpoint folder `path.parent`, unless it resolves outside that folder
    (a symlink to another file on the machine): a checkpoint is what its folder holds, and a link
    out would make loading read, as weights or statistics, whatever it points at."""
    target, folder = path.resolve(), path.parent.resolve()
    if not target.is_relative_to(folder):
        raise HapticLfdError(
            f"{path} is a symlink to {target}, outside the checkpoint folder {path.parent}; "
            "refusing to read it (copy the file into the folder)"
        )
    return path


def _read_json(path: Path) -> Any:
    _own_file(path)
    if not path.is_file():
        raise HapticLfdError(f"checkpoint {path.parent} has no {path.name}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise HapticLfdError(f"{path} is not valid JSON ({err})") from None


def check_checkpoint_type(path: str | Path) -> None:
    """Raise HapticLfdError unless `path` is a local folder holding a haptic_lfd config.json."""
    path = Path(path)
    if not path.is_dir():
        raise HapticLfdError(f"{path} is not a policy checkpoint folder")
    if not _own_file(path / CONFIG_FILE).is_file():
        raise HapticLfdError(f"{path} is not a policy checkpoint folder (no {CONFIG_FILE})")
    raw = _read_json(path / CONFIG_FILE)
    if not isinstance(raw, dict):
        raise HapticLfdError(f"{path / CONFIG_FILE} is not a policy config (not a JSON object)")
    kind = raw.get("type")
    if kind != "haptic_lfd":
        raise HapticLfdError(f"{path} is a checkpoint of policy type {kind!r}, not 'haptic_lfd'")


# ------------------------------------------------------------------------------------------------
# config.json
# ------------------------------------------------------------------------------------------------
def _json_type_ok(value: Any, hint: Any) -> bool:
    """Whether a JSON value fits a simple field annotation (int, float, bool, str, X | None);
    compound types (feature dicts, lists) are left to draccus and the checks after it."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return any(_json_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if hint in (str, Path):
        return isinstance(value, str)
    return True


def read_config(path: str | Path) -> HapticLfdConfig:
    """The HapticLfdConfig of checkpoint folder `path`: every field present, none unknown, each of
    its declared type, values valid (HapticLfdConfig.__post_init__) and the standard features."""
    import draccus
    from lerobot.configs.types import FeatureType, PolicyFeature

    path = Path(path)
    check_checkpoint_type(path)
    raw = dict(_read_json(path / CONFIG_FILE))
    raw.pop("type")
    hints = typing.get_type_hints(HapticLfdConfig)
    fields = {f.name for f in dataclasses.fields(HapticLfdConfig) if f.init}
    where = path / CONFIG_FILE
    unknown, missing = sorted(set(raw) - fields), sorted(fields - set(raw) - _FIELDS_ADDED_LATER)
    if unknown:
        raise HapticLfdError(f"{where} has unknown field(s) {', '.join(unknown)}")
    if missing:
        raise HapticLfdError(f"{where} lacks field(s) {', '.join(missing)}")
    for name, value in raw.items():
        if not _json_type_ok(value, hints[name]):
            kind = getattr(hints[name], "__name__", str(hints[name]))
            kind = "a finite number" if kind == "float" else f"of type {kind}"
            raise HapticLfdError(f"{where}: field {name} = {value!r} is not {kind}")
    try:
        config = draccus.decode(HapticLfdConfig, raw)
    except Exception as err:
        cause: BaseException | None = err  # draccus wraps __post_init__'s HapticLfdError: report that one
        while cause is not None and not isinstance(cause, HapticLfdError):
            cause = cause.__cause__ or cause.__context__
        if cause is not None:
            raise HapticLfdError(f"{where}: {cause}") from None
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise HapticLfdError(f"{where} cannot be read as a haptic_lfd config: {first}") from None
    want_in = {FORCE_KEY: PolicyFeature(type=FeatureType.STATE, shape=(config.force_channels,))}
    want_out = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(config.motion_channels,))}
    if config.input_features != want_in or config.output_features != want_out:
        raise HapticLfdError(
            f"{where}: input/output features must be {FORCE_KEY} ({config.force_channels},) and "
            f"{ACTION_KEY} ({config.motion_channels},)"
        )
    return config


# ------------------------------------------------------------------------------------------------
# model.safetensors
# ------------------------------------------------------------------------------------------------
def _open_safetensors(path: Path) -> dict[str, Any]:
    """All tensors of a safetensors file (never pickle), or one error for a missing/garbled file.
    Read into memory, not mmapped: a file truncated under a mapping would kill the process."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    _own_file(path)
    if not path.is_file():
        raise HapticLfdError(f"checkpoint {path.parent} has no {path.name}")
    try:
        return load(path.read_bytes())
    except (SafetensorError, OSError, ValueError) as err:
        raise HapticLfdError(f"{path} is not a readable safetensors file ({err})") from None


def _header_shapes(path: Path) -> dict[str, tuple[tuple[int, ...], str]]:
    """{name: (shape, dtype)} from the safetensors header only (no tensor data read)."""
    from safetensors import SafetensorError, safe_open

    _own_file(path)
    if not path.is_file():
        raise HapticLfdError(f"checkpoint {path.parent} has no {path.name}")
    try:
        with safe_open(path, framework="pt") as f:
            return {k: (tuple(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()}  # noqa: SIM118 safe_open has keys() but no __iter__
    except (SafetensorError, OSError, ValueError) as err:
        raise HapticLfdError(f"{path} is not a readable safetensors file ({err})") from None


def check_weights(path: str | Path, config: HapticLfdConfig) -> None:
    """model.safetensors holds exactly the policy's float32 parameters, shaped as `config` says,
    all finite."""
    import torch

    from .modeling_haptic_lfd import HapticLfdPolicy

    file = Path(path) / WEIGHTS_FILE
    with torch.device("meta"):  # parameter shapes without allocating them
        want = {k: (tuple(v.shape), "F32") for k, v in HapticLfdPolicy(config).state_dict().items()}
    have = _header_shapes(file)
    if set(have) != set(want):
        extra, lost = sorted(set(have) - set(want)), sorted(set(want) - set(have))
        raise HapticLfdError(
            f"{file} does not hold the haptic_lfd parameters"
            + (f"; missing {', '.join(lost)}" if lost else "")
            + (f"; unknown {', '.join(extra)}" if extra else "")
        )
    for name, (shape, dtype) in want.items():
        if have[name] != (shape, dtype):
            raise HapticLfdError(
                f"{file}: {name} is {have[name][1]} {have[name][0]}, config.json implies {dtype} {shape}"
            )
    for name, t in _open_safetensors(file).items():
        if not torch.isfinite(t).all():
            raise HapticLfdError(f"{file}: {name} contains NaN or inf values")


# ------------------------------------------------------------------------------------------------
# Processors
# ------------------------------------------------------------------------------------------------
def _first_difference(have: Any, want: Any, where: str) -> str | None:
    if isinstance(want, dict):
        if not isinstance(have, dict):
            return f"{where} must be an object"
        for k in sorted(set(have) - set(want)):
            return f"{where} has an unexpected entry {k!r}"
        for k in want:
            if k not in have:
                return f"{where} lacks {k!r}"
            diff = _first_difference(have[k], want[k], f"{where}.{k}")
            if diff:
                return diff
        return None
    if isinstance(want, list):
        if not isinstance(have, list) or len(have) != len(want):
            return f"{where} must be a list of {len(want)} entries"
        for i, (h, w) in enumerate(zip(have, want, strict=True)):
            diff = _first_difference(h, w, f"{where}[{i}]")
            if diff:
                return diff
        return None
    if (type(have) is not type(want) and not (isinstance(want, float) and type(have) is int)) or have != want:
        return f"{where} is {have!r}, config.json implies {want!r}"
    return None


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


def _check_stats(state: dict[str, Any], file: Path, config: HapticLfdConfig) -> None:
    import torch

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


def load_processors(path: str | Path, config: HapticLfdConfig):
    """(preprocessor, postprocessor) of checkpoint `path` for its verified `config`."""
    path = Path(path)
    pipelines = make_haptic_lfd_pre_post_processors(config)
    states = []
    for pipeline, name in zip(pipelines, PROCESSOR_FILES, strict=True):
        file = path / name
        raw = _read_json(file)
        _check_steps_allowed(raw, file)
        want = pipeline.get_config()
        diff = _first_difference(raw, want, name)
        # A checkpoint saved before the rename step was added holds the same steps without it.
        legacy = {**want, "steps": [s for s in want["steps"] if s.get("registry_name") != RENAME_STEP]}
        if diff and legacy != want and _first_difference(raw, legacy, name) is None:
            diff = None
        if diff:
            raise HapticLfdError(f"checkpoint {path}: {diff}")
        state = {}
        for step in want["steps"]:
            if "state_file" in step:  # a plain file name: want came from our own factory
                tensors = _open_safetensors(path / step["state_file"])
                _check_stats(tensors, path / step["state_file"], config)
                state[step["state_file"].removesuffix(".safetensors")] = tensors
        states.append(state)
    flat = [s for state in states for s in state.values()]
    if any(not np.array_equal(flat[0][k].numpy(), s[k].numpy(), equal_nan=True) for s in flat for k in _STAT_KEYS):
        raise HapticLfdError(f"checkpoint {path}: the pre- and post-processor statistics differ")
    for pipeline, state in zip(pipelines, states, strict=True):
        pipeline.load_state_dict(state)
    return pipelines


def load_checkpoint(path: str | Path):
    """(policy, preprocessor, postprocessor) of a verified haptic_lfd checkpoint folder."""
    from .modeling_haptic_lfd import HapticLfdPolicy

    config = read_config(path)
    policy = HapticLfdPolicy.from_pretrained(path, config=config)
    return (policy, *load_processors(path, config))

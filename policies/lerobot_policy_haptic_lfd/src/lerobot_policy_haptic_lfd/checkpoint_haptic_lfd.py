"""Reading a haptic_lfd checkpoint folder's files, each checked before anything in it is used: the
leaf the policy (modeling_haptic_lfd) and its processors (processor_haptic_lfd) load through.

Loading never runs code from the folder: LeRobot's DataProcessorPipeline.from_pretrained imports
and calls whatever `class` a processor JSON names, so the processor files are never given to it.
Instead the pipelines are rebuilt from the (checked) config.json with this plugin's own factory,
the processor JSON must equal what that factory would have written (so only the allow-listed steps
can appear: processor_haptic_lfd.load_processors), and only the statistics are read from the
folder, through safetensors. Weights are read through safetensors only after their names, shapes
and dtypes match config.json (so a tampered size cannot allocate more than the file holds). Every
file read must be the folder's own: a symlink resolving outside the folder is refused. Every
defect is one HapticLfdError.

    read_config(path) -> HapticLfdConfig                   (here)
    check_weights(path, want)                              (here; want from modeling_haptic_lfd)
    load_processors(path, config) -> (pre, post)           (processor_haptic_lfd)
    load_checkpoint(path) -> (policy, pre, post)           (modeling_haptic_lfd)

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

import draccus
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from safetensors import SafetensorError, safe_open
from safetensors.torch import load

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"  # lerobot.utils.constants.SAFETENSORS_SINGLE_FILE
PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")
# Fields a checkpoint written before they existed lacks; their defaults apply.
_FIELDS_ADDED_LATER = frozenset({"pretrained_encoder", "architecture", "hidden_dim", "motion_decoder"})


def own_file(path: Path) -> Path:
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


def read_json(path: Path) -> Any:
    own_file(path)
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
    if not own_file(path / CONFIG_FILE).is_file():
        raise HapticLfdError(f"{path} is not a policy checkpoint folder (no {CONFIG_FILE})")
    raw = read_json(path / CONFIG_FILE)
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
    path = Path(path)
    check_checkpoint_type(path)
    raw = dict(read_json(path / CONFIG_FILE))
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
        config: HapticLfdConfig = draccus.decode(HapticLfdConfig, raw)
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
def open_safetensors(path: Path) -> dict[str, torch.Tensor]:
    """All tensors of a safetensors file (never pickle), or one error for a missing/garbled file.
    Read into memory, not mmapped: a file truncated under a mapping would kill the process."""
    own_file(path)
    if not path.is_file():
        raise HapticLfdError(f"checkpoint {path.parent} has no {path.name}")
    try:
        return load(path.read_bytes())
    except (SafetensorError, OSError, ValueError) as err:
        raise HapticLfdError(f"{path} is not a readable safetensors file ({err})") from None


def header_shapes(path: Path) -> dict[str, tuple[tuple[int, ...], str]]:
    """{name: (shape, dtype)} from the safetensors header only (no tensor data read)."""
    own_file(path)
    if not path.is_file():
        raise HapticLfdError(f"checkpoint {path.parent} has no {path.name}")
    try:
        with safe_open(path, framework="pt") as f:
            return {k: (tuple(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()}  # noqa: SIM118 safe_open has keys() but no __iter__
    except (SafetensorError, OSError, ValueError) as err:
        raise HapticLfdError(f"{path} is not a readable safetensors file ({err})") from None


def check_weights(path: str | Path, want: dict[str, tuple[tuple[int, ...], str]]) -> None:
    """model.safetensors holds exactly the parameters `want` names ({name: (shape, dtype)}: the
    policy's, as config.json implies them), all finite."""
    file = Path(path) / WEIGHTS_FILE
    have = header_shapes(file)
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
    for name, t in open_safetensors(file).items():
        if not torch.isfinite(t).all():
            raise HapticLfdError(f"{file}: {name} contains NaN or inf values")


# ------------------------------------------------------------------------------------------------
# policy_preprocessor.json, policy_postprocessor.json (checked by processor_haptic_lfd.load_processors)
# ------------------------------------------------------------------------------------------------
def first_difference(have: Any, want: Any, where: str) -> str | None:
    """Where a file's JSON `have` first differs from `want` (what this plugin would have written), or None."""
    if isinstance(want, dict):
        if not isinstance(have, dict):
            return f"{where} must be an object"
        for k in sorted(set(have) - set(want)):
            return f"{where} has an unexpected entry {k!r}"
        for k in want:
            if k not in have:
                return f"{where} lacks {k!r}"
            diff = first_difference(have[k], want[k], f"{where}.{k}")
            if diff:
                return diff
        return None
    if isinstance(want, list):
        if not isinstance(have, list) or len(have) != len(want):
            return f"{where} must be a list of {len(want)} entries"
        for i, (h, w) in enumerate(zip(have, want, strict=True)):
            diff = first_difference(h, w, f"{where}[{i}]")
            if diff:
                return diff
        return None
    if (type(have) is not type(want) and not (isinstance(want, float) and type(have) is int)) or have != want:
        return f"{where} is {have!r}, config.json implies {want!r}"
    return None

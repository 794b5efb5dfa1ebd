"""Robot and demonstrator configs from command-line `key=value` options: each value decoded to its
dataclass field's type the way LeRobot's own command line (draccus) reads `--robot.key=value`,
and every bad option refused as one HapticlogError line naming it."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


def _tuple_length(field_type: Any) -> int | None:
    """N for a field of type tuple[float, ...N times] (or that | None), else None."""
    import typing

    for kind in (field_type, *typing.get_args(field_type)):
        if typing.get_origin(kind) is tuple:
            args = typing.get_args(kind)
            return None if Ellipsis in args else len(args)
    return None


_EXAMPLES = ("0.55", "0.0", "0.2")


def _decode_option(key: str, value: object, field_type: Any, flag: str) -> Any:
    """One option value as its field's type, the way LeRobot's command line (draccus) reads
    `--robot.key=value`: the text is read as YAML, then decoded to the type. A pair or triple of
    numbers may also be written plainly, `centre=0.55,0.0`, as well as `centre=[0.55, 0.0]`."""
    import draccus
    from draccus.cfgparsing import parse_string
    from draccus.utils import DecodingError, stringify_type

    raw = value
    length = _tuple_length(field_type)
    if isinstance(value, str) and field_type not in (str, str | None, Path, Path | None):
        try:
            raw = parse_string(value)
        except Exception:  # not YAML: let the decoder say what it expected
            raw = value
        if length is not None and isinstance(raw, str) and "," in raw:  # 0.55,0.0 (YAML reads it as text)
            raw = [part.strip() for part in raw.split(",")]
    expected = stringify_type(field_type)
    if length is not None:
        example = ",".join(_EXAMPLES[:length]) if length <= len(_EXAMPLES) else "..."
        none = " (or null)" if type(None) in getattr(field_type, "__args__", ()) else ""
        expected = f"{length} numbers separated by commas, e.g. {key}={example}{none}"
    if isinstance(raw, bool) and field_type in (int, float, int | None, float | None):
        raise HapticlogError(f"{flag} {key}={value}: expected {expected}, not a boolean")
    try:
        decoded = draccus.decode(field_type, raw)
    except DecodingError:
        raise HapticlogError(f"{flag} {key}={value}: expected {expected}") from None
    numbers = decoded if isinstance(decoded, (tuple, list)) else (decoded,)
    if any(isinstance(v, float) and not math.isfinite(v) for v in numbers):
        raise HapticlogError(f"{flag} {key}={value}: expected a finite number")
    return decoded


def config_from_options[T: DataclassInstance](
    config_class: type[T], options: dict[str, Any], flag: str, what: str
) -> T:
    """`config_class(**options)` for a dataclass config, each option checked first: an unknown
    key, a value that does not decode to the field's type, or NaN/inf is one HapticlogError
    naming the option and what it expects; so is what the config class itself refuses."""
    import typing

    fields = [f.name for f in dataclasses.fields(config_class) if f.init]
    types = typing.get_type_hints(config_class)
    decoded: dict[str, Any] = {}
    for key, value in options.items():
        if key not in fields:
            raise HapticlogError(f"{flag} {key}: {what} has no option {key!r}; its options are {', '.join(fields)}")
        decoded[key] = _decode_option(key, value, types[key], flag)
    if decoded.get("gui") is True:  # named as given: the window check elsewhere names --gui
        from hapticlog.robots.display import require_display

        require_display(
            f"{flag} gui=true (PyBullet's 3D window)", f"drop {flag} gui=true, or run where there is a screen"
        )
    try:
        return config_class(**decoded)
    except (TypeError, ValueError) as err:
        raise HapticlogError(f"{flag}: {what}: {err}") from None


def parse_options(pairs: list[str], flag: str = "--robot-option") -> dict[str, str]:
    """`key=value` pairs, values kept as text: config_from_options below decodes
    each to its field's type (as LeRobot's own command line does) and says which one is wrong."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise HapticlogError(f"{flag}: expected key=value, got {pair!r}")
        if key in out:
            raise HapticlogError(f"{flag} {key} is given twice")
        out[key] = value
    return out

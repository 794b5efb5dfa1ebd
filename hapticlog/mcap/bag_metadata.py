"""The `hapticlog` metadata record `export mcap` writes into a bag (hapticlog.mcap.write), read
back on import: the sponge label, the robot type, and the episode layout (kind, frames) that a
`--no-phase` bag is split by and an import's chosen kind is checked against."""

from __future__ import annotations

import json
from pathlib import Path

from hapticlog.dataset.robot_names import NAME_RULE, is_robot_type
from hapticlog.episode import DEMO_FRAMES, EXPLORATION_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.sponges import Sponge

METADATA_RULE = "bag's hapticlog metadata"


def bag_sponge(metadata: dict[str, dict[str, str]], path: str | Path) -> Sponge | None:
    """The sponge in the bag's `hapticlog` metadata record (JSON, as `export mcap` writes it)."""
    text = metadata.get("hapticlog", {}).get("sponge")
    if text is None:
        return None
    try:
        return Sponge.from_json(json.loads(text))
    except ValueError as err:  # json.JSONDecodeError is one
        raise HapticlogError(
            f"{path}: the sponge in its hapticlog metadata ({text[:80]!r}) is not a sponge record ({err}); "
            "pass --sponge"
        ) from None


def bag_robot(metadata: dict[str, dict[str, str]], path: str | Path) -> str | None:
    """The robot in the bag's `hapticlog` metadata record (JSON text, as `export mcap` writes it)."""
    text = metadata.get("hapticlog", {}).get("robot")
    if text is None:
        return None
    try:
        name = json.loads(text)
    except ValueError:  # json.JSONDecodeError is one
        name = None
    if not is_robot_type(name):
        raise HapticlogError(
            f"{path}: the robot in its hapticlog metadata ({text[:80]!r}) is not a robot type name ({NAME_RULE}); "
            "pass --robot-type NAME"
        )
    return name


def bag_layout(metadata: dict[str, dict[str, str]]) -> tuple[str, int] | None:
    """(kind, frames) of the episode the bag's `hapticlog` metadata describes (what `export mcap`
    writes), when it is 400 or 2400 frames (an exploration, or one followed by the wipe); else None."""
    meta = metadata.get("hapticlog", {})
    try:
        frames, kind = json.loads(meta["frames"]), json.loads(meta["kind"])
    except (KeyError, ValueError, TypeError):
        return None
    if frames not in (EXPLORATION_FRAMES, DEMO_FRAMES):
        return None
    return str(kind), frames


def kind_layout(metadata: dict[str, dict[str, str]]) -> tuple[str, int] | None:
    """The metadata's (kind, frames) when it names an exploration or a demo: what the import's kind is checked against."""
    layout = bag_layout(metadata)
    return layout if layout is not None and layout[0] in ("exploration", "demo") else None

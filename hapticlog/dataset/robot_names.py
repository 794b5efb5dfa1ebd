"""LeRobot `robot_type` names as hapticlog writes them into a dataset's meta/info.json.

Kept free of heavy imports so the CLI can show the default in its help (`import mcap --robot-type`).
"""

from __future__ import annotations

import re
from typing import Any, TypeGuard

from hapticlog.errors import HapticlogError

# The robot_type of a dataset whose robot nobody named (an MCAP bag without `--robot-type` or
# robot metadata): LeRobot's field holds a name, and this one says it is not known.
UNKNOWN_ROBOT = "unknown"
# What `import mcap` wrote before it took the robot from the bag or --robot-type: the import's
# source, not a robot; `export mcap` does not pass it on as one.
LEGACY_MCAP_ROBOT = "mcap"
# LeRobot's robot types are registry names (so100_follower, koch_follower, franka_fr3): letters,
# digits, '_', '-' and '.', starting with a letter or digit.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


NAME_RULE = "letters, digits, '_', '-' and '.', starting with a letter or digit, at most 64 characters"


def is_robot_type(name: object) -> TypeGuard[str]:
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


def check_robot_type(name: object, what: str) -> str:
    """`name` if it is a robot type name (NAME_RULE), else refused in one line naming `what`."""
    if not is_robot_type(name):
        raise HapticlogError(
            f"{what} {name!r} is not a robot type name: {NAME_RULE} (LeRobot's robot_type, e.g. franka_fr3)"
        )
    assert isinstance(name, str)
    return name


def robot_type_of(recording: dict[str, Any] | None) -> str:
    """LeRobot's `robot_type` of a new dataset: the robot that recorded it (`recording["robot"]`),
    else UNKNOWN_ROBOT ("unknown"). Not the source it was imported from: "mcap" is no robot, and
    LeRobot's tools and `hapticlog dataset` read robot_type as the robot's name."""
    recording = recording or {}
    return str(recording.get("robot") or UNKNOWN_ROBOT)

"""ROS 2 names in bags: topic names and frame ids, checked on export and on import (docs/mcap.md).

A bag records fully qualified topic names (rosbag2 stores them resolved), so a topic here follows
ROS 2's rules for a fully qualified name (https://design.ros2.org/articles/topic_and_service_names.html,
as rmw_validate_full_topic_name applies them): not empty, starts with `/`, only `A-Z a-z 0-9 _ /`
(the `~` and `{}` substitutions are resolved before a name is recorded), no `//`, not ending in
`/`, and no token starting with a digit. A frame id (tf2) is a name relative to no namespace: the
same characters and token rules, and not starting with `/` (tf2 refuses such frame ids).
"""

from __future__ import annotations

import re

from hapticlog.errors import HapticlogError

_ALLOWED = re.compile(r"[A-Za-z0-9_/]")


def _problem(name: object, absolute: bool) -> str | None:
    if not isinstance(name, str) or not name:
        return "it is empty"
    bad = sorted({c for c in name if not _ALLOWED.fullmatch(c)})
    if bad:
        return f"it contains {''.join(bad)!r} (only letters, digits, '_' and '/' are allowed)"
    if absolute and not name.startswith("/"):
        return "a bag's topic names are fully qualified: it must start with '/'"
    if not absolute and name.startswith("/"):
        return "it starts with '/' (tf2 refuses such frame ids)"
    if "//" in name:
        return "it contains '//'"
    if name.endswith("/"):
        return "it ends with '/'"
    digit = next((token for token in name.split("/") if token[:1].isdigit()), None)
    if digit is not None:
        return f"its token {digit!r} starts with a digit"
    return None


def check_topic_name(name: object, what: str) -> str:
    """`name` if it is a valid fully qualified ROS 2 topic name, else one HapticlogError naming `what`."""
    problem = _problem(name, absolute=True)
    if problem:
        raise HapticlogError(
            f"{what} {name!r} is not a valid ROS 2 topic name: {problem} (ROS 2's naming rules: docs/mcap.md)"
        )
    return str(name)


def check_frame_id(frame_id: object, what: str) -> str:
    """`frame_id` if it is a valid ROS 2 (tf2) frame id, else one HapticlogError naming `what`."""
    problem = _problem(frame_id, absolute=False)
    if problem:
        raise HapticlogError(
            f"{what} {frame_id!r} is not a valid ROS 2 frame id: {problem} (ROS 2's naming rules: docs/mcap.md)"
        )
    return str(frame_id)

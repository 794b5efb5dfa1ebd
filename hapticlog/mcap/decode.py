"""Decoding CDR messages: a fast path for the fixed-layout WrenchStamped and PoseStamped\n(struct unpacking of the float64 fields) and the stamp of a decoded message."""

from __future__ import annotations

import struct
from typing import Any

from hapticlog.mcap.messages import POSE_TYPE, WRENCH_TYPE


class FlatMessage:
    """A decoded header-plus-floats message (WrenchStamped, PoseStamped) from `fast_decode`."""

    __slots__ = ("floats", "frame_id", "nanosec", "sec")

    def __init__(self, sec: int, nanosec: int, frame_id: str, floats: tuple[float, ...]) -> None:
        self.sec, self.nanosec, self.frame_id, self.floats = sec, nanosec, frame_id, floats


# float64 count after the std_msgs/Header of the fixed-layout types (pose: position + orientation)
FAST_FLOATS = {WRENCH_TYPE: 6, POSE_TYPE: 7}


def fast_decode(data: bytes, n_floats: int) -> FlatMessage | None:
    """Decode little-endian CDR `Header + n float64` without the generic decoder (10x faster).

    Returns None unless the payload is exactly that layout (then the generic decoder is used)."""
    if len(data) < 16 or data[0] != 0 or data[1] != 1:  # encapsulation: CDR little endian only
        return None
    sec, nanosec, length = struct.unpack_from("<iII", data, 4)
    if length == 0 or 16 + length > len(data):
        return None
    end = 12 + length  # relative to the CDR body at offset 4
    start = end + (-end) % 8
    if len(data) - 4 - start - 8 * n_floats not in range(4):  # allow 0..3 trailing pad bytes
        return None
    frame_id = data[16 : 16 + length - 1].decode("utf-8", errors="replace")
    return FlatMessage(sec, nanosec, frame_id, struct.unpack_from(f"<{n_floats}d", data, 4 + start))


def stamp_ns(msg: Any) -> int:  # a FlatMessage, or mcap_ros2's decoded message (dynamic attributes)
    if isinstance(msg, FlatMessage):
        return msg.sec * 1_000_000_000 + msg.nanosec
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)

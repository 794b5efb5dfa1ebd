"""The configuration of the LeRobot robot type `franka_fr3` (a Franka Research 3 through franky, the
driver in hapticlog.robots.franka_fr3.franka_fr3) and its validation: every value is checked here,
when the config is made, before anything connects (docs/robots.md)."""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import socket
from collections.abc import Iterable
from typing import SupportsFloat

from lerobot.robots.config import RobotConfig

from hapticlog.errors import HapticlogError
from hapticlog.limits import SafetyLimits
from hapticlog.robots.netft import parse_address

# Collision thresholds above the replay's force limit: hapticlog's monitor (hold, then lift clear) acts
# first; the arm's reflex (a hard stop) only if the force overshoots between two 10 ms checks.
REFLEX_MARGIN = 1.25
# m, base-frame z of a table the FR3 can wipe face down: an arm on the table itself has it near 0,
# one on a pedestal below 0 (its reach is 855 mm, Franka's FR3 datasheet)
TABLE_RANGE = (-0.5, 0.7)
# libfranka's documented ranges for Cartesian impedance (franka::Robot::setCartesianImpedance):
# translation 10-3000 N/m, rotation 1-300 N m/rad
MAX_STIFFNESS, MAX_ROTATIONAL_STIFFNESS = 3000.0, 300.0
# FR3 joint torque limits, N m (Franka's FR3 robot and interface specifications): no collision
# threshold above them
JOINT_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
# hapticlog's ceiling on the force reflex: the paper's demonstrations press tens of newtons, and a
# sponge pressed past 100 N is a collision, not a wipe
MAX_FORCE_LIMIT = 100.0


@RobotConfig.register_subclass("franka_fr3")
@dataclasses.dataclass
class FrankaFR3Config(RobotConfig):  # type: ignore[misc]  # LeRobot is untyped
    host: str = "172.16.0.2"  # the arm's FCI address (Franka's default for the control box)
    execute: bool = False  # dry run unless true: connected and read, never moved
    # m, base-frame z of the table top: required (no default a real table could silently disagree with);
    # measure it by touching the table with the sponge face
    table_height: float | None = None
    # the workspace box (m, base frame); None: the table footprint, 4 cm below to 30 cm above its top
    box_min: tuple[float, float, float] | None = None
    box_max: tuple[float, float, float] | None = None
    tool_offset: float = 0.04  # m from franky's end-effector frame to the sponge face (the sponge's thickness)
    home_x: float = 0.55  # m, where connect() puts the face (execute only): over the table, like the sim's home
    home_y: float = 0.0
    home_clearance: float = 0.01  # m above the table top at home (the exploration descends at most 20 mm)
    # N, franky's force collision threshold (the arm's reflex); a replay's force limit may be at most
    # force_limit / REFLEX_MARGIN (60 N: hapticlog's default), so hapticlog's soft stop comes first
    force_limit: float = 75.0
    torque_limit: float = 20.0  # N m, franky's joint-torque collision threshold
    stiffness: float = 3000.0  # N/m, translational impedance while tracking (Franka's recommended maximum)
    rotational_stiffness: float = 150.0  # N m/rad, holds the face down
    max_relative_target: float = (
        0.0025  # m per 10 ms step (0.25 m/s, hapticlog's speed limit): longer steps are clipped
    )
    realtime: str = (
        "auto"  # auto: enforce libfranka's real-time requirement unless the host is loopback; enforce; ignore
    )
    home_dynamics: float = 0.1  # franky's relative dynamics factor for the motion home
    # a wrist F/T sensor instead of libfranka's estimate: netft:HOST[:PORT] (ATI Net F/T, RDT over UDP)
    ft_sensor: str | None = None
    ft_counts_per_force: float = 1e6  # the sensor's calibration (its web page: "counts per force")
    ft_counts_per_torque: float = 1e6
    ft_yaw_deg: float = 0.0  # the sensor frame's rotation about the end-effector z axis, degrees

    @property
    def enforces_realtime(self) -> bool:
        """libfranka's real-time requirement is enforced: `enforce`, or `auto` on a real arm (not
        loopback). Where it is not (a simulator), the caller's thread scheduling is also kept."""
        return self.realtime == "enforce" or (self.realtime == "auto" and not _is_loopback(self.host))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.table_height is None:
            raise ValueError(
                "table_height is required for a real arm: the base-frame z of the table top in metres "
                "(touch the table with the sponge face and read z)"
            )
        if not (math.isfinite(self.table_height) and TABLE_RANGE[0] <= self.table_height <= TABLE_RANGE[1]):
            raise ValueError(
                f"table_height must be within {TABLE_RANGE[0]} .. {TABLE_RANGE[1]} m of the arm's base "
                f"(the FR3's face-down reach), got {self.table_height}"
            )
        if self.realtime not in ("auto", "enforce", "ignore"):
            raise ValueError(f"realtime={self.realtime!r}: use auto, enforce or ignore")
        if self.realtime == "ignore" and not _is_loopback(self.host):
            raise ValueError(
                f"realtime=ignore is only for a simulator on a loopback address; {self.host} is a real arm, "
                "which libfranka must drive from a real-time kernel (docs/robots.md)"
            )
        for name, ceiling in (
            ("tool_offset", 0.3),
            ("force_limit", MAX_FORCE_LIMIT),
            ("torque_limit", max(JOINT_TORQUE_LIMITS)),
            ("stiffness", MAX_STIFFNESS),
            ("rotational_stiffness", MAX_ROTATIONAL_STIFFNESS),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= ceiling):
                raise ValueError(f"{name} must be a positive number at most {ceiling:g}, got {value}")
        if not (0 < self.max_relative_target <= 0.0025):
            raise ValueError(f"max_relative_target must be in (0, 0.0025] m per step, got {self.max_relative_target}")
        if not (0 < self.home_dynamics <= 1):
            raise ValueError(f"home_dynamics must be in (0, 1], got {self.home_dynamics}")
        if not (0 < self.home_clearance <= 0.02):
            raise ValueError(
                f"home_clearance must be in (0, 0.02] m (the exploration descends at most 20 mm), got {self.home_clearance}"
            )
        if self.ft_sensor is not None:
            parse_address(self.ft_sensor)
        for name in ("ft_counts_per_force", "ft_counts_per_torque"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive finite number, got {getattr(self, name)}")
        box = self.limits()  # the box: refused here, before anything connects
        home = (self.home_x, self.home_y, self.table_height + self.home_clearance)
        if not box.in_box(home):
            raise ValueError(
                f"the home position {[round(v, 4) for v in home]} m is outside the workspace box "
                f"{_rounded(box.box_min)} .. {_rounded(box.box_max)} m; move home_x/home_y or the box"
            )

    def limits(self) -> SafetyLimits:
        """The driver's own box (its default as hapticlog's replay box on this table)."""
        assert self.table_height is not None  # required (__post_init__)
        table = SafetyLimits.for_table(self.table_height)
        lo = table.box_min if self.box_min is None else self.box_min
        hi = table.box_max if self.box_max is None else self.box_max
        try:
            return dataclasses.replace(table, box_min=lo, box_max=hi)
        except HapticlogError as err:
            raise ValueError(str(err)) from None


def _rounded(v: Iterable[SupportsFloat]) -> list[float]:
    return [round(float(x), 4) for x in v]


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False

"""What hapticlog needs of a robot, stated once as typing Protocols instead of `hasattr` probes in
the recorder, the player and the exploration. Any LeRobot `Robot` with position actions x, y, z
and observations x, y, z, fx..tz is an `ArmRobot`; a real arm whose driver offers a
gravity-compensation mode is a `KinaestheticRobot` (docs/robots.md); hapticlog's simulators are
`SimulatedRobot`s as well. Checked with isinstance (runtime_checkable, which in Python 3.12 looks
attributes up statically: a property is never called by the check)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hapticlog.episode import POSITION_NAMES, WRENCH_NAMES, xyz
from hapticlog.errors import HapticlogError

OBSERVATION_NAMES = (*POSITION_NAMES, *WRENCH_NAMES)
# A simulated hand in kinaesthetic mode: the measurement it feels -> where it moves the flange next.
Follower = Callable[[dict[str, float]], Any]


def action_xyz(action: Any) -> npt.NDArray[np.float64]:
    """An arm's position action ({"x", "y", "z"}, or a 3-sequence) as a finite (3,) array, or one
    HapticlogError naming the missing key or the non-finite value."""
    if isinstance(action, dict):
        try:
            out = xyz(action)
        except KeyError as err:
            raise HapticlogError(f"action is missing {err.args[0]!r}; expected keys x, y, z") from None
    else:
        out = np.asarray(action, dtype=float).reshape(3)
    if not np.isfinite(out).all():
        raise HapticlogError(f"action {out.tolist()} is not finite")
    return out


def clip_step(
    previous: npt.NDArray[np.float64], target: npt.NDArray[np.float64], limit: float
) -> tuple[npt.NDArray[np.float64], float]:
    """`target`, moved back along the line from `previous` to at most `limit` (m) from it (LeRobot's
    `max_relative_target`, as its own arms clip), and the length of the step asked for."""
    step = target - previous
    length = float(np.linalg.norm(step))
    clipped = previous + step * (limit / length) if length > limit else target
    return clipped, length


class NeedsNoCalibration:
    """LeRobot's calibration hooks for a device with nothing to calibrate: the simulated arm, the
    Franka FR3 (it knows its joint offsets), and the simulated demonstrator (a LeRobot teleoperator,
    plugins/lerobot_teleoperator_hapticlog)."""

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass


class ArmFeatures:
    """The features every hapticlog arm declares, as LeRobot's Robot properties (its loops and
    dataset writers read them): position actions, position and wrench observations, all floats."""

    @property
    def observation_features(self) -> dict[str, type]:
        return dict.fromkeys(OBSERVATION_NAMES, float)

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(POSITION_NAMES, float)


@runtime_checkable
class ArmRobot(Protocol):
    """Explores and plays motions: `send_action({"x", "y", "z"})` advances one 10 ms period;
    `get_observation()` gives {"x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"} in hapticlog's
    world-aligned wrench convention (docs/simulation.md)."""

    @property
    def is_connected(self) -> bool: ...

    def connect(self, calibrate: bool = True) -> None: ...

    def disconnect(self) -> None: ...

    def get_observation(self) -> dict[str, Any]: ...

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]: ...


@runtime_checkable
class KinaestheticRobot(ArmRobot, Protocol):
    """Can be guided by hand: while the mode is on, every get_observation() is a measurement of
    where the person moved the arm. `follower` is the simulated hand (None on a real arm)."""

    def start_kinaesthetic(self, follower: Follower | None = None) -> None: ...

    def stop_kinaesthetic(self) -> None: ...


@runtime_checkable
class SimulatedRobot(KinaestheticRobot, Protocol):
    """A simulator: the sponge is set by the program and a reset is exact and deterministic."""

    def set_sponge(self, sponge: Any) -> None: ...

    def reset_to_home(self) -> None: ...


@runtime_checkable
class HomingRobot(Protocol):
    """A real arm that can go to its start pose above the sponge by itself and zero its wrench there:
    called before each exploration (hapticlog.record.exploration), where a simulator resets instead."""

    def go_home(self) -> None: ...

    def tare(self) -> None: ...


@runtime_checkable
class ForceReflexRobot(Protocol):
    """Has a force reflex of its own (a real arm's collision thresholds): the player sets it from the
    replay's force limit before anything moves, so the arm's hard stop backs hapticlog's soft one."""

    def set_force_reflex(self, max_force: float) -> None: ...


def is_a(robot: object, protocol: type) -> bool:
    """isinstance(robot, protocol), looking through a transparent proxy (robots.pacing.PacedRobot
    exposes what it wraps as `wrapped`)."""
    return isinstance(getattr(robot, "wrapped", robot), protocol)

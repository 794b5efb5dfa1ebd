"""Real-time pacing of a 100 Hz control loop, and the period jitter it achieved.

A real arm must be commanded (and a kinaesthetic demonstration sampled) once per 10 ms; the
simulated arm may run as fast as it can. `PacedRobot` wraps any LeRobot `Robot` so that every
control tick (a `send_action`, or a `get_observation` while the arm is in kinaesthetic mode) starts
on the next 10 ms boundary of a monotonic clock; `Pacer.report()` gives p50/p99/max of the real
periods. Deadlines are absolute (t0 + k * period), so one late tick does not shift later ones.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from hapticlog.episode import FPS
from hapticlog.robots.protocol import ArmRobot


@dataclasses.dataclass
class JitterReport:
    ticks: int
    period_ms: float
    p50_ms: float
    p99_ms: float
    max_ms: float
    late_ticks: int  # ticks that started more than one period after their deadline

    def __str__(self) -> str:
        return (
            f"{self.ticks} ticks at {self.period_ms:.1f} ms: period p50 {self.p50_ms:.3f} ms, "
            f"p99 {self.p99_ms:.3f} ms, max {self.max_ms:.3f} ms, {self.late_ticks} late"
        )

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Pacer:
    def __init__(self, hz: float = FPS) -> None:
        self.period = 1.0 / hz
        self._next: float | None = None
        self._stamps: list[float] = []
        self._late = 0

    def tick(self) -> None:
        now = time.perf_counter()
        if self._next is None:
            self._next = now
        else:
            self._next += self.period
            delay = self._next - now
            if delay > 0:
                # sleep most of the way, then spin the last half-millisecond for precision
                if delay > 0.0015:
                    time.sleep(delay - 0.001)
                while time.perf_counter() < self._next:
                    pass
            elif -delay > self.period:
                self._late += 1
                self._next = now  # resynchronise rather than bursting to catch up
        self._stamps.append(time.perf_counter())

    def report(self) -> JitterReport | None:
        if len(self._stamps) < 2:
            return None
        periods = np.diff(self._stamps) * 1000.0
        return JitterReport(
            ticks=len(self._stamps),
            period_ms=self.period * 1000.0,
            p50_ms=float(np.percentile(periods, 50)),
            p99_ms=float(np.percentile(periods, 99)),
            max_ms=float(periods.max()),
            late_ticks=self._late,
        )


class PacedRobot:
    """A transparent proxy over a Robot that paces its control ticks to `hz`."""

    def __init__(self, robot: ArmRobot, hz: float = FPS) -> None:
        self._robot = robot
        self.pacer = Pacer(hz)

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        self.pacer.tick()
        return self._robot.send_action(action)

    def get_observation(self) -> dict[str, Any]:
        if getattr(self._robot, "kinaesthetic", False):
            self.pacer.tick()
        return self._robot.get_observation()

    @property
    def wrapped(self) -> ArmRobot:
        """The paced robot (hapticlog.robots.protocol.is_a looks through the proxy with it)."""
        return self._robot

    def __getattr__(self, name: str) -> Any:  # a transparent proxy: whatever the robot has
        return getattr(self._robot, name)

"""franka_fr3's faults: franky's exceptions and a stopped controller as one `ArmFault` line, the
control box's reachability checked before libfranka's own minute-long wait, and, on a simulator,
the calling thread's scheduling restored after each call into libfranka."""

from __future__ import annotations

import os
import socket
from types import TracebackType
from typing import Literal

from hapticlog.errors import HapticlogError

FCI_COMMAND_PORT = 1337  # libfranka's TCP command port on the control box
CONNECT_TIMEOUT = 3.0  # s, the reachability check before libfranka's own (which waits about a minute)


class ArmFault(HapticlogError):
    """The arm stopped on its own (a reflex, a controller error) or the connection to it was lost."""


class FrankyFaults:
    """franky's exceptions (network, control, realtime, command) inside a block as one ArmFault line.

    With real-time relaxed (a simulator on loopback), also the calling thread's scheduling: libfranka
    puts the thread that calls it under SCHED_FIFO 99 whenever it can (as root it can), and that
    thread, and every thread and process it starts afterwards, then runs ahead of everything else on
    the machine (in the test suite: the whole pytest worker, starving the other one). A real arm
    keeps what libfranka sets."""

    def __init__(self, host: str, doing: str, keep_scheduling: bool = False) -> None:
        self.host, self.doing = host, doing
        self._scheduling = (os.sched_getscheduler(0), os.sched_getparam(0)) if keep_scheduling else None

    def __enter__(self) -> FrankyFaults:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> Literal[False]:
        if self._scheduling is not None and os.sched_getscheduler(0) != self._scheduling[0]:
            os.sched_setscheduler(0, *self._scheduling)
        if err is None or isinstance(err, HapticlogError) or not isinstance(err, Exception):
            return False
        import franky

        franky_errors = (franky.Exception, franky.NetworkException, franky.ControlException, RuntimeError)
        if not isinstance(err, franky_errors):
            return False
        lost = isinstance(err, franky.NetworkException) or is_connection_loss(str(err))
        if self.doing == "connecting":
            raise ArmFault(f"franka_fr3 at {self.host}: cannot connect: {one_line(err)}") from None
        what = "lost the connection" if lost else "failed"
        hint = ""
        if isinstance(err, franky.RealtimeException) or "realtime" in str(err).lower():
            hint = " (libfranka needs a real-time kernel on a real arm: docs/robots.md)"
        raise ArmFault(f"franka_fr3 at {self.host}: {self.doing} {what}: {one_line(err)}{hint}") from None


def check_reachable(host: str) -> None:
    """A TCP connection to the control box's command port, within CONNECT_TIMEOUT: a wrong address
    fails here in seconds, where libfranka would wait about a minute and blame the network."""
    try:
        with socket.create_connection((host, FCI_COMMAND_PORT), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as err:
        reason = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ArmFault(
            f"franka_fr3: cannot reach {host}:{FCI_COMMAND_PORT} within {CONNECT_TIMEOUT:g} s ({reason}); "
            "is host the control box's FCI address, the workstation on its network, FCI active in Desk?"
        ) from None


def is_connection_loss(reason: str) -> bool:
    """libfranka's words for a lost link (its UDP state stream timing out, a closed TCP socket)."""
    return any(w in reason.lower() for w in ("udp receive", "timeout", "network", "net exception", "connection"))


def one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:300]

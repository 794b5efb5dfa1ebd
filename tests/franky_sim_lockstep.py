"""franky-sim (MuJoCo, libfranka's protocol) stepped in lock with its client while a motion runs.

franky-sim steps its 1 kHz physics on the wall clock and, when the client's torque command for a tick
is late, applies the previous one again. A real control box would abort the motion after a few lost
packets (libfranka's communication_constraints_violation); franky-sim does not, so on a loaded CI
machine (two pytest workers on two cores) an impedance controller fed stale torques for tens of ms
goes unstable and the arm swings off (measured: 0.58 m and 0.88 m off the replay's last target, with
`lerobot-replay` exiting 0). The tests test the driver, not the scheduler: here each tick of a motion
waits for the client's answer to the last state, so the client always computes on the state it acts
on, whatever the machine's load. A client silent for LATE_S (stopped without saying so, or gone) is
not waited for again until it answers: the ticks then run on the wall clock, as idle ticks always do.

`--ticks-file PATH` keeps "SESSION TICK" in PATH (client connections so far, motion ticks of the
current one, every 100 ticks): a test stops something at a chosen point of a motion, by the arm's
clock, instead of after a sleep it hopes is long enough (FrankySim.wait_for_motion_tick).

Usage: python franky_sim_lockstep.py --hostname 127.x.y.z [--ticks-file PATH]"""

from __future__ import annotations

import os
import select
import sys

from franky_sim import run_server
from franky_sim.franka_robot_server import FrankaRobotServer

LATE_S = 0.2  # s; well under libfranka's UDP receive timeout, which a stopped client still runs


class Lockstep:
    def __init__(self, ticks_file: str | None) -> None:
        self.ticks_file = ticks_file
        self.session = 0  # client connections so far
        self.ticks = 0  # motion ticks in this session
        self.sock = None
        self.client_answers = True

    def before_commands(self, server: FrankaRobotServer) -> None:
        sock = server._FrankaServer__udp_socket  # franky-sim keeps it private (name-mangled)
        if sock is not None and sock is not self.sock:
            self.sock, self.session, self.ticks, self.client_answers = sock, self.session + 1, 0, True
            self._report()
        if sock is None or server.current_motion_id == 0:
            return
        self.ticks += 1
        if self.ticks % 100 == 0:
            self._report()
        ready, _, _ = select.select([sock], [], [], LATE_S if self.client_answers else 0.0)
        self.client_answers = bool(ready)

    def _report(self) -> None:
        if self.ticks_file is not None:
            part = f"{self.ticks_file}.part"
            with open(part, "w") as f:
                f.write(f"{self.session} {self.ticks}\n")
            os.replace(part, self.ticks_file)  # a reader never sees half a line


def main() -> int:
    args = sys.argv[1:]
    ticks_file = None
    if "--ticks-file" in args:
        i = args.index("--ticks-file")
        ticks_file = args[i + 1]
        del args[i : i + 2]
    lockstep = Lockstep(ticks_file)
    process_udp = FrankaRobotServer._process_udp_commands

    def process_udp_in_lockstep(self: FrankaRobotServer):
        lockstep.before_commands(self)
        return process_udp(self)

    FrankaRobotServer._process_udp_commands = process_udp_in_lockstep
    sys.argv = [sys.argv[0], "-s", "mujoco", *args]
    return run_server.main()


if __name__ == "__main__":
    sys.exit(main())

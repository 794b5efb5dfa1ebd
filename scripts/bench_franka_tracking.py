"""How well each of franky's ways of streaming a Cartesian path follows a 2000-frame wipe on franky-sim:
why franka_fr3 uses the streaming impedance controller (docs/robots.md).

    .venv/bin/python scripts/bench_franka_tracking.py [--host 127.0.0.5]

Starts a franky-sim server (MuJoCo, libfranka's protocol on a loopback address), then, one after the
other on the same server, commands the same 20 s circle (radius 4 cm, 5 s per turn, face down, 100 Hz):

* impedance: franka_fr3 as shipped (CartesianImpedanceTracker, 3000 N/m, velocity feed-forward);
* impedance, no feed-forward: the same controller given the target pose only;
* preempted motions: a new CartesianMotion (franky's Ruckig-planned motion) every 10 ms, asynchronous;
* waypoints: one CartesianWaypointMotion through every 10th frame.

Each row: the per-frame distance between measured and commanded position (mean, max, mm), or the
error franky raised. Timing matters (the server and the loop share the machine): run it on an idle one.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def circle(centre: np.ndarray) -> np.ndarray:
    t = np.arange(2000) / 100.0
    w = 2 * np.pi / 5.0
    return np.stack(
        [centre[0] + 0.04 * (np.cos(w * t) - 1), centre[1] + 0.04 * np.sin(w * t), np.full_like(t, centre[2])], 1
    )


def paced(n: int):
    t0 = time.perf_counter()
    for i in range(n):
        while time.perf_counter() < t0 + i * 0.01:
            time.sleep(0.0005)
        yield i


def run_driver(host: str, feed_forward: bool) -> np.ndarray:
    from hapticlog.robots.factory import make_robot_from_spec

    arm = make_robot_from_spec("franka_fr3", {"host": host, "table_height": "0.2"}, execute=True)
    arm.connect()
    try:
        path = circle(arm.home_position)
        measured = []
        for i in paced(len(path)):
            if feed_forward:
                arm.send_action(dict(zip("xyz", path[i], strict=True)))
            else:  # the same controller, given the target pose only
                arm._ensure_tracker(arm._arm)
                arm._tracker.set_target(arm._ee_pose(path[i]))
            o = arm.get_observation()
            measured.append([o["x"], o["y"], o["z"]])
        return np.linalg.norm(np.array(measured) - path, axis=1)
    finally:
        arm.disconnect()


def run_franky(host: str, kind: str) -> np.ndarray:
    import franky

    from hapticlog.robots.franka_fr3 import FACE_DOWN

    robot = franky.Robot(host, realtime_config=franky.RealtimeConfig.Ignore, relative_dynamics_factor=0.1)
    robot.recover_from_errors()
    ee = np.asarray(robot.current_pose.end_effector_pose.translation)
    path = circle(ee)
    measured = []
    if kind == "waypoints":
        robot.move(
            franky.CartesianWaypointMotion(
                [franky.CartesianWaypoint(franky.Affine(p.tolist(), list(FACE_DOWN))) for p in path[::10]]
            ),
            asynchronous=True,
        )
    for i in paced(len(path)):
        if kind == "preempted":
            robot.move(franky.CartesianMotion(franky.Affine(path[i].tolist(), list(FACE_DOWN))), asynchronous=True)
        measured.append(robot.current_pose.end_effector_pose.translation)
    robot.join_motion()
    return np.linalg.norm(np.array(measured) - path, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.5")
    args = parser.parse_args()
    log = Path(tempfile.mkdtemp()) / "franky_sim.log"
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "franky-sim"), "-s", "mujoco", "--hostname", args.host],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )
    try:
        while "Connect to the server" not in log.read_text():
            time.sleep(0.1)
        rows = [
            ("impedance (franka_fr3)", lambda: run_driver(args.host, True)),
            ("impedance, no feed-forward", lambda: run_driver(args.host, False)),
            ("preempted CartesianMotion", lambda: run_franky(args.host, "preempted")),
            ("CartesianWaypointMotion", lambda: run_franky(args.host, "waypoints")),
        ]
        print(f"{'mode':30s} {'mean mm':>8s} {'max mm':>8s}")
        for name, run in rows:
            try:
                err = run()
                print(f"{name:30s} {err.mean() * 1e3:8.2f} {err.max() * 1e3:8.2f}")
            except Exception as exc:  # franky's errors are the result for that mode
                print(f"{name:30s} failed: {' '.join(str(exc).split())[:100]}")
            time.sleep(1.0)
    finally:
        server.kill()


if __name__ == "__main__":
    main()

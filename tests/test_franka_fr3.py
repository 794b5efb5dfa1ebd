"""The franka_fr3 driver over libfranka's own network protocol, against a franky-sim server (MuJoCo, on a
loopback address of its own) that each test module starts and stops: connect, home, dry run, plan
refusals before motion, an open-loop replay of a recorded wipe with its tracking error, the replay
recorded as a LeRobot dataset, the guiding mode, the server killed mid-motion, and lerobot-replay.
franky-sim reports a zero external wrench and has no table or sponge: contact is not tested here."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hapticlog.errors import HapticlogError

BIN = Path(sys.executable).parent
LOCKSTEP = Path(__file__).with_name("franky_sim_lockstep.py")  # franky-sim, each motion tick waiting for its client
# 15 s of the arm's clock into a replay's connection: past the move home (under 5 s) and the approach,
# about half-way through the 20 s wipe
MID_WIPE_TICK = 15000


def _sigint_default() -> None:
    """In the child, before exec: Ctrl-C back to its default, so Python installs its handler even when
    this test runs under a harness that started it with SIGINT ignored (a background job of a
    non-interactive shell), which a child would otherwise inherit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class FrankySim:
    """A franky-sim server on its own loopback address, started and stopped by the test, stepped in lock
    with its client while a motion runs (franky_sim_lockstep.py says why)."""

    def __init__(self, log: Path) -> None:
        self.host = f"127.{random.randint(1, 254)}.{random.randint(1, 254)}.{random.randint(2, 254)}"
        self.log = log
        self.ticks_file = log.with_name("motion_ticks")
        self.proc: subprocess.Popen | None = None

    def start(self) -> FrankySim:
        out = open(self.log, "a")  # noqa: SIM115 (the server writes to it until stopped)
        self.proc = subprocess.Popen(
            [sys.executable, str(LOCKSTEP), "--hostname", self.host, "--ticks-file", str(self.ticks_file)],
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + 60
        while "Connect to the server" not in self.log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"franky-sim did not start:\n{self.log.read_text()[-2000:]}")
            time.sleep(0.1)
        return self

    def sessions(self) -> int:
        """Client connections the server has had so far."""
        return int(self.ticks_file.read_text().split()[0]) if self.ticks_file.exists() else 0

    def wait_for_motion_tick(self, session: int, tick: int, proc: subprocess.Popen, timeout: float = 240) -> None:
        """Until the server's `session`-th client has run `tick` motion ticks (ms of the arm's clock), while
        the client `proc` runs: a point in a motion found by the arm's clock, not by the wall's."""
        deadline = time.monotonic() + timeout
        while True:
            now = tuple(int(v) for v in self.ticks_file.read_text().split()) if self.ticks_file.exists() else (0, 0)
            if now >= (session, tick):
                return
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the client ended or stalled at motion tick {now}, before {(session, tick)}")
            time.sleep(0.05)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    server = FrankySim(tmp_path_factory.mktemp("franky_sim") / "server.log").start()
    yield server
    server.kill()


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from hapticlog.record.demos import record_demos
    from hapticlog.sponges import GRID

    root = tmp_path_factory.mktemp("demos") / "d"
    record_demos(root, [GRID["k2-f2"]], seed=0)
    return root


def _arm(host: str, **options):
    from hapticlog.robots.factory import make_robot_from_spec

    return make_robot_from_spec("franka_fr3", {"host": host, "table_height": "0.2", **options})


def _xyz(obs: dict) -> np.ndarray:
    return np.array([obs["x"], obs["y"], obs["z"]])


def _replay_args(host: str) -> list[str]:
    """`hapticlog replay` on the FR3 at `host`, on franky-sim's table height (before --dataset etc.)."""
    return ["replay", "--robot", "franka_fr3", "--robot-option", f"host={host}", "--robot-option", "table_height=0.2"]


def _hl(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "hapticlog"), *args], capture_output=True, text=True, timeout=timeout)


def test_dry_run_connects_reads_and_refuses_to_move(sim):
    arm = _arm(sim.host)
    arm.connect()
    try:
        obs = arm.get_observation()
        assert set(obs) == {"x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"}
        before = _xyz(obs)
        with pytest.raises(HapticlogError, match=r"dry run \(execute=false\).*--robot.execute=true"):
            arm.send_action({"x": before[0], "y": before[1], "z": before[2] - 0.001})
        with pytest.raises(HapticlogError, match="dry run"):
            arm.start_kinaesthetic()
        time.sleep(0.2)
        assert np.linalg.norm(_xyz(arm.get_observation()) - before) < 1e-4  # nothing moved
        assert not arm._arm.is_in_control  # no controller was ever started
    finally:
        arm.disconnect()


def test_connect_goes_home_and_an_unsafe_plan_is_refused_before_motion(sim):
    from hapticlog.replay.player import default_limits, replay_motion
    from hapticlog.replay.safety import SafetyError

    arm = _arm(sim.host, execute="true")
    arm.connect()
    try:
        home = _xyz(arm.get_observation())
        assert np.linalg.norm(home - arm.home_position) < 2e-3, (home, arm.home_position)
        assert abs(arm.get_observation()["fz"]) < 1e-9  # tared (franky-sim's wrench is zero anyway)
        # the box: a motion leaving the table's footprint, refused by hapticlog's plan check
        away = np.linspace(home, home + np.array([0.5, 0.0, 0.0]), 400)
        with pytest.raises(SafetyError, match="leaves the workspace box at frame 280"):
            replay_motion(arm, away, default_limits(arm))
        # and a target outside the driver's own box, refused by the driver itself (lerobot-replay's path)
        with pytest.raises(
            HapticlogError,
            match=r"is outside the workspace box \[0.3, -0.4, 0.16\] .. \[0.9, 0.4, 0.5\] m .*nothing was sent",
        ):
            arm.send_action({"x": 1.5, "y": 0.0, "z": home[2]})
        time.sleep(0.2)
        assert np.linalg.norm(_xyz(arm.get_observation()) - home) < 1e-4
        assert not arm._arm.is_in_control
    finally:
        arm.disconnect()


def test_a_step_above_the_speed_limit_is_an_option_refused():
    with pytest.raises(HapticlogError, match="max_relative_target"):
        _arm("127.0.0.1", max_relative_target="0.01")


def test_realtime_is_only_relaxed_on_a_loopback_address():
    from hapticlog.robots.franka_fr3 import FrankaFR3Config
    from hapticlog.robots.franka_fr3.config_franka_fr3 import _is_loopback

    assert _is_loopback("127.0.0.1") and _is_loopback("localhost") and not _is_loopback("172.16.0.2")
    with pytest.raises(HapticlogError, match="realtime=ignore is only for a simulator"):
        _arm("172.16.0.2", realtime="ignore")
    assert FrankaFR3Config(host="127.0.0.1", table_height=0.2, realtime="ignore").realtime == "ignore"


@pytest.fixture(scope="module")
def replayed(sim, demos, tmp_path_factory):
    """A dry run, then the demonstration's wipe played on the arm into a replay dataset: (dataset,
    dry run, replay). The server-kill test appends to a copy of this dataset."""
    out = tmp_path_factory.mktemp("replayed") / "replays"
    args = [*_replay_args(sim.host), "--dataset", str(demos), "--episode", "0"]
    return out, _hl(*args), _hl(*args, "--execute", "--record-root", str(out))


def test_replay_of_a_recorded_wipe_prints_its_tracking_error_and_records_it(replayed, demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.episode import WIPE_FRAMES

    out, dry, proc = replayed
    assert dry.returncode == 0, dry.stderr
    assert "dry run" in dry.stdout and "pass --execute" in dry.stdout
    assert "with --execute the arm first goes home" in dry.stdout and "to [0.55, 0.0, 0.21] m" in dry.stdout
    planned = int(dry.stdout.split("approach ")[1].split(" frames")[0])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{WIPE_FRAMES}/{WIPE_FRAMES} frames (approach {planned} frames)" in proc.stdout  # the plan shown
    line = next(x for x in proc.stdout.splitlines() if x.startswith("tracking error"))
    mean_mm = float(line.split("mean ")[1].split(" mm")[0])
    max_mm = float(line.split("max ")[1].split(" mm")[0])
    assert 0.0 < mean_mm < 10.0 and max_mm < 25.0, line  # an impedance controller at 3000 N/m, open loop
    ds = LeRobotDataset("hapticlog/replays", root=out)
    # no exploration on a real arm: the approach (as planned), the wipe, the retreat (transit)
    replay = HapticDataset.open(out, "replay")
    assert ds.num_episodes == 1 and ds.num_frames == len(replay.recorded_episode(0)) > WIPE_FRAMES + planned
    assert list(replay.episode_lengths()) == [WIPE_FRAMES]
    rec = replay.sponge_records[0]
    assert rec["completed"] is True and abs(rec["tracking_error"]["mean_m"] * 1000 - mean_mm) < 0.01
    played = HapticDataset.open(out, "replay").episode(0)
    want = HapticDataset.open(demos).episode(0).state[-WIPE_FRAMES:]
    assert np.abs(played.action - want).max() < 1e-6  # the demonstration's wipe was commanded as recorded


def test_guiding_mode_streams_measurements_and_refuses_commands(sim):
    import os

    arm = _arm(sim.host, execute="true")
    before = os.sched_getscheduler(0)
    arm.connect()
    try:
        # on a simulator, libfranka must not leave this thread (the whole pytest worker) real-time
        assert os.sched_getscheduler(0) == before == os.SCHED_OTHER
        arm.start_kinaesthetic()
        assert arm.kinaesthetic
        start = _xyz(arm.get_observation())
        with pytest.raises(HapticlogError, match="kinaesthetic"):
            arm.send_action({"x": start[0], "y": start[1], "z": start[2]})
        track = []
        for _ in range(100):  # 1 s at 100 Hz, nobody pushing: gravity compensated, the arm stays put
            track.append(_xyz(arm.get_observation()))
            time.sleep(0.01)
        assert np.linalg.norm(np.array(track) - start, axis=1).max() < 5e-3
        with pytest.raises(HapticlogError, match="no simulated follower"):
            arm.start_kinaesthetic(follower=lambda obs: obs)
        arm.stop_kinaesthetic()
        assert not arm.kinaesthetic
        here = _xyz(arm.get_observation())
        sent = arm.send_action({"x": here[0], "y": here[1], "z": here[2] + 0.001})
        assert abs(sent["z"] - here[2] - 0.001) < 1e-9
        # a 10 mm step is clipped to 2.5 mm (0.25 m/s at 100 Hz), as LeRobot's arms clip max_relative_target
        sent = arm.send_action({"x": here[0], "y": here[1], "z": here[2] + 0.011})
        assert abs(sent["z"] - (here[2] + 0.001 + 0.0025)) < 1e-9
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    finally:
        arm.disconnect()


def test_record_demo_on_the_arm_needs_execute_and_refuses_without_contact(sim, tmp_path):
    root = tmp_path / "demos"
    args = ["record", "demo", "--root", str(root), "--sponges", "k2-f2", "--robot", "franka_fr3"]
    args += ["--robot-option", f"host={sim.host}", "--robot-option", "table_height=0.2"]
    dry = _hl(*args)
    assert dry.returncode == 2 and "pass --execute" in dry.stderr and len(dry.stderr.strip().splitlines()) == 1
    # franky-sim has no table: the exploration's descent finds no contact and stops, one line
    proc = subprocess.run(
        [str(BIN / "hapticlog"), *args, "--execute"], input="\n\n\n", capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "contact" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_server_killed_mid_motion_gives_one_line_and_keeps_the_dataset(replayed, demos, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.episode import WIPE_FRAMES

    out = tmp_path / "replays"
    shutil.copytree(replayed[0], out)  # a replay dataset holding one finished replay
    server = FrankySim(tmp_path / "server.log").start()
    args = _replay_args(server.host)
    args += ["--dataset", str(demos), "--episode", "0", "--execute", "--record-root", str(out)]
    try:
        session = server.sessions() + 1
        proc = subprocess.Popen(
            [str(BIN / "hapticlog"), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        server.wait_for_motion_tick(session, MID_WIPE_TICK, proc)
        server.kill()
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        server.kill()
    assert proc.returncode == 2, stdout + stderr
    assert "replayed" not in stdout  # lost mid-motion, not after it
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and f"franka_fr3 at {server.host}: lost the connection" in lines[0], stderr
    ds = LeRobotDataset("hapticlog/replays", root=out)  # the finished replay is intact
    assert ds.num_episodes == 1 and list(HapticDataset.open(out, "replay").episode_lengths()) == [WIPE_FRAMES]


@pytest.mark.slow
def test_lerobot_replay_plays_a_demonstration_on_the_arm(sim, demos, tmp_path):
    from hapticlog.dataset.reader import HapticDataset

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_CALIBRATION": str(tmp_path / "calibration")}
    base = [
        "--robot.type=franka_fr3",
        f"--robot.host={sim.host}",
        "--robot.table_height=0.2",
        "--dataset.repo_id=local/d",
    ]
    base += [f"--dataset.root={demos}", "--dataset.episode=0", "--play_sounds=false"]
    dry = subprocess.run([str(BIN / "lerobot-replay"), *base], capture_output=True, text=True, env=env, timeout=300)
    assert dry.returncode == 2 and "hapticlog: error: franka_fr3 is in dry run" in dry.stderr, dry.stderr[-2000:]
    proc = subprocess.run(
        [str(BIN / "lerobot-replay"), *base, "--robot.execute=true"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    arm = _arm(sim.host)
    arm.connect()
    try:
        end = _xyz(arm.get_observation())
    finally:
        arm.disconnect()
    last = HapticDataset.open(demos).episode(0).action[-1]
    assert np.linalg.norm(end - last) < 0.01, (end, last)  # the arm followed the episode to its end


def test_a_controller_that_ends_on_its_own_is_one_line_on_the_next_command(sim):
    """What a reflex or the user-stop button does to libfranka's controller, brought about with franky's
    own stop (franky-sim has no contact to trip a reflex): the next command is refused in one line."""
    from hapticlog.robots.franka_fr3 import ArmFault

    arm = _arm(sim.host, execute="true")
    arm.connect()
    try:
        here = _xyz(arm.get_observation())
        for i in range(20):
            arm.send_action({"x": here[0], "y": here[1], "z": here[2] + 0.0001 * i})
            time.sleep(0.01)
        arm._arm.stop()  # libfranka ends the running control loop
        time.sleep(0.1)
        with pytest.raises(
            ArmFault, match=rf"franka_fr3 at {sim.host}: the arm stopped: .*the motion was aborted"
        ) as err:
            arm.send_action({"x": here[0], "y": here[1], "z": here[2]})
        assert "\n" not in str(err.value)
    finally:
        arm.disconnect()


def test_the_dry_run_checks_the_drivers_own_box(sim, demos):
    """A motion outside the driver's box (here narrowed above the demonstration's lowest point) is refused
    by the dry run and by --execute before anything moves, the move home included."""
    arm = _arm(sim.host)
    arm.connect()
    before = _xyz(arm.get_observation())
    arm.disconnect()
    args = _replay_args(sim.host)
    args += ["--robot-option", "box_min=[0.3,-0.4,0.2]", "--robot-option", "box_max=[0.9,0.4,0.5]"]
    args += ["--dataset", str(demos), "--episode", "0"]
    for extra in ([], ["--execute"]):
        proc = _hl(*args, *extra)
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "leaves the workspace box" in proc.stderr and "is below the minimum 0.2000 m" in proc.stderr, proc.stderr
    arm.connect()
    try:
        assert np.linalg.norm(_xyz(arm.get_observation()) - before) < 1e-4  # nothing moved, not even home
    finally:
        arm.disconnect()


def test_ctrl_c_in_a_replay_lifts_the_sponge_clear_and_says_so(sim, demos):
    args = _replay_args(sim.host)
    session = sim.sessions() + 1
    proc = subprocess.Popen(
        [str(BIN / "hapticlog"), *args, "--dataset", str(demos), "--episode", "0", "--execute"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_sigint_default,
    )
    sim.wait_for_motion_tick(session, MID_WIPE_TICK, proc)  # into the wipe
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and stderr.strip().endswith("hapticlog: interrupted"), stderr
    arm = _arm(sim.host)
    arm.connect()
    try:
        assert arm.get_observation()["z"] > 0.2 + 0.03  # lifted clear of the table (wipe z 0.193-0.217)
    finally:
        arm.disconnect()


def test_options_a_real_arm_must_get_right(sim):
    with pytest.raises(HapticlogError, match="table_height is required for a real arm"):
        from hapticlog.robots.factory import make_robot_from_spec

        make_robot_from_spec("franka_fr3", {"host": sim.host})
    assert _arm(sim.host, table_height="0.0").table_height == 0.0  # an arm standing on the table it wipes
    for option, value, words in (
        ("force_limit", "1000", "force_limit must be a positive number at most 100"),
        ("stiffness", "100000", "stiffness must be a positive number at most 3000"),
        ("home_x", "0.2", "the home position .* is outside the workspace box"),
    ):
        with pytest.raises(HapticlogError, match=words):
            _arm(sim.host, **{option: value})


def test_a_wrong_address_is_one_line_in_seconds():
    from hapticlog.robots.franka_fr3 import ArmFault

    free = f"127.{random.randint(1, 254)}.{random.randint(1, 254)}.1"  # no server there
    arm = _arm(free)
    t = time.monotonic()
    with pytest.raises(ArmFault, match=rf"cannot reach {free}:1337 within 3 s \(Connection refused\); is host"):
        arm.connect()
    assert time.monotonic() - t < 3.0
    arm = _arm("192.0.2.1")  # TEST-NET-1, no arm there: no answer, or refused by the sandbox's network
    t = time.monotonic()
    with pytest.raises(ArmFault, match=r"cannot reach 192.0.2.1:1337 within 3 s \([^)]+\); is host"):
        arm.connect()
    assert time.monotonic() - t < 3.5 and not arm.is_connected


def test_each_exploration_on_the_arm_starts_at_home_tared(sim):
    from hapticlog.record.exploration import explore
    from hapticlog.robots.pacing import PacedRobot

    arm = _arm(sim.host, execute="true")
    arm.connect()
    try:
        here = _xyz(arm.get_observation())
        for i in range(1, 9):  # somewhere else, as after a guided demonstration
            arm.send_action({"x": here[0] + 0.0025 * i, "y": here[1], "z": here[2] + 0.001 * i})
            time.sleep(0.01)
        with pytest.raises(HapticlogError, match="no contact within 20 mm"):  # franky-sim has no table
            explore(PacedRobot(arm))  # at 100 Hz, as record demo runs it on a real arm
        end = _xyz(arm.get_observation())
        home = arm.home_position
        assert np.linalg.norm(end[:2] - home[:2]) < 2e-3 and abs(end[2] - (home[2] - 0.02)) < 3e-3, (end, home)
    finally:
        arm.disconnect()

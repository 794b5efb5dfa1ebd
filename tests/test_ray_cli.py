"""The README's cluster commands, typed through Ray's own CLI with token authentication on (issue 22).

tests/test_ray_cluster.py starts its clusters with `ray.cluster_utils` and authentication off; here a
cluster is made the way docs/scale.md tells a user to: `ray get-auth-token --generate`, `ray start
--head`, the token copied to the other node's ~/.ray/auth_token, `ray start --address`, then
`hapticlog record explore --ray`. Ray 2.61 turns token authentication on by default for every
cluster, so nothing here switches it on: every RAY_* variable of the test process is left out.

Two machines are played on one by giving each node its own HOME (so its own ~/.ray/auth_token) and
its own loopback address. The head is on 127.0.0.2, not 127.0.0.1: with multi-node clusters enabled
(Linux's default), Ray rewrites a node or head address of 127.0.0.1 or localhost to the machine's
network address (`services.resolve_ip_for_localhost`), and with them disabled
(RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, as local_cluster sets) `ray start --address` refuses to add a
node at all. 127.0.0.2 is loopback but not "localhost" to Ray, so it is used as given; the second
node and the drivers find 127.0.0.1 as their own address from the head's. Every connection stays
on loopback; the head's servers listen on all interfaces, as Ray binds any node that is not
127.0.0.1, and only a holder of the token gets an answer.

`ray stop` is not used: it kills every Ray process on the machine by name (scripts.py, `stop`),
which would take down the clusters of tests running beside this one. Every `ray` command runs in
a session of its own (start_new_session), and the finalizer kills exactly those sessions'
processes: Ray's daemons stay in the session of the `ray start` that made them, and its workers,
which take a process group of their own (so a killpg would miss them), stay in it too and are a
raylet's children besides. Then it checks that none is left.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from test_ray_cluster import _assert_same, _read

pytestmark = pytest.mark.ray

RAY = str(Path(sys.executable).with_name("ray"))
HL = str(Path(sys.executable).with_name("hapticlog"))
HEAD_IP = "127.0.0.2"  # why not 127.0.0.1: the module docstring
SEED = 7
EPISODES = 8
OBJECT_STORE = 150 * 1024 * 1024  # bytes; Ray's default is 30% of the machine's memory


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))  # the head's servers bind all interfaces: the port must be free on all
        return s.getsockname()[1]


class Machines:
    """Homes for the "machines" of one test cluster, and the `ray` and `hapticlog` commands run on them."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.sessions: list[int] = []  # one per command: each runs with start_new_session
        # Ray's sockets live under the temp dir and AF_UNIX paths are limited to 107 bytes: pytest's
        # tmp paths are too long for them, so it is a short folder in /tmp of its own.
        self.ray_tmp = Path(tempfile.mkdtemp(prefix="hlray-"))
        self.address = ""

    def home(self, name: str) -> Path:
        home = self.root / name
        home.mkdir(exist_ok=True)
        return home

    def env(self, home: str, **extra: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "HAPTICLOG_RAY"))}
        return {**env, "HOME": str(self.home(home)), "RAY_USAGE_STATS_ENABLED": "0", **extra}

    def run(self, args: list[str], home: str, timeout: float = 180, **extra: str) -> subprocess.CompletedProcess:
        proc = subprocess.Popen(
            args,
            env=self.env(home, **extra),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.sessions.append(proc.pid)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):  # the command and what it started (the finalizer: the rest)
                os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate(timeout=30)
            pytest.fail(f"{' '.join(args[:3])} did not finish in {timeout} s:\n{err[-2000:]}")
        return subprocess.CompletedProcess(args, proc.returncode, out, err)

    def ray_start(self, home: str, *args: str) -> subprocess.CompletedProcess:
        # Each node gets a free port for its dashboard agent: the default (52365) is one per machine.
        more = ["--num-cpus", "1", "--object-store-memory", str(OBJECT_STORE)]
        more += ["--dashboard-agent-listen-port", str(_free_port())]
        return self.run([RAY, "start", *args, *more], home)

    def active_nodes(self) -> int:
        """Nodes `ray status` lists as active (it reads the autoscaler's view, a few seconds behind)."""
        done = self.run([RAY, "status", "--address", self.address], "head", timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
        active = done.stdout.partition("Active:")[2].partition("Pending:")[0]
        return len(re.findall(r"\bnode_[0-9a-f]+", active))

    def wait_for_nodes(self, n: int, timeout: float = 90) -> None:
        deadline = time.monotonic() + timeout
        while (seen := self.active_nodes()) != n:
            assert time.monotonic() < deadline, f"`ray status` shows {seen} active nodes, not {n}"
            time.sleep(1)

    def stop(self) -> list[psutil.Process]:
        """SIGKILL every process of our sessions and their children; return those still alive."""
        procs: dict[int, psutil.Process] = {}
        for proc in psutil.process_iter():
            with contextlib.suppress(psutil.Error, OSError):
                if os.getsid(proc.pid) in self.sessions:
                    procs[proc.pid] = proc
                    procs.update((c.pid, c) for c in proc.children(recursive=True))
        for proc in procs.values():
            with contextlib.suppress(psutil.Error):
                proc.kill()
        _, alive = psutil.wait_procs(list(procs.values()), timeout=15)
        shutil.rmtree(self.ray_tmp, ignore_errors=True)
        return alive


@pytest.fixture(scope="module")
def machines(tmp_path_factory) -> Iterator[Machines]:
    """The cluster as docs/scale.md makes it: the token generated on the head, the head started,
    the token copied to the second node's ~/.ray/auth_token, the second node started."""
    m = Machines(tmp_path_factory.mktemp("ray_cli"))
    try:
        token = m.run([RAY, "get-auth-token", "--generate"], "head", timeout=60)
        assert token.returncode == 0, token.stderr
        saved = m.home("head") / ".ray" / "auth_token"  # where Ray keeps it: the tmp HOME, not the user's
        assert re.fullmatch(r"[0-9a-f]{64}", token.stdout) and saved.read_text() == token.stdout

        port = _free_port()
        head = m.ray_start(
            "head", "--head", "--node-ip-address", HEAD_IP, "--port", str(port), "--temp-dir", str(m.ray_tmp)
        )
        assert head.returncode == 0, head.stderr[-3000:]
        m.address = f"{HEAD_IP}:{port}"
        assert f"ray start --address='{m.address}'" in head.stdout + head.stderr  # what it tells the user to type

        (m.home("node") / ".ray").mkdir()
        shutil.copy2(saved, m.home("node") / ".ray" / "auth_token")  # the README's copy to each node
        node = m.ray_start("node", "--address", m.address)
        assert node.returncode == 0, node.stderr[-3000:]
        assert "Local node IP: 127.0.0.1" in node.stdout + node.stderr
        m.wait_for_nodes(2)
        yield m
    finally:
        alive = m.stop()
        assert not alive, f"Ray processes of this test survived SIGKILL: {alive}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    from hapticlog.record.recorder import record_exploration

    root = tmp_path_factory.mktemp("ray_cli_local") / "explore"
    record_exploration(root, EPISODES, SEED)
    return _read(root)


def test_ray_start_head_without_a_token_stops_and_says_so(machines):
    """The issue as reported: on a machine without a token, the README's old first command fails."""
    temp = machines.ray_tmp / "nohead"  # if it did start, a temp dir of its own (the finalizer stops it)
    done = machines.run(
        [RAY, "start", "--head", "--node-ip-address", HEAD_IP, "--port", str(_free_port()), "--temp-dir", str(temp)],
        "nohead",
        timeout=120,
    )
    assert done.returncode != 0
    assert "no authentication token was found. Run `ray get-auth-token --generate`" in done.stdout + done.stderr
    assert not (machines.home("nohead") / ".ray").exists()  # it made no token either


@pytest.mark.parametrize("how", ["no token", "a wrong token"])
def test_a_node_without_the_token_is_refused(machines, how):
    """Without a token `ray start` refuses before it connects; with a wrong one the head's GCS
    refuses it (InvalidAuthToken). Either way the cluster keeps its two nodes."""
    extra = {}
    if how == "a wrong token":
        wrong = machines.root / "wrong_token"
        wrong.write_text("0" * 64)
        extra["RAY_AUTH_TOKEN_PATH"] = str(wrong)
    args = [RAY, "start", "--address", machines.address, "--num-cpus", "1"]
    done = machines.run([*args, "--dashboard-agent-listen-port", str(_free_port())], "stranger", timeout=120, **extra)
    assert done.returncode != 0
    said = done.stderr.strip().splitlines()[-1]
    assert said.startswith("ray.exceptions.AuthenticationError: ")
    if how == "no token":
        assert "it has no token" in said
    else:
        assert "InvalidAuthToken" in said
    assert machines.active_nodes() == 2


@pytest.mark.parametrize("finds", ["~/.ray/auth_token", "RAY_AUTH_TOKEN_PATH"])
def test_record_explore_on_the_token_cluster_equals_a_local_run(machines, reference, tmp_path, finds):
    """The driver finds the token as on the head (~/.ray/auth_token, --ray ADDRESS) or as on a
    machine outside the cluster (a copy that RAY_AUTH_TOKEN_PATH names, HAPTICLOG_RAY=ADDRESS)."""
    root = tmp_path / "explore"
    args = [HL, "record", "explore", "--root", str(root), "-n", str(EPISODES), "--seed", str(SEED), "--block", "2"]
    if finds == "~/.ray/auth_token":
        done = machines.run([*args, "--ray", machines.address], "head", timeout=300)
    else:
        copy = machines.root / "token_copy"
        shutil.copy2(machines.home("head") / ".ray" / "auth_token", copy)
        done = machines.run(args, "laptop", timeout=300, RAY_AUTH_TOKEN_PATH=str(copy), HAPTICLOG_RAY=machines.address)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"recorded: {EPISODES} episodes" in done.stdout
    _assert_same(_read(root), reference)


def test_driver_without_the_token_is_one_line_naming_the_fix(machines, tmp_path):
    root = tmp_path / "explore"
    done = machines.run(
        [HL, "record", "explore", "--root", str(root), "-n", "4", "--ray", machines.address], "stranger", timeout=120
    )
    assert done.returncode == 2, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"hapticlog: error: --ray {machines.address}: Token authentication is enabled")
    assert "copy the head's ~/.ray/auth_token" in lines[0] and "RAY_AUTH_TOKEN_PATH" in lines[0]
    assert not root.exists()  # the cluster is connected before the dataset is created

    # the study: the same connection, through HAPTICLOG_RAY; its plan is printed first
    out = tmp_path / "study"
    done = machines.run(
        [HL, "experiment", "--config", "smoke", "--out", str(out)],
        "stranger",
        timeout=300,
        HAPTICLOG_RAY=machines.address,
    )
    assert done.returncode == 2, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs the cluster's token" in lines[0], done.stderr

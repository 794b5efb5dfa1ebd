"""LeRobot's own command-line tools with hapticlog's robot, teleoperator, datasets and policy,
run as subprocesses exactly as a user types them (docs/lerobot.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent
SPONGE = "k1-f1"
SEED = 0


def _env(tmp: Path) -> dict:
    # no network, and LeRobot's calibration/cache folders inside the test's directory
    return {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "HF_LEROBOT_HOME": str(tmp / "hf_lerobot"),
        "HF_LEROBOT_CALIBRATION": str(tmp / "calibration"),
    }


def lerobot(tool: str, *args: str, tmp: Path, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [str(BIN / f"lerobot-{tool}"), *args],
        check=False,
        capture_output=True,
        text=True,
        env=_env(tmp),
        cwd=tmp,
        timeout=600,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"lerobot-{tool} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def lerobot_demo(tmp_path_factory):
    """One demonstration on SPONGE recorded by lerobot-record with the demonstrator teleoperator,
    seeded as `hapticlog record demo --seed SEED` seeds its first episode."""
    from hapticlog.record.demos import demo_seed

    tmp = tmp_path_factory.mktemp("lerobot_record")
    root = tmp / "demos"
    lerobot(
        "record",
        "--robot.type=pybullet_iiwa",
        f"--robot.sponge={SPONGE}",
        "--robot.start=contact",
        "--teleop.type=hapticlog_demonstrator",
        f"--teleop.seed={demo_seed(SEED, 0)}",
        "--dataset.repo_id=local/demos",
        f"--dataset.root={root}",
        "--dataset.fps=100",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=60",
        "--dataset.reset_time_s=0",
        "--dataset.single_task=wipe",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",
        "--play_sounds=false",
        tmp=tmp,
    )
    return root


def test_lerobot_tools_offer_hapticlogs_robots_and_teleoperator(tmp_path):
    out = lerobot("record", "--help", tmp=tmp_path).stdout
    robots = out.split("--robot.type {", 1)[1].split("}", 1)[0].split(",")
    teleops = out.split("--teleop.type {", 1)[1].split("}", 1)[0].split(",")
    assert {"pybullet_iiwa", "lab_iiwa"} <= set(robots)
    assert "hapticlog_demonstrator" in teleops
    replay = lerobot("replay", "--help", tmp=tmp_path).stdout
    assert "pybullet_iiwa" in replay.split("--robot.type {", 1)[1].split("}", 1)[0].split(",")


@pytest.mark.slow
def test_lerobot_record_writes_hapticlogs_schema_and_demonstration(lerobot_demo, tmp_path):
    from lerobot.datasets import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.episode import DEMO_FRAMES, LIFT_FRAMES
    from hapticlog.record.demos import record_demos
    from hapticlog.sponges import GRID

    ds = LeRobotDataset("local/demos", root=lerobot_demo)
    shapes = {
        k: tuple(v["shape"]) for k, v in ds.meta.features.items() if k.startswith(("observation", "action", "label"))
    }
    # the label as hapticlog's own writer stores it: `label.sponge`, no LeRobot policy's input
    assert shapes == {"observation.force": (6,), "observation.state": (3,), "label.sponge": (3,), "action": (3,)}
    assert ds.meta.robot_type == "pybullet_iiwa"

    # hapticlog reads it as a demonstration dataset, sponge label included, with nothing added
    got = HapticDataset.open(lerobot_demo, "demo")
    assert [s.name for s in got.sponges] == [SPONGE]
    # the lift recorded (transit), and one frame more: the observation after the last action
    assert ds.meta.episodes["length"][0] == DEMO_FRAMES + LIFT_FRAMES + 1
    assert list(got.episode_lengths()) == [DEMO_FRAMES]
    assert not (lerobot_demo / "meta/hapticlog.json").exists()

    # ... and it is hapticlog's own recording of that sponge and seed: LeRobot stores the
    # observation read before each frame's action, and hapticlog reads observation k+1 as frame k
    record_demos(tmp_path / "hl", [GRID[SPONGE]], seed=SEED)
    mine = HapticDataset.open(tmp_path / "hl", "demo")
    for ep, want in ((got.episode(0), mine.episode(0)), (got.recorded_episode(0), mine.recorded_episode(0))):
        np.testing.assert_array_equal(ep.state, want.state)
        np.testing.assert_array_equal(ep.force, want.force)
        np.testing.assert_array_equal(ep.phase, want.phase)
    # the exploration's and the lift's commands
    n = 400 + LIFT_FRAMES
    np.testing.assert_array_equal(got.recorded_episode(0).action[:n], mine.recorded_episode(0).action[:n])


@pytest.mark.slow
def test_hapticlog_views_a_lerobot_recording(lerobot_demo, tmp_path):
    rrd = tmp_path / "demo.rrd"
    proc = subprocess.run(
        [str(BIN / "hapticlog"), "view", str(lerobot_demo), "--rrd", str(rrd)],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert rrd.stat().st_size > 10_000


def _replay_args(root: Path) -> list[str]:
    return [
        "--robot.type=pybullet_iiwa",
        "--robot.start=contact",
        "--dataset.repo_id=local/demos",
        f"--dataset.root={root}",
        "--dataset.episode=0",
        "--play_sounds=false",
    ]


@pytest.mark.slow
def test_lerobot_replay_refuses_an_unknown_sponge(lerobot_demo, tmp_path):
    bad = lerobot("replay", *_replay_args(lerobot_demo), "--robot.sponge=k9-f9", tmp=tmp_path, check=False)
    assert bad.returncode != 0 and "unknown sponge 'k9-f9'" in bad.stderr


def test_lerobot_teleoperate_runs_the_simulated_demonstrator(tmp_path):
    args = [
        "--robot.type=pybullet_iiwa",
        f"--robot.sponge={SPONGE}",
        "--teleop.type=hapticlog_demonstrator",
        "--fps=100",
        "--teleop_time_s=1",
    ]
    proc = lerobot("teleoperate", *args, "--robot.start=contact", tmp=tmp_path)
    assert "Teleop loop time" in proc.stdout
    # the demonstrator's hand needs the arm at the exploration start, and says so
    bad = lerobot("teleoperate", *args, tmp=tmp_path, check=False)
    assert bad.returncode != 0 and "pass --robot.start=contact" in bad.stderr


TRAIN = ["k1-f1", "k2-f2", "k3-f3", "k4-f1"]
HELD_OUT = "k2-f3"
STEPS = 40


@pytest.fixture(scope="module")
def step2_inputs(tmp_path_factory):
    """A step-1 encoder and a hapticlog demonstration dataset (4 training sponges, 1 held out)."""
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import record_demos
    from hapticlog.record.recorder import record_exploration
    from hapticlog.sponges import GRID
    from hapticlog.train.api import pretrain

    tmp = tmp_path_factory.mktemp("step2")
    record_exploration(tmp / "explore", 40, seed=0)
    encoder = pretrain(HapticDataset.open(tmp / "explore").exploration_forces(), tmp / "enc", epochs=30, progress=False)
    record_demos(tmp / "demos", [GRID[s] for s in [*TRAIN, HELD_OUT]], seed=0)
    return tmp, encoder, tmp / "demos"


def _held_out_rmse(checkpoint, demos) -> float:
    import torch

    from hapticlog.dataset.reader import HapticDataset
    from lerobot_policy_haptic_lfd import load_checkpoint

    ds = HapticDataset.open(demos, "demo")
    held = ds.episodes_of_sponge(HELD_OUT)
    policy, pre, post = load_checkpoint(checkpoint)  # the verified loader: hapticlog replay's
    with torch.no_grad():
        out = post(
            policy.predict_action_chunk(
                pre({"observation.force": torch.as_tensor(ds.exploration_forces(indices=held))})
            )
        )
    return float(np.sqrt(((out.numpy() - ds.wipe_motion(indices=held)) ** 2).sum(-1).mean()))


def _lerobot_train(tmp, *args):
    return lerobot(
        "train",
        "--policy.type=haptic_lfd",
        "--policy.device=cpu",
        "--dataset.repo_id=local/demos",
        "--num_workers=0",
        "--wandb.enable=false",
        "--log_freq=100",
        *args,
        tmp=tmp,
        check=False,
    )


@pytest.mark.slow
def test_lerobot_train_trains_step_2_as_hapticlog_train_lfd_does(step2_inputs):
    import torch
    from safetensors.torch import load_file

    tmp, encoder, demos = step2_inputs
    train_eps = "[0,1,2,3]"  # record_demos wrote the sponges in order: the held-out one is episode 4
    proc = _lerobot_train(
        tmp,
        f"--policy.pretrained_encoder={encoder}",
        f"--dataset.root={demos}",
        f"--dataset.episodes={train_eps}",
        "--batch_size=4",
        f"--steps={STEPS}",
        f"--save_freq={STEPS}",
        f"--output_dir={tmp / 'lerobot_out'}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = tmp / "lerobot_out/checkpoints/last/pretrained_model"
    assert (ckpt / "train_config.json").is_file()
    # the encoder is the pre-trained one, frozen: bit for bit
    got, enc = load_file(ckpt / "model.safetensors"), load_file(Path(encoder) / "model.safetensors")
    for name in ("encoder.weight", "encoder.bias", "haptic_decoder.weight"):
        assert torch.equal(got[name], enc[name])
    assert not torch.equal(got["motion_decoder.weight"], enc["motion_decoder.weight"])

    hl = subprocess.run(
        [
            str(BIN / "hapticlog"),
            "train",
            "lfd",
            "--demos",
            str(demos),
            "--train-sponges",
            ",".join(TRAIN),
            "--encoder",
            str(encoder),
            "--epochs",
            str(STEPS),
            "--out",
            str(tmp / "hl_lfd"),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert hl.returncode == 0, hl.stderr
    ours, theirs = _held_out_rmse(ckpt, demos), _held_out_rmse(tmp / "hl_lfd", demos)
    assert ours < 1.05 * theirs, (ours, theirs)


@pytest.mark.slow
def test_lerobot_train_samples_are_what_lerobots_loader_gives_for_the_2400_delta_frames(step2_inputs, lerobot_demo):
    """lerobot-train asks LeRobot's loader for one frame per sample and the pre-processor reads the
    exploration and wipe from the episode's frames (EpisodeWindows): the same tensors, bit for bit,
    as LeRobot's loader returns with delta_timestamps for observation frames 0..399 and action
    frames 440..2439 (after the recorded lift), from each episode's first frame (the only frame the
    sampler draws), for a hapticlog recording (2440 frames an episode) and a lerobot-record one (2441)."""
    import torch
    from lerobot.datasets import LeRobotDataset

    from hapticlog.episode import LIFT_FRAMES
    from lerobot_policy_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdConfig, HapticLfdError
    from lerobot_policy_haptic_lfd.lerobot_train_haptic_lfd import EpisodeWindows

    _, _, demos = step2_inputs
    config = HapticLfdConfig()
    config.transit_frames = LIFT_FRAMES  # what prepare_for_lerobot_train sets for these episodes
    e, m, t = config.exploration_frames, config.motion_frames, LIFT_FRAMES
    for root in (demos, lerobot_demo):
        fps = LeRobotDataset("local/demos", root=root).meta.fps
        delta = {FORCE_KEY: [i / fps for i in range(e)], ACTION_KEY: [i / fps for i in range(e + t, e + t + m)]}
        theirs = LeRobotDataset("local/demos", root=root, delta_timestamps=delta)
        ours = LeRobotDataset("local/demos", root=root)  # no delta indices: what lerobot-train now loads
        windows = EpisodeWindows.read(ours.meta, config)
        starts = [int(i) for i in ours.meta.episodes["dataset_from_index"]]
        batch = torch.utils.data.default_collate([ours[i] for i in starts])
        assert batch[FORCE_KEY].shape == (len(starts), config.force_channels)
        got = windows(batch)
        for k, start in enumerate(starts):
            want = theirs[start]
            assert not want[f"{FORCE_KEY}_is_pad"].any() and not want[f"{ACTION_KEY}_is_pad"].any()
            assert torch.equal(got[FORCE_KEY][k], want[FORCE_KEY])
            assert torch.equal(got[ACTION_KEY][k], want[ACTION_KEY])
        assert windows(got) is got  # windows in already: unchanged
        late = {**batch, "index": batch["index"] + 2}  # start frames whose wipes run past their episodes
        with pytest.raises(HapticLfdError, match="do not lie in one episode"):
            windows(late)


@pytest.mark.slow
def test_lerobot_train_trains_on_a_lerobot_record_recording(step2_inputs, lerobot_demo):
    from lerobot.datasets import LeRobotDataset

    from hapticlog.episode import DEMO_FRAMES, LIFT_FRAMES
    from hapticlog.train.checkpoints import load_checkpoint

    tmp, encoder, demos = step2_inputs
    proc = _lerobot_train(tmp, f"--dataset.root={demos}", "--steps=1", f"--output_dir={tmp / 'no_enc'}")
    assert proc.returncode != 0 and "pass --policy.pretrained_encoder=DIR" in proc.stderr
    # the demonstrator ends lerobot-record's episode after frame 2440, whatever --dataset.episode_time_s
    lengths = LeRobotDataset("local/demos", root=lerobot_demo).meta.episodes["length"]
    assert list(lengths) == [DEMO_FRAMES + LIFT_FRAMES + 1]
    out = tmp / "from_lerobot_record"
    proc = _lerobot_train(
        tmp,
        f"--policy.pretrained_encoder={encoder}",
        f"--dataset.root={lerobot_demo}",
        "--batch_size=1",
        "--steps=2",
        "--save_freq=2",
        f"--output_dir={out}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert load_checkpoint(out / "checkpoints/last/pretrained_model")[0].config.stage == "lfd"
    # LeRobot's merge of both recorders' demonstrations holds two lengths (2441, 2440): refused in one
    # line naming the merge that writes one
    mixed = tmp / "mixed"
    lerobot(
        "edit-dataset",
        "--new_repo_id=local/mixed",
        f"--new_root={mixed}",
        "--operation.type=merge",
        "--operation.repo_ids=['local/lr', 'local/hl']",
        f"--operation.roots=['{lerobot_demo}', '{demos}']",
        tmp=tmp,
    )
    proc = _lerobot_train(tmp, f"--policy.pretrained_encoder={encoder}", f"--dataset.root={mixed}", "--steps=1")
    assert proc.returncode != 0 and "has 2440 frames" in proc.stderr and "hapticlog dataset merge" in proc.stderr


class _LocalHub:
    """The two HfApi calls push_model_to_hub makes, answered by a local folder (no network)."""

    root: Path

    def create_repo(self, repo_id, private=None, exist_ok=False):
        from types import SimpleNamespace

        return SimpleNamespace(repo_id=repo_id)

    def upload_folder(self, repo_id, repo_type, folder_path, commit_message, allow_patterns, ignore_patterns):
        import fnmatch
        import shutil
        from types import SimpleNamespace

        dest = self.root / repo_id
        dest.mkdir(parents=True)
        for f in Path(folder_path).iterdir():
            if any(fnmatch.fnmatch(f.name, p) for p in allow_patterns):
                shutil.copy(f, dest / f.name)
        return SimpleNamespace(repo_url=SimpleNamespace(url=str(dest)))


def test_checkpoints_are_hub_ready_and_load_back_from_a_pushed_folder(step2_inputs, tmp_path, monkeypatch):
    import json

    import torch
    from huggingface_hub import ModelCard
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.policies import pretrained

    from lerobot_policy_haptic_lfd import HapticLfdPolicy, load_checkpoint
    from lerobot_policy_haptic_lfd.hub_haptic_lfd import PAPER

    _, encoder, demos = step2_inputs
    out = tmp_path / "lfd"
    hl = subprocess.run(
        [
            str(BIN / "hapticlog"),
            "train",
            "lfd",
            "--demos",
            str(demos),
            "--train-sponges",
            ",".join(TRAIN),
            "--encoder",
            str(encoder),
            "--epochs",
            "5",
            "--out",
            str(out),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert hl.returncode == 0, hl.stderr
    card = (out / "README.md").read_text()
    assert PAPER in card and "final motion_mse" in card and "demonstrations: 4" in card
    assert json.loads((out / "config.json").read_text())["push_to_hub"] is False  # no repo id given
    train_cfg = TrainPipelineConfig.from_pretrained(out)
    assert train_cfg.policy.type == "haptic_lfd" and train_cfg.steps == 5

    # push it the way push_model_to_hub does, into a local "hub"
    policy, _, _ = load_checkpoint(out)
    policy.config.repo_id = "user/haptic_lfd"
    hub = _LocalHub()
    hub.root = tmp_path / "hub"
    monkeypatch.setattr(pretrained, "HfApi", lambda: hub)
    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **k: None)  # asks the Hub's API
    policy.push_model_to_hub(train_cfg)
    pushed = hub.root / "user/haptic_lfd"
    assert {p.name for p in pushed.iterdir()} == {"config.json", "model.safetensors", "README.md", "train_config.json"}
    assert PAPER in (pushed / "README.md").read_text()
    back = HapticLfdPolicy.from_pretrained(pushed)
    for name, t in policy.state_dict().items():
        assert torch.equal(back.state_dict()[name], t)


@pytest.fixture(scope="module")
def trained_policy(step2_inputs):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.train.api import train_lfd

    tmp, encoder, demos = step2_inputs
    ds = HapticDataset.open(demos, "demo")
    idx = [ds.episodes_of_sponge(s)[0] for s in TRAIN]
    return train_lfd(
        encoder, ds.exploration_forces(indices=idx), ds.wipe_motion(indices=idx), tmp / "policy", progress=False
    )  # the paper's 10000 epochs: a motion smooth enough for the limits


@pytest.fixture(scope="module")
def policy_rollout(step2_inputs, trained_policy):
    """The trained policy run on the held-out sponge by lerobot-record's policy operator."""
    tmp = step2_inputs[0]
    root = tmp / "rollout"
    lerobot(
        "record",
        "--robot.type=pybullet_iiwa",
        f"--robot.sponge={HELD_OUT}",
        "--robot.start=contact",
        "--teleop.type=hapticlog_policy",
        f"--teleop.policy={trained_policy}",
        "--dataset.repo_id=local/rollout",
        f"--dataset.root={root}",
        "--dataset.fps=100",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=60",
        "--dataset.reset_time_s=0",
        "--dataset.single_task=wipe",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",
        "--play_sounds=false",
        tmp=tmp,
    )
    return root


@pytest.fixture(scope="module")
def hapticlog_replay(trained_policy, tmp_path_factory):
    """The same policy on the same sponge, played and recorded by `hapticlog replay`, as a user types it."""
    root = tmp_path_factory.mktemp("hapticlog_replay") / "replays"
    args = ["replay", "--policy", str(trained_policy), "--sponge", HELD_OUT, "--record-root", str(root)]
    proc = subprocess.run([str(BIN / "hapticlog"), *args], check=False, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root


@pytest.fixture(scope="module")
def hapticlog_demo(tmp_path_factory):
    """SPONGE's demonstration recorded by `hapticlog record demo`, as a user types it."""
    root = tmp_path_factory.mktemp("hapticlog_record") / "demos"
    args = ["record", "demo", "--root", str(root), "--sponges", SPONGE, "--seed", str(SEED)]
    proc = subprocess.run([str(BIN / "hapticlog"), *args], check=False, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root


@pytest.mark.slow
def test_lerobot_record_runs_the_policy_as_hapticlog_replay_does(policy_rollout, hapticlog_replay):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.episode import APPROACH_FRAMES, DEMO_FRAMES, LIFT_FRAMES, RETREAT_FRAMES, protocol_phases

    got = HapticDataset.open(policy_rollout, "replay")  # a policy run, not a demonstration
    want = HapticDataset.open(hapticlog_replay, "replay")
    # the same run, read in hapticlog's alignment (LeRobot's frames: observation k+1 is frame k)
    assert list(got.episode_lengths()) == list(want.episode_lengths()) == [DEMO_FRAMES]
    a, b = got.episode(0), want.episode(0)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.phase, b.phase)
    # as recorded: the lift and approach before the wipe and the retreat after it, every frame commanded
    recorded = got.recorded_episode(0)
    n = DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES + RETREAT_FRAMES
    assert len(recorded) == n
    np.testing.assert_array_equal(recorded.phase, protocol_phases(np.arange(n), LIFT_FRAMES + APPROACH_FRAMES))
    mine = want.recorded_episode(0)  # hapticlog replay's retreat is as long as it needs (shorter)
    k = DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES
    np.testing.assert_array_equal(recorded.action[:k], mine.action[:k])


# Loaded at the start of the lerobot-replay process (Python's site hook, a PYTHONPATH folder of its
# own): it notes every target that reaches the simulated arm, and writes them when the command exits.
# It wraps SimArm.send_action, below any clipping by the robot's step limit, so a clipped step shows
# as a command that differs from the recorded action.
_COMMAND_LOG = """
import atexit, json, os

from hapticlog.robots.sim import arm

_sent = []
_original = arm.SimArm.send_action


def send_action(self, action):
    _sent.append([float(action[k]) for k in ("x", "y", "z")])
    return _original(self, action)


arm.SimArm.send_action = send_action
atexit.register(lambda: open(os.environ["HAPTICLOG_TEST_COMMANDS"], "w").write(json.dumps(_sent)))
"""


def _start_replay(root: Path, sponge: str, tmp: Path) -> tuple[subprocess.Popen, Path]:
    """`lerobot-replay` of episode 0 as the docs give it, started; the file it writes every target the
    arm received to."""
    hook = tmp / "command_log"
    hook.mkdir(parents=True)
    (hook / "sitecustomize.py").write_text(_COMMAND_LOG)
    log = tmp / "commands.json"
    env = {
        **_env(tmp),
        "PYTHONPATH": os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])]),
        "HAPTICLOG_TEST_COMMANDS": str(log),
    }
    args = [str(BIN / "lerobot-replay"), *_replay_args(root), f"--robot.sponge={sponge}"]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp), log


# every recorder of hapticlog and the sponge it recorded on
RECORDERS = {
    "lerobot_demo": SPONGE,  # lerobot-record --teleop.type=hapticlog_demonstrator
    "hapticlog_demo": SPONGE,  # hapticlog record demo
    "policy_rollout": HELD_OUT,  # lerobot-record --teleop.type=hapticlog_policy
    "hapticlog_replay": HELD_OUT,  # hapticlog replay --policy ... --record-root
}


@pytest.mark.slow
def test_lerobot_replay_sends_every_recording_within_the_arms_step_limit(request, tmp_path):
    """A recording's actions are the whole command history (issue 25): replayed by lerobot-replay,
    every target the arm receives (the contact search at connect, then each recorded action) is
    within one step limit of the one before, the limit the robot declares
    (`--robot.max_relative_target`), and the arm receives exactly the recorded actions (nothing
    clipped), for the output of every recorder. Before the lift and approach were recorded frames,
    action 400 jumped ~35 mm. The four replays run at once: each is paced at 100 Hz, mostly waiting."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from hapticlog.robots import PyBulletIiwaConfig

    roots = {name: request.getfixturevalue(name) for name in RECORDERS}
    started = {name: _start_replay(roots[name], sponge, tmp_path / name) for name, sponge in RECORDERS.items()}
    for name, (proc, log) in started.items():
        _, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0 and "Replaying episode" in stderr, f"{name}: {stderr[-3000:]}"
        sent = np.array(json.loads(log.read_text()), dtype=float).reshape(-1, 3)
        files = sorted(roots[name].glob("data/*/*.parquet"))
        table = pa.concat_tables(pq.read_table(f, columns=["episode_index", "action"]) for f in files)
        episodes = table.column("episode_index").to_numpy()
        actions = np.stack(table.column("action").to_numpy(zero_copy_only=False))[episodes == 0]
        np.testing.assert_array_equal(sent[-len(actions) :], actions.astype(float), err_msg=name)
        limit = PyBulletIiwaConfig(sponge=RECORDERS[name]).max_relative_target
        steps = np.linalg.norm(np.diff(sent, axis=0), axis=1)
        worst = int(steps.argmax())
        frame = worst + 1 - (len(sent) - len(actions))  # the recorded frame whose action made the step
        assert steps[worst] <= limit, (
            f"{name}: a step of {steps[worst] * 1000:.1f} mm to action[{frame}], over the arm's "
            f"{limit * 1000:.1f} mm limit"
        )


@pytest.mark.slow
def test_the_policy_operators_force_stop_is_recorded_frames_within_the_step_limit(trained_policy, monkeypatch, caplog):
    """The policy operator as lerobot-record's loop drives it (observation, get_action, send_action),
    in this process, with a normal-force limit the wipe exceeds: the stop's hold and lift are played
    one target per frame (never by the operator itself), every step within the arm's limit (no
    clipping), the stop is logged in one line, and the arm ends lifted clear, holding still, after
    the episode's 2741 frames."""
    import dataclasses

    from lerobot_teleoperator_hapticlog.policy_operator import HapticlogPolicy, HapticlogPolicyConfig

    from hapticlog.episode import APPROACH_FRAMES, DEMO_FRAMES, LIFT_FRAMES, RETREAT_FRAMES
    from hapticlog.replay import player
    from hapticlog.robots import PyBulletIiwaConfig
    from hapticlog.robots.pybullet_iiwa import PyBulletIiwa

    limits_of = player.default_limits
    # 3 N: the approach is in free air, the wipe presses harder (~10 N on this sponge)
    monkeypatch.setattr(player, "default_limits", lambda arm: dataclasses.replace(limits_of(arm), max_normal_force=3.0))
    arm = PyBulletIiwa(PyBulletIiwaConfig(sponge=HELD_OUT, start="contact"))
    arm.connect()
    teleop = HapticlogPolicy(HapticlogPolicyConfig(policy=str(trained_policy)))
    teleop.connect()
    sent, z = [], []
    try:
        for _ in range(DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES + RETREAT_FRAMES + 1):
            arm.get_observation()
            action = teleop.get_action()
            sent.append(arm.send_action(action))  # what reached the arm: clipped, if a step were too long
            z.append(arm.get_observation()["z"])
    finally:
        arm.disconnect()
    assert teleop._stopped, "the 3 N limit stopped the wipe"
    said = [r.getMessage() for r in caplog.records if "force stop at playback frame" in r.getMessage()]
    assert len(said) == 1 and "reads as wipe frames" in said[0]  # one line: lerobot-record exits 0
    commanded = np.array([[a[k] for k in "xyz"] for a in sent])
    steps = np.linalg.norm(np.diff(commanded, axis=0), axis=1)
    assert steps.max() <= arm.config.max_relative_target
    wipe = slice(400 + LIFT_FRAMES + APPROACH_FRAMES, DEMO_FRAMES + LIFT_FRAMES + APPROACH_FRAMES)
    lowest = min(z[wipe])
    assert z[-1] > lowest + 0.04  # lifted clear (lift_height 5 cm) ...
    np.testing.assert_array_equal(commanded[-20:], commanded[-1:].repeat(20, axis=0))  # ... and holding there

"""lerobot-record with hapticlog's operators, as a new user runs it (docs/lerobot.md): read back in
hapticlog's alignment and phases, the documented --resume flow, one episode per run, and
refusals in one line."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from test_lerobot_cli import BIN, SEED, SPONGE, lerobot

from hapticlog.errors import HapticlogError

RECORD = [
    "--robot.type=pybullet_iiwa",
    "--robot.start=contact",
    "--teleop.type=hapticlog_demonstrator",
    "--dataset.repo_id=local/demos",
    "--dataset.fps=100",
    "--dataset.episode_time_s=60",
    "--dataset.reset_time_s=0",
    "--dataset.single_task=Wipe the sponge",  # any task text: kept as the episode's task
    "--dataset.push_to_hub=false",
    "--dataset.video=false",
    "--play_sounds=false",
]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One lerobot-record demonstration of SPONGE, and `hapticlog record demo`'s of the same sponge and seed."""
    from hapticlog.record.demos import demo_seed, record_demos
    from hapticlog.sponges import GRID

    tmp = tmp_path_factory.mktemp("lerobot_fixes")
    root = tmp / "lr"
    lerobot(
        "record",
        *RECORD,
        f"--robot.sponge={SPONGE}",
        f"--teleop.seed={demo_seed(SEED, 0)}",
        f"--dataset.root={root}",
        "--dataset.num_episodes=1",
        tmp=tmp,
    )
    record_demos(tmp / "hl", [GRID[SPONGE]], seed=SEED)
    return tmp, root, tmp / "hl"


@pytest.mark.slow
def test_a_lerobot_recording_reads_as_hapticlogs_own(recorded):
    from hapticlog.dataset.reader import HapticDataset

    _, root, hl = recorded
    got, want = HapticDataset.open(root, "demo"), HapticDataset.open(hl, "demo")
    assert got.meta["recording"]["recorded_by"] == "lerobot-record" and "alignment" in got.meta["recording"]
    # the very frames of `hapticlog record demo`: observations and phase labels, and the exploration's
    # commands (in the wipe LeRobot stores the hand's commands, hapticlog the measured position)
    a, b = got.episode(0), want.episode(0)
    assert len(a) == len(b)
    for field in ("force", "state", "phase"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.action[:400], b.action[:400])
    np.testing.assert_array_equal(got.wipe_motion(), want.wipe_motion())
    # ... so hapticlog's own replay of it passes the safety checks and completes
    proc = subprocess.run(
        [str(BIN / "hapticlog"), "replay", "--dataset", str(root), "--episode", "0"],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


@pytest.mark.slow
def test_a_task_text_is_kept_as_the_episodes_task(recorded):
    """`--dataset.single_task="Wipe the sponge"` is the episode's task in LeRobot's data, and hapticlog's
    commands read the recording (phases by frame number), not calling the task unknown."""
    from lerobot.datasets import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset, protocol_phases
    from hapticlog.episode import PHASES

    tmp, root, _ = recorded
    assert list(LeRobotDataset("local/demos", root=root).meta.tasks.index) == ["Wipe the sponge"]
    ep = HapticDataset.open(root, "demo").episode(0)
    np.testing.assert_array_equal(ep.phase[:400], protocol_phases(np.arange(400)))
    assert (ep.phase[400:] == PHASES.index("wipe")).all()
    proc = subprocess.run(
        [str(BIN / "hapticlog"), "view", str(root), "--rrd", str(tmp / "task.rrd")],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0 and "unknown task" not in proc.stderr, proc.stderr[-2000:]


@pytest.mark.slow
def test_the_documented_resume_adds_the_next_sponge(recorded):
    from lerobot.datasets import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import demo_seed

    tmp, root, _ = recorded
    resumed = tmp / "resumed"
    shutil.copytree(root, resumed)
    lerobot(
        "record",
        *RECORD,
        "--robot.sponge=k2-f2",
        f"--teleop.seed={demo_seed(SEED, 1)}",
        f"--dataset.root={resumed}",
        "--dataset.num_episodes=1",
        "--resume=true",
        tmp=tmp,
    )
    assert LeRobotDataset("local/demos", root=resumed).meta.total_episodes == 2
    ds = HapticDataset.open(resumed, "demo")
    assert [s.name for s in ds.sponges] == [SPONGE, "k2-f2"]
    first = HapticDataset.open(root, "demo").episode(0)
    np.testing.assert_array_equal(ds.episode(0).state, first.state)  # the recorded episode is kept as it was
    assert ds.wipe_motion().shape == (2, 2000, 3)


def _one_line(proc: subprocess.CompletedProcess, says: str) -> None:
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("hapticlog: error:")]
    assert len(lines) == 1 and says in lines[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]


def test_lerobot_record_refuses_more_than_one_episode_before_recording(tmp_path):
    root = tmp_path / "two"
    proc = lerobot(
        "record",
        *RECORD,
        f"--robot.sponge={SPONGE}",
        f"--dataset.root={root}",
        "--dataset.num_episodes=2",
        tmp=tmp_path,
        check=False,
    )
    _one_line(proc, "--dataset.num_episodes=1")
    assert not root.exists()  # refused when the command line is read, before anything is made


def test_a_refusal_inside_lerobot_teleoperate_is_one_line(tmp_path):
    proc = lerobot(
        "teleoperate",
        "--robot.type=pybullet_iiwa",
        f"--robot.sponge={SPONGE}",
        "--teleop.type=hapticlog_demonstrator",
        "--fps=100",
        "--teleop_time_s=1",
        tmp=tmp_path,
        check=False,
    )
    _one_line(proc, "pass --robot.start=contact")


@pytest.mark.slow
def test_hapticlog_does_not_append_its_frames_to_a_lerobot_recording(recorded):
    from hapticlog.dataset.writer import HapticDatasetWriter

    _, root, _ = recorded
    before = sorted((p.relative_to(root), p.stat().st_size) for p in root.rglob("*") if p.is_file())
    with pytest.raises(HapticlogError, match="recorded by lerobot-record"):
        HapticDatasetWriter.open(root, "demo")
    assert sorted((p.relative_to(root), p.stat().st_size) for p in root.rglob("*") if p.is_file()) == before


def test_lerobot_record_with_the_policy_operator_marks_a_replay_dataset(tmp_path):
    """What lerobot-record's parser and feature aggregation do with --teleop.type=hapticlog_policy."""
    import draccus
    from lerobot.datasets.pipeline_features import aggregate_pipeline_dataset_features, create_initial_features
    from lerobot.processor import make_default_processors
    from lerobot.scripts import lerobot_record
    from lerobot_robot_hapticlog import install_feature_groups
    from lerobot_teleoperator_hapticlog import record_checks
    from lerobot_teleoperator_hapticlog.record_checks import install_record_checks

    from hapticlog.dataset.labels import KIND_INFO_KEY
    from hapticlog.robots import PyBulletIiwaConfig
    from hapticlog.robots.pybullet_iiwa import PyBulletIiwa

    install_feature_groups()  # as the plugins do when lerobot-record is the running program
    install_record_checks()
    args = [
        "--robot.type=pybullet_iiwa",
        "--robot.start=contact",
        "--teleop.type=hapticlog_policy",
        f"--teleop.policy={tmp_path}",  # a folder: the checkpoint itself is read at frame 400
        "--dataset.repo_id=local/rollout",
        "--dataset.fps=100",
        "--dataset.single_task=wipe",
    ]
    try:
        draccus.parse(lerobot_record.RecordConfig, args=[*args, "--dataset.num_episodes=1"])
        robot = PyBulletIiwa(PyBulletIiwaConfig(sponge=SPONGE))
        _, _, observation_processor = make_default_processors()
        # as lerobot-record builds its dataset's features
        features = lerobot_record.combine_feature_dicts(
            aggregate_pipeline_dataset_features(
                pipeline=observation_processor,
                initial_features=create_initial_features(observation=robot.observation_features),
                use_videos=False,
            )
        )
        assert features["label.sponge"]["info"] == {KIND_INFO_KEY: "replay"}
        with pytest.raises(HapticlogError, match="records one episode per run"):
            draccus.parse(lerobot_record.RecordConfig, args=[*args, "--dataset.num_episodes=3"])
    finally:
        record_checks._KIND.clear()
        record_checks._RUN.clear()


@pytest.mark.slow
def test_a_lerobot_recording_goes_through_mcap_with_its_phases(recorded, tmp_path):
    from hapticlog.dataset.reader import HapticDataset

    _, root, hl = recorded
    bag, back = tmp_path / "demo.mcap", tmp_path / "back"
    for args in (
        ["export", "mcap", str(root), "--episode", "0", "--out", str(bag)],
        ["import", "mcap", str(bag), "--root", str(back)],
    ):
        proc = subprocess.run([str(BIN / "hapticlog"), *args], check=False, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    got, want = HapticDataset.open(back, "demo").episode(0), HapticDataset.open(hl, "demo").episode(0)
    np.testing.assert_array_equal(got.phase, want.phase)
    np.testing.assert_allclose(got.state, want.state, atol=1e-6)


@pytest.mark.slow
def test_lerobot_merges_a_lerobot_recording_with_a_hapticlog_dataset(recorded, tmp_path):
    """`lerobot-edit-dataset --operation.type merge` of a lerobot-record demonstration and a `hapticlog
    record demo` dataset: both recorders store the label as `label.sponge` (no policy input) with the
    one kind mark, so LeRobot's merge (which compares the features exactly) accepts the two;
    LeRobotDataset reads the result, and hapticlog's reader refuses it in one line (its episodes are
    in two frame alignments) naming `hapticlog dataset merge`."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset

    tmp, root, hl = recorded
    out = tmp_path / "merged"
    lerobot(
        "edit-dataset",
        f"--new_repo_id=local/{out.name}",
        f"--new_root={out}",
        "--operation.type=merge",
        "--operation.repo_ids=['local/lr', 'local/hl']",
        f"--operation.roots=['{root}', '{hl}']",
        tmp=tmp,
        check=True,
    )
    ds = LeRobotDataset("local/merged", root=out)
    assert ds.meta.total_episodes == 2
    assert list(ds.meta.episodes["length"]) == [2441, 2440]  # the lift recorded by both
    assert ds.meta.features["label.sponge"]["info"] == {"hapticlog_kind": "demo"}
    assert "observation.sponge" not in ds.meta.features
    assert ds[0]["observation.force"].shape == (6,) and ds[2441]["observation.force"].shape == (6,)
    assert ds[0]["label.sponge"].shape == (3,)
    with pytest.raises(HapticlogError, match=r"recorded by lerobot-record \(episode 0.*hapticlog dataset merge") as err:
        HapticDataset.open(out)
    assert "\n" not in str(err.value)
    # each source still reads as before
    assert HapticDataset.open(root, "demo").num_episodes == 1 and HapticDataset.open(hl, "demo").num_episodes == 1


def test_recordings_with_the_old_recorder_mark_still_read_as_lerobot_recordings(tmp_path):
    """Recordings made before both recorders wrote `hapticlog_kind` carry hapticlog_lerobot_record_kind."""
    import json

    from hapticlog.dataset.lerobot_recorded import in_lerobot_alignment, lerobot_recorded_meta

    sponge = {"dtype": "float32", "shape": [3], "names": ["stiffness", "lateral_friction", "spinning_friction"]}
    for kind in ("demo", "replay"):
        root = tmp_path / kind
        (root / "meta").mkdir(parents=True)
        info = {
            "robot_type": "pybullet_iiwa",
            "features": {"observation.sponge": {**sponge, "info": {"hapticlog_lerobot_record_kind": kind}}},
        }
        (root / "meta/info.json").write_text(json.dumps(info))
        meta = lerobot_recorded_meta(root)
        assert meta is not None and meta["kind"] == kind and meta["recording"]["recorded_by"] == "lerobot-record"
        assert in_lerobot_alignment(root)

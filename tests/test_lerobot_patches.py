"""The plugins' patches of LeRobot internals (docs/lerobot.md, the porting surface): each leaves
LeRobot's behaviour unchanged for a type that is not hapticlog's, and a LeRobot release other than
the one they were written for is reported."""

from __future__ import annotations

import types
import warnings

import pytest

from hapticlog.errors import HapticlogError
from hapticlog.lerobot_version import LEROBOT_PATCHED, LeRobotVersionWarning, check_lerobot_version, require


def test_installed_lerobot_is_the_one_patched_and_no_warning_is_given():
    with warnings.catch_warnings():
        warnings.simplefilter("error", LeRobotVersionWarning)
        assert check_lerobot_version() is None
    assert check_lerobot_version(LEROBOT_PATCHED) is None


def test_another_lerobot_release_is_reported_in_one_warning_naming_both_versions():
    with pytest.warns(LeRobotVersionWarning) as caught:
        problem = check_lerobot_version("0.7.0")
    assert problem is not None and "\n" not in problem
    assert "LeRobot 0.7.0 is installed" in problem and f"lerobot=={LEROBOT_PATCHED}" in problem
    assert "porting surface" in problem and str(caught[0].message) == problem
    with warnings.catch_warnings():
        warnings.simplefilter("error", LeRobotVersionWarning)
        assert check_lerobot_version("0.7.0") == problem  # once per process, not once per patch


def test_a_name_a_patch_needs_that_lerobot_no_longer_has_is_one_error():
    module = types.ModuleType("lerobot.scripts.lerobot_record")
    with pytest.raises(HapticlogError, match=r"lerobot_record\.combine_feature_dicts is not in LeRobot .*0\.6\.1"):
        require(module, "combine_feature_dicts")


def test_feature_groups_pass_another_robots_features_to_lerobot_unchanged():
    from lerobot.datasets import pipeline_features
    from lerobot_robot_hapticlog import install_feature_groups

    install_feature_groups()
    patched = pipeline_features.hw_to_dataset_features
    original = patched.__wrapped__
    other = {"shoulder.pos": float, "elbow.pos": float, "gripper.pos": float}
    for prefix in ("observation", "action"):
        assert patched(other, prefix, False) == original(other, prefix, False)


def _record_module(**names):
    return types.SimpleNamespace(record_loop=lambda: None, **names)


def test_lerobot_record_patches_leave_another_teleoperators_run_unchanged(tmp_path, monkeypatch):
    from lerobot_teleoperator_hapticlog import episode_end, record_checks

    monkeypatch.setattr(record_checks, "_KIND", [])
    monkeypatch.setattr(record_checks, "_RUN", [])
    features = {"observation.sponge": {"dtype": "float32", "shape": (3,), "names": ["a", "b", "c"]}}

    # combine_feature_dicts: no mark added for a run hapticlog did not check
    combine = record_checks._marking(lambda *dicts: {k: dict(v) for d in dicts for k, v in d.items()})
    assert combine(features) == features

    # RecordConfig.__post_init__: another teleoperator type is not checked, and no kind is kept
    cfg = types.SimpleNamespace(teleop=types.SimpleNamespace(type="so101_leader"), robot=None, dataset=None)
    assert record_checks.check_record_config(cfg) is None
    assert record_checks._KIND == [] and record_checks._RUN == []

    # record: a failing run of another teleoperator keeps the folder it made, and its exception
    made = tmp_path / "dataset"

    def failing_record():
        made.mkdir()
        raise RuntimeError("lerobot's own failure")

    with pytest.raises(RuntimeError, match="lerobot's own failure"):
        record_checks._cleaning(failing_record)()
    assert made.is_dir()

    # init_keyboard_listener: LeRobot's listener and events returned as they are
    listener, events = object(), {"exit_early": False}
    assert episode_end._remembering(lambda: (listener, events))() == (listener, events)
    assert events == {"exit_early": False}


def test_lerobot_records_recordconfig_checks_only_hapticlogs_operators():
    """The installed wrappers on lerobot-record's real module: another teleoperator's command line
    parses as LeRobot parses it."""
    import draccus
    from lerobot.scripts import lerobot_record
    from lerobot_teleoperator_hapticlog import record_checks
    from lerobot_teleoperator_hapticlog.record_checks import install_record_checks

    install_record_checks()
    assert getattr(lerobot_record.RecordConfig.__post_init__, "_hapticlog_checks", False)
    args = [
        "--robot.type=so101_follower",
        "--robot.port=/dev/null",
        "--teleop.type=so101_leader",
        "--teleop.port=/dev/null",
        "--dataset.repo_id=local/other",
        "--dataset.single_task=pick",
        "--dataset.fps=30",
        "--dataset.num_episodes=3",
    ]
    cfg = draccus.parse(lerobot_record.RecordConfig, args=args)
    assert cfg.dataset.num_episodes == 3 and cfg.dataset.fps == 30  # what hapticlog's operators refuse
    assert record_checks._KIND == []


def test_frame_label_passes_another_feature_set_through_unchanged():
    """lerobot-record's build_dataset_frame, wrapped: a feature set without hapticlog's `label.sponge`
    (another robot's) and the action frame get LeRobot's frame as it is; the arm's observation frame
    gets the label too, which LeRobot's function skips (its key starts with neither prefix)."""
    import numpy as np
    from lerobot.utils.feature_utils import build_dataset_frame
    from lerobot_robot_hapticlog.dataset_features import install_frame_label

    module = _record_module(build_dataset_frame=build_dataset_frame)
    install_frame_label(module)
    install_frame_label(module)  # idempotent
    patched = module.build_dataset_frame
    assert patched.__wrapped__ is build_dataset_frame and not hasattr(build_dataset_frame, "_hapticlog_label")

    vector = {"dtype": "float32", "shape": (3,)}
    other = {
        "observation.state": {**vector, "names": ["shoulder.pos", "elbow.pos", "gripper.pos"]},
        "action": {**vector, "names": ["shoulder.pos", "elbow.pos", "gripper.pos"]},
        "label.other": {**vector, "names": ["stiffness", "lateral_friction", "spinning_friction"]},
    }
    values = {"shoulder.pos": 1.0, "elbow.pos": 2.0, "gripper.pos": 3.0, "stiffness": 300.0}
    for prefix in ("observation", "action"):
        got, want = patched(other, values, prefix), build_dataset_frame(other, values, prefix)
        assert got.keys() == want.keys() and all(np.array_equal(got[k], want[k]) for k in want)

    from hapticlog.dataset.labels import SPONGE_KEY
    from hapticlog.sponges import SPONGE_NAMES

    arm = {**other, SPONGE_KEY: {**vector, "names": list(SPONGE_NAMES)}}
    sponge = dict(zip(SPONGE_NAMES, (300.0, 0.5, 0.01), strict=True))
    frame = patched(arm, {**values, **sponge}, "observation")
    np.testing.assert_array_equal(frame[SPONGE_KEY], np.array([300.0, 0.5, 0.01], dtype=np.float32))
    assert SPONGE_KEY not in patched(arm, {**values, **sponge}, "action")

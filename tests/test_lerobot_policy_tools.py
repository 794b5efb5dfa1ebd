"""The places where LeRobot 0.6.1's own tools meet the haptic_lfd policy's limits (docs/lerobot.md):
its loaders override processor steps by name, and lerobot-rollout cannot run the policy, and says
which command does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hapticlog.errors import HapticlogError

BIN = Path(sys.executable).parent
PRE = "policy_preprocessor.json"
TRAIN = ["k1-f1", "k2-f2", "k3-f3", "k4-f1"]


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """A haptic_lfd checkpoint written by `hapticlog train lfd` (few epochs: only its files matter)."""
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import record_demos
    from hapticlog.record.recorder import record_exploration
    from hapticlog.sponges import GRID
    from hapticlog.train.api import pretrain, train_lfd

    tmp = tmp_path_factory.mktemp("gaps")
    record_exploration(tmp / "explore", 20, seed=0)
    encoder = pretrain(HapticDataset.open(tmp / "explore").exploration_forces(), tmp / "enc", epochs=5, progress=False)
    record_demos(tmp / "demos", [GRID[s] for s in TRAIN], seed=0)
    ds = HapticDataset.open(tmp / "demos", "demo")
    out = train_lfd(encoder, ds.exploration_forces(), ds.wipe_motion(), tmp / "policy", epochs=50, progress=False)
    return Path(out), ds.exploration_forces()[:1]


def _edit_pre(path: Path, edit) -> None:
    raw = json.loads((path / PRE).read_text())
    edit(raw["steps"])
    (path / PRE).write_text(json.dumps(raw))


def test_lerobots_loader_applies_its_overrides_to_the_saved_processors(policy):
    import torch
    from lerobot.policies import make_pre_post_processors

    from hapticlog.train.checkpoints import load_checkpoint

    path, forces = policy
    model, pre, post = load_checkpoint(path)  # the verified loader
    # what lerobot-rollout (rollout/context.py) and lerobot-train --policy.path pass
    lr_pre, lr_post = make_pre_post_processors(
        policy_cfg=model.config,
        pretrained_path=str(path),
        preprocessor_overrides={
            "device_processor": {"device": "cpu"},
            "rename_observations_processor": {"rename_map": {}},
        },
    )
    x = {"observation.force": torch.as_tensor(forces)}
    with torch.no_grad():
        ours = post(model.predict_action_chunk(pre(dict(x))))
        theirs = lr_post(model.predict_action_chunk(lr_pre(dict(x))))
    assert ours.shape == (1, 2000, 3)
    torch.testing.assert_close(theirs, ours, rtol=0, atol=0)


def test_verified_loader_takes_checkpoints_from_before_the_rename_step_and_only_an_empty_map(policy, tmp_path):
    import shutil

    from hapticlog.train.checkpoints import load_checkpoint

    path, _ = policy
    steps = [s["registry_name"] for s in json.loads((path / PRE).read_text())["steps"]]
    assert steps[-1] == "rename_observations_processor"
    want = load_checkpoint(path)[0].state_dict()

    old = shutil.copytree(path, tmp_path / "old")  # as every checkpoint saved before the step existed
    _edit_pre(old, lambda steps: steps.pop())
    got = load_checkpoint(old)[0].state_dict()
    assert all(np.array_equal(got[k].numpy(), want[k].numpy()) for k in want)

    # a map would feed the policy some other observation under the name observation.force
    remap = shutil.copytree(path, tmp_path / "remap")
    _edit_pre(remap, lambda steps: steps[-1]["config"].update(rename_map={"observation.state": "observation.force"}))
    with pytest.raises(HapticlogError, match="rename_map"):
        load_checkpoint(remap)


@pytest.mark.slow
def test_lerobot_rollout_names_the_command_that_runs_the_policy(policy, tmp_path):
    path, _ = policy
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "hf")}
    proc = subprocess.run(
        [
            str(BIN / "lerobot-rollout"),
            "--strategy.type=base",
            f"--policy.path={path}",
            "--robot.type=pybullet_iiwa",
            "--robot.sponge=k2-f3",
            "--fps=100",
            "--duration=5",
        ],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr  # one line, as hapticlog's own CLI refuses
    last = proc.stderr.strip().splitlines()[-1]
    # past LeRobot's processor loading (no KeyError), refused at the first tick, before any action
    assert "KeyError" not in proc.stderr
    assert "lerobot-rollout hands a policy only a robot's .pos/.vel features" in last, last
    assert "lerobot-record --teleop.type=hapticlog_policy --teleop.policy=POL" in last

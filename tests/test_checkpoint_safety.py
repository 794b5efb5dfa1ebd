"""Checkpoint safety (issue 15 items 1, 7, 8, 10): loading never runs code, saving is atomic and
never replaces a folder that is not a checkpoint, training never saves NaN, and every tampered
checkpoint gives one line. All on a real checkpoint trained by the CLI on real recordings."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
import torch
from safetensors.torch import load, save_file

from hapticlog.errors import HapticlogError

HL = str(Path(sys.executable).with_name("hapticlog"))
PRE, POST = "policy_preprocessor.json", "policy_postprocessor.json"
PRE_STATE = "policy_preprocessor_step_1_haptic_lfd_minmax.safetensors"
POST_STATE = "policy_postprocessor_step_0_haptic_lfd_motion_unscale.safetensors"
PWN_STEP = {"class": "subprocess.Popen", "config": {"args": ["touch", "PWNED"]}}


def _cli(*args):
    from typer.testing import CliRunner

    from hapticlog.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def _run(*args, cwd):
    """The installed CLI in a subprocess: (exit code, stderr lines)."""
    r = subprocess.run([HL, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600)
    return r.returncode, [ln for ln in r.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """The issue's set-up, through the CLI: 4 explorations, 2 demos, a 3-epoch encoder, a short lfd."""
    from hapticlog.dataset.reader import HapticDataset

    t = tmp_path_factory.mktemp("ckpt")
    for args in (
        ["record", "explore", "--root", t / "ex", "-n", 4, "--seed", 0],
        ["record", "demo", "--root", t / "demo", "--sponges", "k1-f1,k2-f2"],
        ["train", "pretrain", "--explore", t / "ex", "--out", t / "enc", "--epochs", 3],
        [
            "train",
            "lfd",
            "--encoder",
            t / "enc",
            "--demos",
            t / "demo",
            "--train-sponges",
            "k1-f1,k2-f2",
            "--out",
            t / "lfd",
            "--epochs",
            40,
        ],
    ):
        r = _cli(*args)
        assert r.exit_code == 0, (args, r.output, r.exception)
    ds = HapticDataset.open(t / "demo")
    return {
        "root": t,
        "enc": t / "enc",
        "lfd": t / "lfd",
        "demo": t / "demo",
        "forces": ds.exploration_forces(),
        "motion": ds.wipe_motion(),
    }


def load_file(path: Path) -> dict[str, torch.Tensor]:
    """Tensors of a safetensors file, in memory (so the file can be rewritten in place)."""
    return load(Path(path).read_bytes())


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _edit_json(path: Path, fn) -> None:
    raw = json.loads(path.read_text())
    fn(raw)  # edits raw in place
    path.write_text(json.dumps(raw))


def _outputs(policy_dir, forces):
    from hapticlog.train import inference

    inference._load_once.cache_clear()
    return inference.generate_motion(policy_dir, forces)


# ------------------------------------------------------------------------------------------------
# 1. loading never runs code
# ------------------------------------------------------------------------------------------------
def test_processor_step_naming_any_class_is_refused_before_it_runs(setup, tmp_path, monkeypatch):
    from hapticlog.train.api import train_lfd
    from hapticlog.train.checkpoints import load_checkpoint

    monkeypatch.chdir(tmp_path)  # where `touch PWNED` would land
    pwn = _copy(setup["lfd"], tmp_path / "pwn")
    _edit_json(pwn / PRE, lambda d: d["steps"].insert(0, PWN_STEP))
    with pytest.raises(HapticlogError, match=r"subprocess\.Popen") as err:
        load_checkpoint(pwn)
    assert "\n" not in str(err.value)
    with pytest.raises(HapticlogError, match=r"subprocess\.Popen"):
        _outputs(pwn, setup["forces"][:1])
    enc = _copy(setup["enc"], tmp_path / "enc_pwn")  # train lfd --encoder path
    _edit_json(enc / POST, lambda d: d["steps"].append(PWN_STEP))
    with pytest.raises(HapticlogError, match=r"subprocess\.Popen"):
        train_lfd(enc, setup["forces"], setup["motion"], tmp_path / "out", epochs=2, progress=False)
    assert not (tmp_path / "out").exists()
    # the same step hidden behind an allowed registry name, or a real LeRobot step by class path
    sneaky = _copy(setup["lfd"], tmp_path / "sneaky")
    _edit_json(sneaky / PRE, lambda d: d["steps"][0].update(PWN_STEP))
    with pytest.raises(HapticlogError, match=r"subprocess\.Popen"):
        load_checkpoint(sneaky)
    assert not (tmp_path / "PWNED").exists()
    # the exact file of the issue, through the CLI
    code, lines = _run(
        "replay", "--policy", pwn, "--sponge", "k2-f2", "--reference", setup["demo"], "--dry-run", cwd=tmp_path
    )
    assert code == 2 and len(lines) == 1 and lines[0].startswith("hapticlog: error: ") and "Popen" in lines[0]
    assert not (tmp_path / "PWNED").exists()


# ------------------------------------------------------------------------------------------------
# 7. --out rules and atomic saving
# ------------------------------------------------------------------------------------------------
def test_out_refuses_files_and_foreign_folders_and_needs_overwrite(setup, tmp_path):
    lfd_args = [
        "train",
        "lfd",
        "--encoder",
        setup["enc"],
        "--demos",
        setup["demo"],
        "--train-sponges",
        "k1-f1",
        "--epochs",
        3,
    ]
    # an existing file: refused before any data is read (the missing dataset is never reached)
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    r = _cli("train", "pretrain", "--explore", tmp_path / "missing", "--out", f, "--epochs", 1)
    assert isinstance(r.exception, HapticlogError) and "existing file" in str(r.exception)
    assert f.read_text() == "mine"
    # a user's folder with a config.json is left alone
    user = tmp_path / "user"
    user.mkdir()
    (user / "config.json").write_text('{"mine": 1}')
    r = _cli(*lfd_args, "--out", user, "--overwrite")
    assert isinstance(r.exception, HapticlogError) and "not a hapticlog checkpoint" in str(r.exception)
    assert (user / "config.json").read_text() == '{"mine": 1}' and len(list(user.iterdir())) == 1
    # a checkpoint with a user's file in it is not a checkpoint to replace either
    mixed = _copy(setup["lfd"], tmp_path / "mixed")
    (mixed / "notes.md").write_text("my notes")  # (README.md is the checkpoint's own model card)
    r = _cli(*lfd_args, "--out", mixed, "--overwrite")
    assert isinstance(r.exception, HapticlogError) and "notes.md" in str(r.exception)
    # an existing checkpoint: refused without --overwrite, replaced with it
    ckpt = _copy(setup["lfd"], tmp_path / "ckpt")
    before = (ckpt / "loss_history.json").read_text()
    r = _cli(*lfd_args, "--out", ckpt)
    assert isinstance(r.exception, HapticlogError) and "--overwrite" in str(r.exception)
    assert (ckpt / "loss_history.json").read_text() == before
    r = _cli(*lfd_args, "--out", ckpt, "--overwrite")
    assert r.exit_code == 0, r.output
    assert json.loads((ckpt / "loss_history.json").read_text())["epochs"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "mixed", "notes.txt", "user"]  # no leftovers
    # an empty folder is filled
    (tmp_path / "empty").mkdir()
    assert _cli(*lfd_args, "--out", tmp_path / "empty").exit_code == 0


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_crash_mid_save_leaves_the_old_checkpoint_intact(setup, tmp_path, monkeypatch):
    import hapticlog.train.checkpoints as checkpoints
    from hapticlog.train.api import train_lfd

    old = _copy(setup["lfd"], tmp_path / "lfd")
    files, ref = _snapshot(old), _outputs(old, setup["forces"])

    def boom(*a, **k):  # after weights, processors and statistics of the new model are written
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(checkpoints, "_plot", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        train_lfd(
            setup["enc"],
            setup["forces"][:1],
            setup["motion"][:1],
            old,
            epochs=5,
            seed=9,
            progress=False,
            overwrite=True,
        )
    assert _snapshot(old) == files
    np.testing.assert_array_equal(_outputs(old, setup["forces"]), ref)
    assert [p.name for p in tmp_path.iterdir()] == ["lfd"]  # the partial folder was removed


def test_kill_9_mid_save_leaves_the_old_checkpoint_intact(setup, tmp_path):
    old = _copy(setup["lfd"], tmp_path / "lfd")
    files, ref = _snapshot(old), _outputs(old, setup["forces"])
    np.save(tmp_path / "f.npy", setup["forces"][:1])
    np.save(tmp_path / "m.npy", setup["motion"][:1])
    script = f"""
import os, signal, numpy as np
import lerobot.processor.pipeline as pl
import hapticlog.train.api as training
real = pl.DataProcessorPipeline.save_pretrained
def save_then_die(self, d, **k):
    real(self, d, **k)
    if self.name == "policy_preprocessor":  # new weights and pre-processor statistics are on disk
        os.kill(os.getpid(), signal.SIGKILL)
pl.DataProcessorPipeline.save_pretrained = save_then_die
training.train_lfd({str(setup["enc"])!r}, np.load("f.npy"), np.load("m.npy"), "lfd", epochs=5, seed=9,
                   progress=False, overwrite=True)
"""
    r = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == -9, r.stderr[-2000:]
    assert _snapshot(old) == files
    np.testing.assert_array_equal(_outputs(old, setup["forces"]), ref)


# ------------------------------------------------------------------------------------------------
# 8. no NaN checkpoint, implausible inputs refused
# ------------------------------------------------------------------------------------------------
def test_training_refuses_non_finite_losses_and_implausible_inputs(setup, tmp_path):
    from hapticlog.train.api import pretrain, train_lfd

    f, m = setup["forces"], setup["motion"]
    with pytest.raises(HapticlogError, match=r"became (nan|inf).* at epoch \d+, step \d+"):
        train_lfd(setup["enc"], f, m, tmp_path / "diverged", epochs=50, lr=1e30, progress=False)
    with pytest.raises(HapticlogError, match=r"pre-training loss .* at epoch \d+, step \d+"):
        pretrain(f, tmp_path / "diverged_enc", epochs=3, lr=1e30, progress=False)
    spike = f.copy()
    spike[1, 250, 2] = 1e30  # the spike `import mcap` accepted
    with pytest.raises(HapticlogError, match="implausible fz"):
        train_lfd(setup["enc"], spike, m, tmp_path / "spike", epochs=5, progress=False)
    with pytest.raises(HapticlogError, match="implausible fz"):
        pretrain(spike, tmp_path / "spike_enc", epochs=1, progress=False)
    flat = f.copy()
    flat[..., 3] = 0.25
    with pytest.raises(HapticlogError, match="channel tx is constant"):
        pretrain(flat, tmp_path / "flat_enc", epochs=1, progress=False)
    mm = m.copy()
    mm[..., 0] *= 1000  # millimetres given as metres
    with pytest.raises(HapticlogError, match="implausible x"):
        train_lfd(setup["enc"], f, mm, tmp_path / "mm", epochs=5, progress=False)
    # an encoder whose statistics have min = max on a channel
    enc = _copy(setup["enc"], tmp_path / "flat_stats")
    for name in (PRE_STATE, POST_STATE):
        st = load_file(enc / name)
        st["force_max"][4] = st["force_min"][4]
        save_file(st, enc / name)
    with pytest.raises(HapticlogError, match=r"channel 4 .* cannot be scaled"):
        train_lfd(enc, f, m, tmp_path / "from_flat", epochs=5, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat_stats"]  # nothing was saved


# ------------------------------------------------------------------------------------------------
# 10. tampered checkpoints: one line each
# ------------------------------------------------------------------------------------------------
def _weights(fn):
    def edit(d):
        st = load_file(d / "model.safetensors")
        fn(st)
        save_file(st, d / "model.safetensors")

    return edit


def _stats(fn, names=(PRE_STATE, POST_STATE)):
    def edit(d):
        for name in names:
            st = load_file(d / name)
            fn(st)
            save_file(st, d / name)

    return edit


def _config(fn):
    return lambda d: _edit_json(d / "config.json", fn)


def _set(key, value):
    return lambda raw: raw.update({key: value})


TAMPERINGS = {
    "weights garbage": lambda d: (d / "model.safetensors").write_bytes(os.urandom(4096)),
    "weights missing": lambda d: (d / "model.safetensors").unlink(),
    "weights empty": lambda d: (d / "model.safetensors").write_bytes(b""),
    "weights truncated": lambda d: (d / "model.safetensors").write_bytes((d / "model.safetensors").read_bytes()[:5000]),
    "weights as a torch pickle": lambda d: torch.save(load_file(d / "model.safetensors"), d / "model.safetensors"),
    "weight of wrong shape": _weights(lambda st: st.update({"motion_decoder.weight": torch.zeros(6000, 4)})),
    "weight float64": _weights(lambda st: st.update({"encoder.bias": st["encoder.bias"].double()})),
    "weight missing": _weights(lambda st: st.pop("encoder.bias")),
    "weight unknown": _weights(lambda st: st.update({"extra": torch.zeros(1)})),
    "weight NaN": _weights(lambda st: st["motion_decoder.bias"].__setitem__(0, float("nan"))),
    "config garbage": lambda d: (d / "config.json").write_text("{not json"),
    "config missing": lambda d: (d / "config.json").unlink(),
    "config a list": lambda d: (d / "config.json").write_text("[1, 2]"),
    "config unknown field": _config(_set("secret_hook", "os.system")),
    "config missing field": _config(lambda raw: raw.pop("latent_dim")),
    "config latent_dim string": _config(_set("latent_dim", "5")),
    "config latent_dim other size": _config(_set("latent_dim", 6)),
    "config latent_dim huge": _config(_set("latent_dim", 10**12)),
    "config kl_beta NaN": _config(_set("kl_beta", float("nan"))),
    "config dropout 1.5": _config(_set("motion_decoder_dropout", 1.5)),
    "config stage unknown": _config(_set("stage", "bogus")),
    "config feature shape a number": _config(lambda raw: raw["input_features"]["observation.force"].update(shape=6)),
    "config feature shape wrong": _config(lambda raw: raw["input_features"]["observation.force"].update(shape=[7])),
    "config filter_enabled 1": _config(_set("filter_enabled", 1)),
    "preprocessor missing": lambda d: (d / PRE).unlink(),
    "postprocessor garbage": lambda d: (d / POST).write_text("\x00\x01garbage"),
    "preprocessor step removed": lambda d: _edit_json(d / PRE, lambda raw: raw["steps"].pop(0)),
    "preprocessor scale changed": lambda d: _edit_json(d / PRE, lambda raw: raw["steps"][1]["config"].update(low=0.1)),
    "preprocessor unknown registry name": lambda d: _edit_json(
        d / PRE, lambda raw: raw["steps"][0].update(registry_name="normalizer_processor")
    ),
    "state file path traversal": lambda d: _edit_json(
        d / POST, lambda raw: raw["steps"][0].update(state_file="../../etc/passwd.safetensors")
    ),
    "state file missing": lambda d: (d / PRE_STATE).unlink(),
    "state file garbage": lambda d: (d / POST_STATE).write_bytes(b"garbage" * 10),
    "stats NaN": _stats(lambda st: st["force_min"].__setitem__(2, float("nan"))),
    "stats inf": _stats(lambda st: st["action_max"].__setitem__(0, float("inf"))),
    "stats min above max": _stats(lambda st: st.update(force_min=st["force_max"] + 1)),
    "stats wrong shape": _stats(lambda st: st.update(action_min=torch.zeros(4))),
    "stats key missing": _stats(lambda st: st.pop("action_max")),
    "stats pre and post differ": _stats(
        lambda st: st["action_max"].__setitem__(2, st["action_max"][2] + 0.01), names=(POST_STATE,)
    ),
}


@pytest.mark.parametrize("name", list(TAMPERINGS))
def test_tampered_checkpoint_gives_one_line(setup, tmp_path, name):
    from hapticlog.train.checkpoints import load_checkpoint

    d = _copy(setup["lfd"], tmp_path / "lfd")
    TAMPERINGS[name](d)
    with pytest.raises(HapticlogError) as err:
        load_checkpoint(d)
    assert "\n" not in str(err.value) and len(str(err.value)) < 400, str(err.value)


@pytest.mark.parametrize(
    "name,command",
    [
        ("weights garbage", "replay"),
        ("config unknown field", "replay"),
        ("stats NaN", "train"),
    ],
)
def test_tampered_checkpoint_one_line_through_the_cli(setup, tmp_path, name, command):
    d = _copy(setup["lfd"] if command == "replay" else setup["enc"], tmp_path / "ckpt")
    TAMPERINGS[name](d)
    if command == "replay":
        args = ["replay", "--policy", d, "--sponge", "k2-f2", "--reference", setup["demo"], "--dry-run"]
    else:
        args = [
            "train",
            "lfd",
            "--encoder",
            d,
            "--demos",
            setup["demo"],
            "--train-sponges",
            "k1-f1",
            "--out",
            tmp_path / "out",
            "--epochs",
            2,
        ]
    code, lines = _run(*args, cwd=tmp_path)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("hapticlog: error: "), lines
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------
# issue 22 item 4: a checkpoint file that is a symlink out of its folder is not followed
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["model.safetensors", "config.json", PRE, POST, PRE_STATE])
def test_a_checkpoint_file_linking_outside_its_folder_is_refused(setup, tmp_path, name):
    """The link points at a real copy of the same file, so following it would load: the refusal is
    about where the file lives, not what it holds."""
    from hapticlog.train.checkpoints import load_checkpoint

    d = _copy(setup["lfd"], tmp_path / "lfd")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.move(d / name, elsewhere / name)
    (d / name).symlink_to(elsewhere / name)
    with pytest.raises(HapticlogError) as err:
        load_checkpoint(d)
    message = str(err.value)
    assert "\n" not in message
    assert f"{d / name} is a symlink to {elsewhere / name}, outside the checkpoint folder {d}" in message
    code, lines = _run(
        "replay", "--policy", d, "--sponge", "k2-f2", "--reference", setup["demo"], "--dry-run", cwd=tmp_path
    )
    assert code == 2 and len(lines) == 1 and "outside the checkpoint folder" in lines[0], lines


def test_a_symlink_inside_the_checkpoint_folder_is_followed(setup, tmp_path):
    from hapticlog.train.checkpoints import load_checkpoint

    d = _copy(setup["lfd"], tmp_path / "lfd")
    (d / "weights").mkdir()
    shutil.move(d / "model.safetensors", d / "weights/model.safetensors")
    (d / "model.safetensors").symlink_to("weights/model.safetensors")
    load_checkpoint(d)

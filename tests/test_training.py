"""hapticlog.train / inference / `hapticlog train`: the first epoch's recorded losses equal the
paper's formulas worked in numpy at the initial weights, losses fall, frozen encoder, batched ==
separate, hand-written gradients == autograd, checkpoints reload identically, clear errors."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hapticlog.errors import HapticlogError
from hapticlog.train.api import pretrain, pretrain_batched, train_lfd, train_lfd_batched
from hapticlog.train.checkpoints import LOSS_CURVE_FILE, LOSS_HISTORY_FILE, load_checkpoint


def synthetic(n, seed=0):
    """Exploration wrench (n, 400, 6) whose press force depends on stiffness k and whose lateral
    force depends on friction mu, and a wipe (n, 2000, 3) whose depth depends on both."""
    rng = np.random.default_rng(seed)
    t = np.arange(400) / 100.0
    k = np.exp(rng.uniform(np.log(80), np.log(1000), n))
    mu = np.exp(rng.uniform(np.log(0.2), np.log(8.0), n))
    depth = 0.01 * np.clip(np.minimum(t, 2.0)[None] - 0.3, 0, None)
    fz = -k[:, None] * depth
    v = np.where(t < 2.0, 0.0, np.where(t < 3.0, 1.0, -1.0))
    f = np.zeros((n, 400, 6))
    f[..., 2] = fz
    f[..., 0] = -np.minimum(mu, 1.5)[:, None] * np.abs(fz) * v[None]
    f[..., 4] = 0.05 * f[..., 0]
    f += rng.normal(0, 0.05, f.shape)
    tt = np.arange(2000) / 100.0
    press = 0.02 * np.sqrt(200.0 / k) / (1 + 0.3 * mu)
    m = np.empty((n, 2000, 3))
    m[..., 0] = 0.5 + 0.05 * np.cos(2 * np.pi * tt / 4)
    m[..., 1] = 0.05 * np.sin(2 * np.pi * tt / 4)
    m[..., 2] = 0.3 - press[:, None]
    return f.astype(np.float32), m.astype(np.float32)


@pytest.fixture(scope="module")
def encoder_dir(tmp_path_factory):
    f, _ = synthetic(96, seed=0)
    return pretrain(f, tmp_path_factory.mktemp("enc") / "enc", epochs=15, seed=0, progress=False)


def test_vae_loss_falls_and_history_is_saved(encoder_dir):
    """The optimiser makes progress (a sanity check: what the loss is, is pinned by
    test_first_epoch_losses_are_the_formulas_at_the_initial_weights), and every epoch's recorded
    loss is its two recorded terms, beta * KL + reconstruction, with the paper's beta = 0.06."""
    hist = json.loads((encoder_dir / LOSS_HISTORY_FILE).read_text())
    loss = hist["loss"]["loss"]
    assert hist["stage"] == "pretrain" and len(loss) == 15
    assert loss[-1] < 0.85 * loss[0] and loss[-1] < min(loss[:5]), loss
    parts = np.asarray(hist["loss"]["reconstruction"]) + 0.06 * np.asarray(hist["loss"]["kl"])
    np.testing.assert_allclose(loss, parts, rtol=1e-5)
    assert (encoder_dir / LOSS_CURVE_FILE).stat().st_size > 1000
    policy, _, _ = load_checkpoint(encoder_dir)
    assert policy.config.stage == "pretrain"


def _trainer_draws(seed: int, purpose: int, shape: tuple[int, ...], kind: str) -> np.ndarray:
    """The first step's draws of a model's noise stream in hapticlog.train.core (its
    reproducibility contract: SeedSequence([seed, purpose]), _NOISE_CHUNK steps drawn at once)."""
    from hapticlog.train.core import _NOISE_CHUNK, _generator

    draw = torch.randn if kind == "normal" else torch.rand
    return draw((_NOISE_CHUNK, *shape), generator=_generator(seed, purpose))[0].numpy().astype(np.float64)


def test_first_epoch_losses_are_the_formulas_at_the_initial_weights(tmp_path):
    """One epoch of one full batch records the loss before the first update: at the seed's initial
    weights (torch.manual_seed(seed), then the policy) with the trainer's first draws, the loss
    computed here in numpy (float64) from the paper's formulas. Step 1: per exploration
    0.06 * KL(N(mu, sigma^2) || N(0, I)) (summed over the 5 latent dimensions) + the squared error
    summed over its 2400 inputs, z = mu + sigma * eps, inverted dropout 0.1 on z, ReLU output.
    Step 2 from that encoder: the squared error of the motion decoder averaged over the 6000
    outputs and the demonstrations."""
    from hapticlog.train.api import scale_batch
    from hapticlog.train.core import _generator
    from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy

    def weights(policy) -> dict[str, np.ndarray]:
        return {k: v.detach().numpy().astype(np.float64) for k, v in policy.state_dict().items()}

    def init(seed: int) -> dict[str, np.ndarray]:
        torch.manual_seed(seed)
        return weights(HapticLfdPolicy(HapticLfdConfig(device="cpu")))

    f, m = synthetic(8, seed=6)
    enc = pretrain(f, tmp_path / "enc", epochs=1, seed=5, batch_size=8, progress=False)
    hist = json.loads((enc / LOSS_HISTORY_FILE).read_text())["loss"]
    w = init(5)
    x = scale_batch(load_checkpoint(enc)[1], f)[0].numpy().astype(np.float64)
    x = x[torch.randperm(8, generator=_generator(5, 3)).numpy()]  # the epoch's order
    eps, u = _trainer_draws(5, 1, (8, 5), "normal"), _trainer_draws(5, 2, (8, 5), "uniform")
    h = x @ w["encoder.weight"].T + w["encoder.bias"]
    mu, logvar = h[:, :5], h[:, 5:]
    z = (mu + np.exp(0.5 * logvar) * eps) * (u >= 0.1) / 0.9
    rec = np.maximum(z @ w["haptic_decoder.weight"].T + w["haptic_decoder.bias"], 0.0)
    mse = ((rec - x) ** 2).sum(1).mean()
    kl = (0.5 * (mu**2 + np.exp(logvar) - 1 - logvar).sum(1)).mean()
    assert hist["kl"][0] == pytest.approx(kl, rel=1e-5)
    assert hist["reconstruction"][0] == pytest.approx(mse, rel=1e-5)
    assert hist["loss"][0] == pytest.approx(0.06 * kl + mse, rel=1e-5)

    out = train_lfd(enc, f[:5], m[:5], tmp_path / "lfd", epochs=1, seed=3, progress=False)
    motion_mse = json.loads((out / LOSS_HISTORY_FILE).read_text())["loss"]["motion_mse"]
    trained, w0 = weights(load_checkpoint(enc)[0]), init(3)
    xs, ys = scale_batch(load_checkpoint(out)[1], f[:5], m[:5])
    h = xs.numpy().astype(np.float64) @ trained["encoder.weight"].T + trained["encoder.bias"]
    eps, u = _trainer_draws(3, 11, (5, 5), "normal"), _trainer_draws(3, 12, (5, 5), "uniform")
    z = (h[:, :5] + np.exp(0.5 * h[:, 5:]) * eps) * (u >= 0.1) / 0.9
    pred = z @ w0["motion_decoder.weight"].T + w0["motion_decoder.bias"]
    assert motion_mse[0] == pytest.approx(((pred - ys.numpy()) ** 2).mean(), rel=1e-5)


def test_step2_freezes_the_encoder_bit_for_bit(encoder_dir, tmp_path):
    f, m = synthetic(8, seed=1)
    out = train_lfd(encoder_dir, f, m, tmp_path / "lfd", epochs=300, seed=3, progress=False)
    before, after = load_file(encoder_dir / "model.safetensors"), load_file(out / "model.safetensors")
    for key in ("encoder.weight", "encoder.bias", "haptic_decoder.weight", "haptic_decoder.bias"):
        assert torch.equal(before[key], after[key]), key
    assert not torch.equal(before["motion_decoder.weight"], after["motion_decoder.weight"])
    hist = json.loads((out / LOSS_HISTORY_FILE).read_text())["loss"]["motion_mse"]
    assert hist[-1] < 0.5 * hist[0]
    # the processor carries the encoder's wrench statistics, and the demos' motion statistics
    enc_pre = load_checkpoint(encoder_dir)[1].steps[1]
    lfd_pre = load_checkpoint(out)[1].steps[1]
    assert torch.equal(enc_pre.force_min, lfd_pre.force_min)
    assert torch.allclose(lfd_pre.action_min, torch.from_numpy(m.min(axis=(0, 1))))


def test_no_pretrain_baseline_trains_the_encoder(tmp_path):
    f, m = synthetic(6, seed=2)
    out = train_lfd(None, f, m, tmp_path / "joint", epochs=200, seed=0, progress=False)
    policy, _, _ = load_checkpoint(out)
    assert policy.config.stage == "joint"
    from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy

    torch.manual_seed(0)
    fresh = HapticLfdPolicy(HapticLfdConfig(device="cpu"))
    assert not torch.equal(fresh.encoder.weight, policy.encoder.weight)
    assert torch.equal(fresh.haptic_decoder.weight, policy.haptic_decoder.weight)  # unused, untouched


def test_checkpoint_reloads_with_identical_outputs(encoder_dir, tmp_path):
    import hapticlog
    from hapticlog.train import inference

    f, m = synthetic(8, seed=4)
    out = train_lfd(encoder_dir, f, m, tmp_path / "lfd", epochs=2000, seed=0, progress=False)
    ft, _ = synthetic(3, seed=5)
    a = hapticlog.generate_motion(out, ft)
    inference._load_once.cache_clear()
    b = hapticlog.generate_motion(out, ft)
    assert a.shape == (3, 2000, 3) and a.dtype == np.float32
    assert np.array_equal(a, b)
    policy, pre, post = load_checkpoint(out)
    c = post(policy.predict_action_chunk(pre({"observation.force": torch.from_numpy(ft)}))).numpy()
    assert np.array_equal(a, c)
    # trained model fits its demonstrations to within a few mm
    fit = hapticlog.generate_motion(out, f)
    assert np.abs(fit - m).mean() < 0.01


def test_fused_motion_loss_gradients_match_autograd_also_under_vmap():
    """The policy's fused linear-MSE (its own backward and vmap rule) against autograd of the plain
    expression, for one model and for K models stacked with torch.func.vmap, in float64."""
    from torch.func import vmap

    from lerobot_policy_haptic_lfd.modeling_haptic_lfd import _LinearMSE

    torch.manual_seed(0)
    K, B, L, D = 3, 4, 5, 600
    z = torch.randn(K, B, L, dtype=torch.float64, requires_grad=True)
    w = torch.randn(K, D, L, dtype=torch.float64, requires_grad=True)
    b = torch.randn(K, D, dtype=torch.float64, requires_grad=True)
    y = torch.randn(K, B, D, dtype=torch.float64)
    coef = torch.rand(K, B, dtype=torch.float64)

    def plain(z, w, b, y):
        return ((z @ w.T + b - y) ** 2).mean(-1)

    ref = (torch.stack([plain(z[k], w[k], b[k], y[k]) for k in range(K)]) * coef).sum()
    ref_grads = torch.autograd.grad(ref, (z, w, b))
    one = _LinearMSE.apply(z[1], w[1], b[1], y[1])[0]
    assert torch.allclose(one, plain(z[1], w[1], b[1], y[1]), rtol=1e-12)
    stacked = vmap(lambda *a: _LinearMSE.apply(*a)[0])(z, w, b, y)
    got_grads = torch.autograd.grad((stacked * coef).sum(), (z, w, b))
    for name, got, want in zip("zwb", got_grads, ref_grads, strict=True):
        assert torch.allclose(got, want, rtol=1e-10, atol=1e-12), name
    with pytest.raises(RuntimeError, match="modified by an inplace operation"):
        loss = _LinearMSE.apply(z[0], w[0], b[0], y[0])[0].sum()
        loss.backward(retain_graph=True)
        loss.backward()


@pytest.mark.parametrize("stage", ["pretrain", "lfd"])
def test_trainer_loss_is_policy_forward_loss(encoder_dir, stage):
    """The batched trainer's per-model loss equals HapticLfdPolicy.forward on the same batch,
    parameters and noise, model by model; and forward's own random draws average to it."""
    from hapticlog.train.core import StackedPolicies, init_policies
    from lerobot_policy_haptic_lfd import ACTION_KEY, FORCE_KEY, LatentNoise

    policy = load_checkpoint(encoder_dir)[0]
    policies = init_policies(policy.config, [0, 1, 2])
    torch.manual_seed(1)
    K, B = 3, 5
    batch = {FORCE_KEY: torch.rand(K, B, 400, 6)}
    if stage == "lfd":
        batch[ACTION_KEY] = torch.rand(K, B, 2000, 3)
    eps, u = torch.randn(K, B, 5), torch.rand(K, B, 5)
    model = StackedPolicies(policies, trainable=("motion_decoder",))
    per_sample, terms = model.loss(batch, eps, u)
    assert per_sample.shape == (K, B)
    for k, p in enumerate(policies):
        p.train()
        one = {key: v[k] for key, v in batch.items()}
        loss, info = p.forward(one, noise=LatentNoise(eps[k], u[k]))
        assert torch.allclose(per_sample[k].mean(), loss, rtol=1e-5), k
        for name, v in info.items():
            assert torch.allclose(terms[name][k].mean(), v, rtol=1e-5), (k, name)
    if stage == "lfd":  # the frozen encoder's posterior, passed instead of the wrench: same loss
        from lerobot_policy_haptic_lfd import POSTERIOR_KEY

        with torch.no_grad():
            posterior = torch.stack(
                [torch.cat(p.encode(f), -1) for p, f in zip(policies, batch[FORCE_KEY], strict=True)]
            )
        encoded, _ = model.loss({ACTION_KEY: batch[ACTION_KEY], POSTERIOR_KEY: posterior}, eps, u)
        assert torch.allclose(encoded, per_sample, rtol=1e-5)
    # without explicit noise, forward draws its own: a different value, same model
    unseeded, _ = policies[0].forward({key: v[0] for key, v in batch.items()})
    assert torch.isfinite(unseeded) and not torch.equal(unseeded, per_sample[0].mean())


def test_batched_training_matches_separate_trainings(encoder_dir, tmp_path):
    sets = [synthetic(n, seed=10 + i) for i, n in enumerate((6, 8, 6))]
    seeds = [0, 1, 2]
    batched = train_lfd_batched(
        [encoder_dir] * 3,
        [s[0] for s in sets],
        [s[1] for s in sets],
        None,
        seeds,
        epochs=150,
        progress=False,
        save=False,
    )
    for k in range(3):
        alone = train_lfd_batched(
            [encoder_dir], [sets[k][0]], [sets[k][1]], None, [seeds[k]], epochs=150, progress=False, save=False
        )[0]
        for name, p in alone.state_dict().items():
            assert torch.allclose(p, batched[k].state_dict()[name], rtol=1e-5, atol=1e-6), (k, name)
    # different seeds -> different models
    assert not torch.allclose(batched[0].motion_decoder.weight, batched[2].motion_decoder.weight)
    # joint baseline batched == alone too
    jb = train_lfd_batched(
        [None, None],
        [sets[0][0], sets[1][0]],
        [sets[0][1], sets[1][1]],
        None,
        [4, 5],
        epochs=50,
        progress=False,
        save=False,
    )
    ja = train_lfd_batched([None], [sets[1][0]], [sets[1][1]], None, [5], epochs=50, progress=False, save=False)
    assert torch.allclose(jb[1].encoder.weight, ja[0].encoder.weight, rtol=1e-5, atol=1e-6)
    # VAE pre-training batched == alone
    f1, f2 = synthetic(40, seed=20)[0], synthetic(40, seed=21)[0]
    pb = pretrain_batched([f1, f2], [tmp_path / "a", tmp_path / "b"], [7, 8], epochs=3, progress=False)
    pa = pretrain(f2, tmp_path / "c", epochs=3, seed=8, progress=False)
    wb, wa = load_file(pb[1] / "model.safetensors"), load_file(pa / "model.safetensors")
    for key in wa:
        assert torch.allclose(wa[key], wb[key], rtol=1e-5, atol=1e-6), key


def test_bad_inputs_raise_hapticlog_errors(encoder_dir, tmp_path):
    f, m = synthetic(4, seed=3)
    with pytest.raises(HapticlogError, match="400"):
        pretrain(f[:, :300], tmp_path / "x", epochs=1, progress=False)
    bad = f.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(HapticlogError, match="NaN"):
        pretrain(bad, tmp_path / "x", epochs=1, progress=False)
    with pytest.raises(HapticlogError, match="NaN"):
        train_lfd(encoder_dir, bad, m, tmp_path / "x", epochs=1, progress=False)
    with pytest.raises(HapticlogError, match="motions"):
        train_lfd(encoder_dir, f, m[:3], tmp_path / "x", epochs=1, progress=False)
    from lerobot.policies.act.configuration_act import ACTConfig

    ACTConfig(device="cpu").save_pretrained(tmp_path / "act")
    with pytest.raises(HapticlogError, match="'act'"):
        train_lfd(tmp_path / "act", f, m, tmp_path / "x", epochs=1, progress=False)
    with pytest.raises(HapticlogError, match="does not exist"):
        train_lfd(tmp_path / "nope", f, m, tmp_path / "x", epochs=1, progress=False)
    import hapticlog

    with pytest.raises(HapticlogError, match="untrained"):
        hapticlog.generate_motion(encoder_dir, f)
    out = train_lfd(encoder_dir, f, m, tmp_path / "ok", epochs=2, progress=False)
    with pytest.raises(HapticlogError, match="shape"):
        hapticlog.generate_motion(out, f[:, :399])


def test_cli_pretrain_and_lfd(tmp_path):
    from typer.testing import CliRunner

    from hapticlog.cli import app
    from hapticlog.dataset.writer import write_dataset
    from hapticlog.episode import PHASES, Episode
    from hapticlog.sponges import GRID, random_sponge

    fe, _ = synthetic(12, seed=30)
    phase = np.repeat([0, 1], 200)
    explore = [Episode(fe[i], np.zeros((400, 3)), np.zeros((400, 3)), phase) for i in range(12)]
    write_dataset(tmp_path / "explore", "exploration", explore, [random_sponge(0, i) for i in range(12)])
    fd, md = synthetic(3, seed=31)
    names = ["k1-f1", "k2-f2", "k4-f3"]
    demo_phase = np.concatenate([phase, np.full(2000, PHASES.index("wipe"))])
    demos = [
        Episode(
            np.concatenate([fd[i], np.zeros((2000, 6))]),
            np.concatenate([np.zeros((400, 3)), md[i]]),
            np.concatenate([np.zeros((400, 3)), md[i]]),
            demo_phase,
        )
        for i in range(3)
    ]
    write_dataset(tmp_path / "demos", "demo", demos, [GRID[n] for n in names])
    runner = CliRunner()
    r = runner.invoke(
        app,
        [
            "train",
            "pretrain",
            "--explore",
            str(tmp_path / "explore"),
            "--out",
            str(tmp_path / "enc"),
            "--epochs",
            "2",
            "--max-episodes",
            "10",
        ],
    )
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "enc" / LOSS_HISTORY_FILE).read_text())["explorations"] == 10
    r = runner.invoke(
        app,
        [
            "train",
            "lfd",
            "--encoder",
            str(tmp_path / "enc"),
            "--demos",
            str(tmp_path / "demos"),
            "--train-sponges",
            "k1-f1,k4-f3",
            "--out",
            str(tmp_path / "lfd"),
            "--epochs",
            "20",
        ],
    )
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "lfd" / LOSS_HISTORY_FILE).read_text())["demonstrations"] == 2
    r = runner.invoke(
        app,
        [
            "train",
            "lfd",
            "--no-pretrain",
            "--demos",
            str(tmp_path / "demos"),
            "--train-sponges",
            "k1-f1,k2-f2",
            "--out",
            str(tmp_path / "base"),
            "--epochs",
            "20",
        ],
    )
    assert r.exit_code == 0, r.output
    with pytest.raises(HapticlogError, match="k3-f1"):
        runner.invoke(
            app,
            [
                "train",
                "lfd",
                "--no-pretrain",
                "--demos",
                str(tmp_path / "demos"),
                "--train-sponges",
                "k1-f1,k3-f1",
                "--out",
                str(tmp_path / "x"),
            ],
            catch_exceptions=False,
        )
    with pytest.raises(HapticlogError, match="exploration dataset"):
        runner.invoke(
            app,
            [
                "train",
                "lfd",
                "--no-pretrain",
                "--demos",
                str(tmp_path / "explore"),
                "--train-sponges",
                "k1-f1",
                "--out",
                str(tmp_path / "x"),
            ],
            catch_exceptions=False,
        )
    with pytest.raises(HapticlogError, match="not a policy checkpoint"):
        runner.invoke(
            app,
            [
                "train",
                "lfd",
                "--encoder",
                str(tmp_path / "explore"),
                "--demos",
                str(tmp_path / "demos"),
                "--train-sponges",
                "k1-f1",
                "--out",
                str(tmp_path / "x"),
            ],
            catch_exceptions=False,
        )

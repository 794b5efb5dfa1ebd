"""The `template` architecture reading of the haptic_lfd policy (docs/policy.md): its shapes, its
fused step-2 loss against autograd (alone and vmapped over stacked models, as the trainer runs it),
and a checkpoint that round-trips through the verified loader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy, LatentNoise, architecture_fields
from lerobot_policy_haptic_lfd.configuration_haptic_lfd import HapticLfdError


def _template(**kw) -> HapticLfdPolicy:
    torch.manual_seed(0)
    return HapticLfdPolicy(HapticLfdConfig(device="cpu", **{**architecture_fields("template"), **kw}))


def test_template_has_a_hidden_relu_layer_on_each_side():
    p = _template(hidden_dim=7)
    shapes = {k: tuple(v.shape) for k, v in p.state_dict().items()}
    assert shapes["encoder.0.weight"] == (7, 2400) and shapes["encoder.2.weight"] == (10, 7)
    assert shapes["haptic_decoder.hidden.weight"] == (7, 5) and shapes["haptic_decoder.out.weight"] == (2400, 7)
    assert shapes["motion_decoder.hidden.weight"] == (7, 5) and shapes["motion_decoder.out.weight"] == (6000, 7)
    p.eval()
    out = p.predict_action_chunk({"observation.force": torch.rand(3, 400, 6)})
    assert out.shape == (3, 2000, 3) and bool(((out > 0) & (out < 1)).all())  # sigmoid output


def test_linear_preset_is_todays_default_and_unknown_names_are_refused():
    assert HapticLfdConfig().architecture == "linear"
    assert {k: getattr(HapticLfdConfig(), k) for k in architecture_fields("linear")} == architecture_fields("linear")
    with pytest.raises(HapticLfdError, match="architecture"):
        architecture_fields("deep")
    with pytest.raises(HapticLfdError, match="architecture"):
        HapticLfdConfig(architecture="deep")


def _reference_loss(p: HapticLfdPolicy, z, target, u):
    """The template's motion loss written with plain autograd ops."""
    dec = p.motion_decoder
    keep = (u >= p.config.motion_decoder_dropout).float() / (1 - p.config.motion_decoder_dropout)
    h = torch.relu(z @ dec.hidden.weight.T + dec.hidden.bias) * keep
    pred = torch.sigmoid(h @ dec.out.weight.T + dec.out.bias)
    return (pred - target).pow(2).mean(-1)


def test_fused_motion_loss_matches_autograd():
    p = _template(hidden_dim=9).train()
    B = 4
    force = torch.rand(B, 400, 6)
    motion = torch.rand(B, 2000, 3) * 0.9
    noise = LatentNoise(torch.randn(B, 5), torch.rand(B, 9))
    for fused in (True, False):
        p.zero_grad()
        if fused:
            loss = p.motion_loss(force, motion, noise)
        else:
            mu, logvar = p.encode(force)
            z = p.latent(mu, logvar, "sample", noise.eps)
            loss = _reference_loss(p, z, motion.reshape(B, -1), noise.dropout_u)
        (loss * torch.arange(1.0, B + 1)).sum().backward()  # unequal weights: the per-sample factor counts
        grads = {k: v.grad.clone() for k, v in p.named_parameters() if v.grad is not None}
        if fused:
            fused_loss, fused_grads = loss.detach(), grads
    torch.testing.assert_close(fused_loss, loss.detach(), rtol=1e-5, atol=1e-7)
    assert set(fused_grads) == set(grads) and {"encoder.0.weight", "motion_decoder.out.weight"} <= set(grads)
    for k in grads:
        torch.testing.assert_close(fused_grads[k], grads[k], rtol=1e-4, atol=1e-7, msg=k)


def test_fused_loss_under_vmap_over_stacked_models_matches_each_model_alone():
    from torch.func import functional_call, stack_module_state, vmap

    models = [_template(hidden_dim=6) for _ in range(3)]
    for i, m in enumerate(models):
        torch.manual_seed(i + 10)
        m.motion_decoder.out.weight.data.normal_(0, 0.1)
        m.train()
    params, _ = stack_module_state(models)
    params = {k: v.detach().requires_grad_() for k, v in params.items()}
    B = 3
    post = torch.randn(3, B, 10)
    motion = torch.rand(3, B, 2000, 3)
    eps, u = torch.randn(3, B, 5), torch.rand(3, B, 6)
    template = models[0]

    def one(prm, pst, mo, e, uu):
        batch = {"observation.haptic_posterior": pst, "action": mo}
        return functional_call(template, prm, (batch,), {"noise": LatentNoise(e, uu), "reduction": "none"})[0]

    stacked = vmap(one)(params, post, motion, eps, u)
    stacked.sum().backward()
    for k, m in enumerate(models):
        m.zero_grad()
        alone = m.motion_loss(None, motion[k], LatentNoise(eps[k], u[k]), post[k])
        alone.sum().backward()
        torch.testing.assert_close(stacked[k].detach(), alone.detach())
        torch.testing.assert_close(params["motion_decoder.out.weight"].grad[k], m.motion_decoder.out.weight.grad)
        torch.testing.assert_close(params["motion_decoder.hidden.bias"].grad[k], m.motion_decoder.hidden.bias.grad)


def test_template_trains_and_its_checkpoint_round_trips(tmp_path):
    from hapticlog.train.api import pretrain, train_lfd
    from hapticlog.train.checkpoints import load_checkpoint

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 400)[None, :, None]
    k = rng.uniform(1, 3, (12, 1, 1))
    forces = k * t * np.ones((1, 1, 6)) + 0.01 * rng.standard_normal((12, 400, 6))
    forces[:, :, 2] += 5 * k[:, :, 0] * t[0, :, 0]
    over = architecture_fields("template") | {"hidden_dim": 8}
    enc = pretrain(forces, tmp_path / "enc", epochs=3, config_overrides=over, progress=False)
    motion = 0.3 + 0.01 * k * np.ones((12, 2000, 3))
    pol = train_lfd(enc, forces[:4], motion[:4], tmp_path / "pol", epochs=30, progress=False)
    policy, _, _ = load_checkpoint(pol)
    assert policy.config.architecture == "template" and policy.config.hidden_dim == 8
    assert policy.config.stage == "lfd"
    from hapticlog.train.inference import generate_motion

    out = generate_motion(pol, forces[4:6])
    assert np.asarray(out).shape == (2, 2000, 3) and np.isfinite(out).all()

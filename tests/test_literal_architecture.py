"""The `literal` reading (docs/preregistration2.md): the template VAE with the paper's motion
decoder, "1 fully connected layer with a dropout rate of 0.1", checked against its equations
y = W (m * z / (1 - p)) + b (m the dropout mask, none at inference), its loss, its dropout width in
the batched trainer, and a device other than the CPU."""

from __future__ import annotations

import pytest
import torch

from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy, LatentNoise, architecture_fields


def _literal(**kw) -> HapticLfdPolicy:
    torch.manual_seed(0)
    return HapticLfdPolicy(HapticLfdConfig(device="cpu", **{**architecture_fields("literal"), **kw}))


def test_the_vae_is_the_template_and_the_motion_decoder_one_layer():
    p = _literal(hidden_dim=7)
    shapes = {k: tuple(v.shape) for k, v in p.state_dict().items()}
    assert shapes["encoder.0.weight"] == (7, 2400) and shapes["encoder.2.weight"] == (10, 7)
    assert shapes["haptic_decoder.hidden.weight"] == (7, 5) and shapes["haptic_decoder.out.weight"] == (2400, 7)
    assert shapes["motion_decoder.weight"] == (6000, 5) and shapes["motion_decoder.bias"] == (6000,)
    assert not any(k.startswith("motion_decoder.hidden") for k in shapes)
    assert p.config.haptic_dropout_width == 7 and p.config.motion_dropout_width == 5


def test_inference_is_the_affine_map_of_the_latent_mean():
    p = _literal().eval()
    force = torch.rand(3, 400, 6)
    mu, _ = p.encode(force)
    want = mu @ p.motion_decoder.weight.T + p.motion_decoder.bias  # identity output, no dropout
    got = p.predict_action_chunk({"observation.force": force})
    torch.testing.assert_close(got.reshape(3, -1), want, rtol=0, atol=0)


def test_training_loss_is_dropout_on_z_then_the_layer_and_mse():
    p = _literal().train()
    B, drop = 4, p.config.motion_decoder_dropout
    posterior = torch.randn(B, 10)
    motion = torch.rand(B, 2000, 3)
    u = torch.rand(B, 5)
    u[0, 0], u[1, 3] = 0.05, 0.099  # these two latent entries are dropped (u < 0.1)
    noise = LatentNoise(torch.randn(B, 5), u)
    mu, logvar = posterior.chunk(2, -1)
    z = mu + torch.exp(0.5 * logvar) * noise.eps  # step 2 samples z (config.lfd_train_latent)
    mask = (u >= drop).float() / (1 - drop)
    assert mask[0, 0] == 0 and mask[1, 3] == 0 and mask[2, 2] == pytest.approx(1 / 0.9)
    pred = (z * mask) @ p.motion_decoder.weight.T + p.motion_decoder.bias
    want = (pred - motion.reshape(B, -1)).pow(2).mean(-1)
    got = p.motion_loss(None, motion, noise, posterior)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_the_template_decoder_loss_in_eval_mode_runs_on_another_device():
    """Its all-ones dropout mask was made on the CPU whatever the latent's device (issue 24): on
    the meta device (shapes only) the loss must build without touching the CPU."""
    fields = {**architecture_fields("template"), "hidden_dim": 8}
    p = HapticLfdPolicy(HapticLfdConfig(device="cpu", **fields)).to("meta").eval()
    meta = torch.device("meta")  # tensors on it, but no default-device context that would hide a CPU tensor
    loss = p.motion_loss(None, torch.empty(2, 2000, 3, device=meta), None, torch.empty(2, 10, device=meta))
    assert loss.device.type == "meta" and loss.shape == (2,)

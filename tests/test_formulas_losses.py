"""The haptic_lfd policy's two losses, each pinned to a closed form computed independently in numpy
(float64) from the policy's own weights and random draws (issue 24, item 2):

* step 1, the VAE: per sample beta * KL + reconstruction error, KL(N(mu, exp(logvar)) || N(0, I))
  = 1/2 sum_j (mu_j^2 + exp(logvar_j) - 1 - logvar_j) summed over the latent dimensions (the
  paper's loss = beta KL + MSE; the code sums the squared error over the 2400 inputs by default,
  config.vae_reconstruction_reduction), z = mu + exp(logvar / 2) eps, inverted dropout
  (u >= p) / (1 - p) on the decoder's input (linear) or hidden layer (template);
* step 2, the motion decoder: the mean over the 6000 outputs of the squared error of the decoded
  latent (the fused linear and sigmoid paths and the plain one), and inference at z = mu.

Tiny shapes (4 exploration frames, 5 motion frames, latent 3, hidden 4) in float64, so every
comparison holds to 1e-10. scripts/mutation_check.py applies one-line bugs to these formulas and
expects this module to fail on each."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lerobot_policy_haptic_lfd import (
    ACTION_KEY,
    FORCE_KEY,
    POSTERIOR_KEY,
    HapticLfdConfig,
    HapticLfdPolicy,
    LatentNoise,
    architecture_fields,
)
from lerobot_policy_haptic_lfd.modeling_haptic_lfd import kl_to_standard_normal

T_EXPLORE, T_MOTION, L, H, B = 4, 5, 3, 4, 6
RTOL = 1e-10


def _policy(preset: str = "linear", **kw) -> HapticLfdPolicy:
    torch.manual_seed(0)
    cfg = HapticLfdConfig(
        device="cpu",
        exploration_frames=T_EXPLORE,
        motion_frames=T_MOTION,
        latent_dim=L,
        n_action_steps=T_MOTION,
        **{**architecture_fields(preset), "hidden_dim": H, **kw},
    )
    return HapticLfdPolicy(cfg).double()


def _w(p: HapticLfdPolicy) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().astype(np.float64) for k, v in p.state_dict().items()}


def _act(name: str, x: np.ndarray) -> np.ndarray:
    return {"relu": lambda v: np.maximum(v, 0.0), "sigmoid": lambda v: 1 / (1 + np.exp(-v)), "identity": lambda v: v}[
        name
    ](x)


def _keep(u: np.ndarray, p: float) -> np.ndarray:
    return (u >= p) / (1.0 - p)


def _np_encode(w, cfg, x):
    """(mu, logvar) of flattened explorations x (B, 24)."""
    if cfg.architecture == "template":
        h = np.maximum(x @ w["encoder.0.weight"].T + w["encoder.0.bias"], 0) @ w["encoder.2.weight"].T
        h = h + w["encoder.2.bias"]
    else:
        h = x @ w["encoder.weight"].T + w["encoder.bias"]
    return h[:, :L], h[:, L:]


def _np_decode(w, name, hidden: bool, z, p, u, act):
    if hidden:
        h = np.maximum(z @ w[f"{name}.hidden.weight"].T + w[f"{name}.hidden.bias"], 0)
        h = h if u is None else h * _keep(u, p)
        return _act(act, h @ w[f"{name}.out.weight"].T + w[f"{name}.out.bias"])
    z = z if u is None else z * _keep(u, p)
    return _act(act, z @ w[f"{name}.weight"].T + w[f"{name}.bias"])


def _np_kl(mu, logvar):
    return 0.5 * np.sum(mu**2 + np.exp(logvar) - 1.0 - logvar, axis=1)


def _np_vae(p: HapticLfdPolicy, force: torch.Tensor, noise: LatentNoise):
    """Per-sample (loss, reconstruction, KL) of step 1, by hand."""
    cfg, w = p.config, _w(p)
    x = force.numpy().reshape(len(force), -1)
    mu, logvar = _np_encode(w, cfg, x)
    z = mu + np.exp(0.5 * logvar) * noise.eps.numpy()
    rec = _np_decode(
        w,
        "haptic_decoder",
        cfg.architecture == "template",
        z,
        cfg.vae_decoder_dropout,
        noise.dropout_u.numpy(),
        cfg.vae_output_activation,
    )
    sq = (rec - x) ** 2
    mse = sq.sum(1) if cfg.vae_reconstruction_reduction == "sum" else sq.mean(1)
    kl = _np_kl(mu, logvar)
    return cfg.kl_beta * kl + mse, mse, kl


def _inputs(p: HapticLfdPolicy, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    force = torch.rand(B, T_EXPLORE, 6, generator=g, dtype=torch.float64) * 0.9
    motion = torch.rand(B, T_MOTION, 3, generator=g, dtype=torch.float64) * 0.9
    eps = torch.randn(B, L, generator=g, dtype=torch.float64)
    hw = p.config.haptic_dropout_width
    u = torch.rand(B, max(hw, p.config.motion_dropout_width), generator=g, dtype=torch.float64)
    u[0, 0], u[1, 1] = 0.05, 0.0999  # dropped (u < p = 0.1) ...
    u[2, 0] = 0.1  # ... and kept (u >= p)
    return force, motion, eps, u


# -- the KL term ----------------------------------------------------------------------------------


def test_kl_worked_by_hand():
    """mu = (1, 0), sigma^2 = (1, 2): 1/2 (1 + 1 - 1 - 0) + 1/2 (0 + 2 - 1 - ln 2), summed over the
    two latent dimensions; a standard normal posterior has none."""
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    logvar = torch.tensor([[0.0, math.log(2.0)], [0.0, 0.0]], dtype=torch.float64)
    kl = kl_to_standard_normal(mu, logvar)
    assert kl.shape == (2,)
    assert kl[0].item() == pytest.approx(0.5 + 0.5 * (1 - math.log(2.0)), rel=1e-14)
    assert kl[1].item() == 0.0


def test_kl_against_torch_distributions():
    """The closed form against torch.distributions' KL of two Normals, summed over dimensions."""
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(7, 5, generator=g, dtype=torch.float64)
    logvar = torch.randn(7, 5, generator=g, dtype=torch.float64)
    q = torch.distributions.Normal(mu, torch.exp(0.5 * logvar))
    prior = torch.distributions.Normal(torch.zeros_like(mu), torch.ones_like(mu))
    want = torch.distributions.kl_divergence(q, prior).sum(-1)
    torch.testing.assert_close(kl_to_standard_normal(mu, logvar), want, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        kl_to_standard_normal(mu, logvar).numpy(), _np_kl(mu.numpy(), logvar.numpy()), rtol=1e-12
    )


# -- step 1: the VAE loss -------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["linear", "template"])
@pytest.mark.parametrize("reduction", ["sum", "mean"])
@pytest.mark.parametrize("beta", [0.06, 0.5])
def test_vae_loss_is_beta_kl_plus_reconstruction_error(preset, reduction, beta):
    p = _policy(preset, vae_reconstruction_reduction=reduction, kl_beta=beta).train()
    force, _, eps, u = _inputs(p)
    noise = LatentNoise(eps, u[:, : p.config.haptic_dropout_width])
    loss, mse, kl = p.vae_loss(force, noise)
    want_loss, want_mse, want_kl = _np_vae(p, force, noise)
    np.testing.assert_allclose(kl.detach().numpy(), want_kl, rtol=RTOL)
    np.testing.assert_allclose(mse.detach().numpy(), want_mse, rtol=RTOL)
    np.testing.assert_allclose(loss.detach().numpy(), want_loss, rtol=RTOL)
    # what the trainer and LeRobot call: forward, the batch mean and its terms
    mean_loss, terms = p.forward({FORCE_KEY: force}, noise=noise)
    assert mean_loss.item() == pytest.approx(want_loss.mean(), rel=RTOL)
    assert terms["kl"].item() == pytest.approx(want_kl.mean(), rel=RTOL)
    assert terms["reconstruction"].item() == pytest.approx(want_mse.mean(), rel=RTOL)
    per_sample, _ = p.forward({FORCE_KEY: force}, noise=noise, reduction="none")
    np.testing.assert_allclose(per_sample.detach().numpy(), want_loss, rtol=RTOL)


def test_the_default_vae_loss_on_a_sample_worked_through():
    """The paper's defaults (linear, beta = 0.06, squared error summed over the inputs), with the
    two terms compared against each other: their ratio is what the beta and the reduction set."""
    p = _policy("linear").train()
    force, _, eps, u = _inputs(p)
    noise = LatentNoise(eps, u[:, :L])
    loss, mse, kl = (t.detach().numpy() for t in p.vae_loss(force, noise))
    np.testing.assert_allclose(loss - mse, 0.06 * kl, rtol=1e-9)
    _, want_mse, want_kl = _np_vae(p, force, noise)
    np.testing.assert_allclose(mse, want_mse, rtol=RTOL)
    np.testing.assert_allclose(kl, want_kl, rtol=RTOL)


def test_dropout_on_the_decoder_is_inverted_and_only_in_training():
    """Sample 0's first latent entry is dropped (u < 0.1), the rest scaled by 1 / 0.9; in eval mode
    there is no dropout at all (the same draws give the undropped reconstruction)."""
    p = _policy("linear").train()
    force, _, eps, u = _inputs(p)
    noise = LatentNoise(eps, u[:, :L])
    w = _w(p)
    mu, logvar = _np_encode(w, p.config, force.numpy().reshape(B, -1))
    z = mu + np.exp(0.5 * logvar) * eps.numpy()
    zz = z * (u[:, :L].numpy() >= 0.1) / 0.9
    assert zz[0, 0] == 0.0 and zz[1, 1] == 0.0 and zz[2, 0] == pytest.approx(z[2, 0] / 0.9)
    rec = p.decode_haptic(torch.from_numpy(z), noise).detach().numpy().reshape(B, -1)
    np.testing.assert_allclose(
        rec, np.maximum(zz @ w["haptic_decoder.weight"].T + w["haptic_decoder.bias"], 0), rtol=RTOL
    )
    p.eval()
    rec = p.decode_haptic(torch.from_numpy(z), noise).detach().numpy().reshape(B, -1)
    np.testing.assert_allclose(
        rec, np.maximum(z @ w["haptic_decoder.weight"].T + w["haptic_decoder.bias"], 0), rtol=RTOL
    )


# -- step 2: the motion decoder's loss, and inference ---------------------------------------------


def _np_motion_loss(p: HapticLfdPolicy, force, motion, eps, u):
    cfg, w = p.config, _w(p)
    mu, logvar = _np_encode(w, cfg, force.numpy().reshape(B, -1))
    z = mu if cfg.lfd_train_latent == "mean" else mu + np.exp(0.5 * logvar) * eps.numpy()
    pred = _np_decode(
        w,
        "motion_decoder",
        cfg.motion_hidden_layer,
        z,
        cfg.motion_decoder_dropout,
        u.numpy(),
        cfg.motion_output_activation,
    )
    return ((pred - motion.numpy().reshape(B, -1)) ** 2).mean(1)


@pytest.mark.parametrize(
    ("preset", "kw"),
    [
        ("linear", {}),  # the fused linear path (_LinearMSE)
        ("template", {}),  # the fused sigmoid path (_SigmoidMLPMSE)
        ("literal", {}),  # template encoder, fused linear decoder
        ("linear", {"motion_output_activation": "relu"}),  # the plain path
        ("template", {"motion_output_activation": "identity"}),  # the plain path, hidden layer
        ("linear", {"lfd_train_latent": "mean"}),  # z = mu in step 2
    ],
)
def test_motion_loss_is_the_mean_squared_error_over_the_motion(preset, kw):
    p = _policy(preset, **kw).train()
    force, motion, eps, u = _inputs(p)
    u = u[:, : p.config.motion_dropout_width]
    want = _np_motion_loss(p, force, motion, eps, u)
    got = p.motion_loss(force, motion, LatentNoise(eps, u))
    np.testing.assert_allclose(got.detach().numpy(), want, rtol=RTOL)
    loss, terms = p.forward({FORCE_KEY: force, ACTION_KEY: motion}, noise=LatentNoise(eps, u))
    assert loss.item() == pytest.approx(want.mean(), rel=RTOL) and terms["motion_mse"].item() == loss.item()
    # the frozen encoder's posterior passed instead of the wrench: the same loss
    with torch.no_grad():
        posterior = torch.cat(p.encode(force), -1)
    via = p.forward({POSTERIOR_KEY: posterior, ACTION_KEY: motion}, noise=LatentNoise(eps, u), reduction="none")[0]
    np.testing.assert_allclose(via.detach().numpy(), want, rtol=RTOL)


@pytest.mark.parametrize("preset", ["linear", "template", "literal"])
def test_inference_decodes_the_posterior_mean_without_dropout(preset):
    p = _policy(preset).train()  # dropout must not apply even in train mode
    force, *_ = _inputs(p)
    cfg, w = p.config, _w(p)
    mu, _ = _np_encode(w, cfg, force.numpy().reshape(B, -1))
    want = _np_decode(w, "motion_decoder", cfg.motion_hidden_layer, mu, 0.0, None, cfg.motion_output_activation)
    got = p.predict_action_chunk({FORCE_KEY: force})
    assert got.shape == (B, T_MOTION, 3)
    np.testing.assert_allclose(got.numpy().reshape(B, -1), want, rtol=RTOL)

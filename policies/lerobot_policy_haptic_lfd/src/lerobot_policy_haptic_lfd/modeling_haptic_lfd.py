"""The `haptic_lfd` policy: haptic VAE encoder (step 1) + motion decoder (step 2), Aoyama et al.

    exploration wrench (B, 400, 6), scaled to [0, 0.9]
      -> flatten (B, 2400) -> encoder -> (mu, logvar)
      -> z = mu (inference) or mu + exp(logvar/2) * eps (training)
      -> haptic decoder (step 1 reconstruction, 2400) / motion decoder (step 2 wiping motion, 6000)
      -> (B, 2000, 3) scaled motion; the post-processor maps it back to metres.

Two architectures (config.architecture, docs/policy.md):
    "linear":   encoder Linear(2400, 2L); decoders Dropout(z) -> Linear(L, out) -> activation
    "template": encoder Linear(2400, H) -> ReLU -> Linear(H, 2L);
                decoders Linear(L, H) -> ReLU -> Dropout -> Linear(H, out) -> activation
config.motion_decoder ("linear" or "hidden") gives the motion decoder the other shape: the
"literal" preset is the template VAE with the paper's one-layer motion decoder
(docs/preregistration2.md).

This module is the only definition of the network and of its two losses. `forward` is what
LeRobot's training loop calls and what hapticlog.train vmaps over K stacked models
(torch.func), so both train exactly this code. Its random draws (the latent sample and the
dropout mask) can be passed in as a `LatentNoise`, which gives a batched trainer one
reproducible stream per model; without it they come from torch's global generator.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from .checkpoint_haptic_lfd import check_checkpoint_type, check_weights, read_config
from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, POSTERIOR_KEY, HapticLfdConfig, HapticLfdError
from .hub_haptic_lfd import model_card
from .lerobot_train_haptic_lfd import prepare_for_lerobot_train
from .processor_haptic_lfd import PostPipeline, PrePipeline, load_processors

if TYPE_CHECKING:
    from huggingface_hub import ModelCard
    from lerobot.configs import PreTrainedConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

__all__ = [
    "HapticLfdPolicy",
    "LatentNoise",
    "activation",
    "check_checkpoint_type",
    "kl_to_standard_normal",
    "load_checkpoint",
]


def activation(name: str, x: Tensor) -> Tensor:
    if name == "relu":
        return F.relu(x)
    if name == "sigmoid":
        return torch.sigmoid(x)
    return x


def kl_to_standard_normal(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(q(z|x) || N(0, I)) summed over latent dims, shape (..., B)."""
    return -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp(), dim=-1)


class LatentNoise(NamedTuple):
    """The random draws of one loss evaluation, each (batch, latent): eps ~ N(0, 1) for the
    reparameterised sample z = mu + exp(logvar / 2) * eps, u ~ U[0, 1) for the inverted-dropout
    mask on z (an entry is kept where u >= p)."""

    eps: Tensor
    dropout_u: Tensor


class _LinearMSE(torch.autograd.Function):
    """Per-sample mean squared error of a linear layer, mean_d (z W^T + b - y)_d^2, shape (..., B),
    with a fused backward and its own vmap rule. Autograd's graph of the same expression, and the
    rule torch.func generates for it, make two to three times as many passes over the (B, 6000)
    output, and those passes are step-2 training's whole cost (scripts/bench_train.py measures
    both); tests/test_training.py checks this gradient against autograd's. Written for any number
    of leading (model) dimensions, so the vmap rule only moves the vmapped axis to the front."""

    @staticmethod
    def forward(z: Tensor, weight: Tensor, bias: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        if z.ndim == 2:
            diff = torch.addmm(bias, z, weight.T).sub_(target)
        else:  # stacked models (the vmap rule below): one fused batched multiply-add
            diff = torch.baddbmm(bias.unsqueeze(-2), z, weight.mT).sub_(target)
        return torch.linalg.vector_norm(diff, dim=-1).square_().div_(diff.shape[-1]), diff

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Tensor, ...], output: tuple[Tensor, Tensor]) -> None:
        z, weight, _, _ = inputs
        ctx.mark_non_differentiable(output[1])
        ctx.set_materialize_grads(False)  # no (B, 6000) zero gradient for the unused `diff` output
        ctx.save_for_backward(z, weight, output[1])

    @staticmethod
    def backward(ctx: Any, grad_loss: Tensor, _grad_diff: Tensor | None) -> tuple[Tensor | None, Tensor, Tensor, None]:
        z, weight, diff = ctx.saved_tensors
        # dloss/dpred, (..., B, D), computed in the saved difference's memory: one backward per
        # forward, as in training; a second (retain_graph) backward is refused by autograd's
        # saved-tensor version check.
        g = diff.mul_((grad_loss * (2.0 / diff.shape[-1])).unsqueeze(-1))
        dz = torch.matmul(g, weight) if ctx.needs_input_grad[0] else None
        return dz, torch.matmul(g.mT, z), g.sum(-2), None

    @staticmethod
    def vmap(
        info: Any, in_dims: tuple[int | None, ...], z: Tensor, weight: Tensor, bias: Tensor, target: Tensor
    ) -> tuple[tuple[Tensor, Tensor], tuple[int, int]]:
        def front(t: Tensor, dim: int | None) -> Tensor:
            return t.expand(info.batch_size, *t.shape) if dim is None else t.movedim(dim, 0)

        args = [front(t, d) for t, d in zip((z, weight, bias, target), in_dims, strict=True)]
        return _LinearMSE.apply(*args), (0, 0)  # type: ignore[no-untyped-call]  # torch's Function.apply is unannotated


class _SigmoidMLPMSE(torch.autograd.Function):
    """Per-sample mean squared error of the template's motion decoder,
    mean_d (sigmoid(relu(z W1^T + b1) * keep W2^T + b2) - y)_d^2, shape (..., B), with a fused backward
    and its own vmap rule (as _LinearMSE): autograd's graph makes about twice as many passes over
    the (B, 6000) output, which dominate step 2 (scripts/bench_train.py). `keep` is the hidden
    layer's inverted-dropout multiplier (0 or 1/(1-p); ones without dropout).
    tests/test_template_architecture.py checks these gradients against autograd's."""

    @staticmethod
    def forward(
        z: Tensor, w1: Tensor, b1: Tensor, w2: Tensor, b2: Tensor, target: Tensor, keep: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        if z.ndim == 2:
            a = torch.addmm(b1, z, w1.T)
            h = a.clamp_min(0.0).mul_(keep)
            p = torch.addmm(b2, h, w2.T).sigmoid_()
        else:  # stacked models (the vmap rule below)
            a = torch.baddbmm(b1.unsqueeze(-2), z, w1.mT)
            h = a.clamp_min(0.0).mul_(keep)
            p = torch.baddbmm(b2.unsqueeze(-2), h, w2.mT).sigmoid_()
        diff = p - target
        loss = torch.linalg.vector_norm(diff, dim=-1).square_().div_(diff.shape[-1])
        # d loss / d pre-activation, up to the per-sample factor 2 / D * grad: kept instead of p
        g = diff.mul_(p).mul_(p.neg_().add_(1.0))
        dmask = keep * (a > 0)
        return loss, g, h, dmask

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Tensor, ...], output: tuple[Tensor, Tensor, Tensor, Tensor]) -> None:
        z, w1, _, w2, _, _, _ = inputs
        _, g, h, dmask = output
        ctx.mark_non_differentiable(g, h, dmask)
        ctx.set_materialize_grads(False)
        ctx.save_for_backward(z, w1, w2, g, h, dmask)

    @staticmethod
    def backward(
        ctx: Any, grad_loss: Tensor, *_unused: Tensor | None
    ) -> tuple[Tensor | None, Tensor, Tensor, Tensor, Tensor, None, None]:
        z, w1, w2, g, h, dmask = ctx.saved_tensors
        g = g.mul((grad_loss * (2.0 / g.shape[-1])).unsqueeze(-1))
        dh = torch.matmul(g, w2).mul_(dmask)
        dz = torch.matmul(dh, w1) if ctx.needs_input_grad[0] else None
        return dz, torch.matmul(dh.mT, z), dh.sum(-2), torch.matmul(g.mT, h), g.sum(-2), None, None

    @staticmethod
    def vmap(
        info: Any, in_dims: tuple[int | None, ...], *args: Tensor
    ) -> tuple[tuple[Tensor, Tensor, Tensor, Tensor], tuple[int, int, int, int]]:
        def front(t: Tensor, dim: int | None) -> Tensor:
            return t.expand(info.batch_size, *t.shape) if dim is None else t.movedim(dim, 0)

        return _SigmoidMLPMSE.apply(*(front(t, d) for t, d in zip(args, in_dims, strict=True))), (0, 0, 0, 0)  # type: ignore[no-untyped-call]  # as above


class _HiddenLayerDecoder(nn.Module):
    """The template's decoder: Linear(latent, hidden) -> ReLU -> (dropout) -> Linear(hidden, out)."""

    def __init__(self, latent: int, hidden: int, out: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(latent, hidden)
        self.out = nn.Linear(hidden, out)


class HapticLfdPolicy(PreTrainedPolicy):  # type: ignore[misc]  # LeRobot ships no type information
    config_class = HapticLfdConfig
    name = "haptic_lfd"

    def __init__(self, config: HapticLfdConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        self.config: HapticLfdConfig = config
        latent, hidden = config.latent_dim, config.hidden_dim
        self.encoder: nn.Module
        self.haptic_decoder: nn.Module
        self.motion_decoder: nn.Module
        if config.architecture == "template":
            self.encoder = nn.Sequential(
                nn.Linear(config.exploration_dim, hidden), nn.ReLU(), nn.Linear(hidden, 2 * latent)
            )
            self.haptic_decoder = _HiddenLayerDecoder(latent, hidden, config.exploration_dim)
        else:
            self.encoder = nn.Linear(config.exploration_dim, 2 * latent)
            self.haptic_decoder = nn.Linear(latent, config.exploration_dim)
        if config.motion_hidden_layer:
            self.motion_decoder = _HiddenLayerDecoder(latent, hidden, config.motion_dim)
        else:
            self.motion_decoder = nn.Linear(latent, config.motion_dim)
        self.reset()
        if kwargs.get("dataset_meta") is not None:  # LeRobot's make_policy building a policy to train
            prepare_for_lerobot_train(self, kwargs["dataset_meta"])

    # ---- LeRobot API -------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls,
        pretrained_name_or_path: str | Path,
        *,
        config: PreTrainedConfig | None = None,
        strict: bool = True,
        **kwargs: Any,
    ) -> HapticLfdPolicy:
        """As PreTrainedPolicy.from_pretrained for a local checkpoint folder, after checking it
        (checkpoint_haptic_lfd): config.json fully valid, model.safetensors holding exactly the
        parameters that config implies, all finite. Weights are loaded strictly."""
        if config is None:
            config = read_config(pretrained_name_or_path)
        elif not isinstance(config, HapticLfdConfig):
            raise HapticLfdError(f"config is a {type(config).__name__}, not a HapticLfdConfig")
        check_checkpoint_type(pretrained_name_or_path)  # a local folder, never a Hub download
        with torch.device("meta"):  # parameter shapes without allocating them
            want = {k: (tuple(v.shape), "F32") for k, v in cls(config).state_dict().items()}
        check_weights(pretrained_name_or_path, want)
        policy = super().from_pretrained(pretrained_name_or_path, config=config, strict=strict, **kwargs)
        return cast(HapticLfdPolicy, policy)  # LeRobot's base is untyped: its from_pretrained returns cls(...)

    def generate_model_card(
        self,
        dataset_repo_id: str,
        model_type: str,
        license: str | None,
        tags: list[str] | None,
        cfg: TrainPipelineConfig | None = None,
        dataset_meta: LeRobotDatasetMetadata | None = None,
    ) -> ModelCard:
        """LeRobot's card with the paper and training section (hub_haptic_lfd), validated as LeRobot's is."""
        card = model_card(self, cfg, dataset_meta)
        card.validate()
        return card

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]  # not a frozen pre-trained encoder

    def reset(self) -> None:
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def forward(
        self, batch: dict[str, Tensor], noise: LatentNoise | None = None, reduction: str = "mean"
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Training loss on a pre-processed batch: with `action` the step-2 motion MSE, without it
        the step-1 VAE loss (beta * KL + reconstruction MSE). For step 2 the exploration may come
        already encoded, as `observation.haptic_posterior` (see motion_loss). reduction="none" gives the loss per
        sample (B,), as LeRobot's sample weighting expects. The second value holds the loss terms
        as detached tensors (floats cannot leave a torch.func transform)."""
        if reduction not in ("mean", "none"):
            raise HapticLfdError(f"reduction={reduction!r}: use 'mean' or 'none'")
        if ACTION_KEY in batch:
            loss = self.motion_loss(batch.get(FORCE_KEY), batch[ACTION_KEY], noise, batch.get(POSTERIOR_KEY))
            terms = {"motion_mse": loss}
        else:
            loss, mse, kl = self.vae_loss(batch[FORCE_KEY], noise)
            terms = {"reconstruction": mse, "kl": kl}
        if reduction == "mean":
            loss, terms = loss.mean(), {k: v.mean() for k, v in terms.items()}
        return loss, {k: v.detach() for k, v in terms.items()}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Tensor | None) -> Tensor:
        """Scaled motion (B, motion_frames, 3) for a pre-processed exploration batch. Never applies
        dropout, whatever the module's train/eval mode."""
        if not torch.isfinite(batch[FORCE_KEY]).all():
            raise HapticLfdError("exploration wrench contains NaN or inf values")
        mu, logvar = self.encode(batch[FORCE_KEY])
        z = self.latent(mu, logvar, self.config.inference_latent)
        return self.decode_motion(z, dropout=False)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Tensor | None) -> Tensor:
        """One step (B, 3) of the motion generated from the exploration given at the first call
        after reset(); the motion is played open loop, so later observations are ignored."""
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    # ---- model pieces ------------------------------------------------------------------------
    def _flat_exploration(self, force: Tensor) -> Tensor:
        # A shape check only: it is static, so it also holds inside torch.func.vmap. Values are
        # checked where data enter (the pre-processor, predict_action_chunk).
        want = (self.config.exploration_frames, self.config.force_channels)
        if force.ndim != 3 or tuple(force.shape[1:]) != want:
            raise HapticLfdError(
                f"exploration wrench must have shape (batch, {want[0]}, {want[1]}), got {tuple(force.shape)}"
            )
        return force.reshape(force.shape[0], -1)

    def encode(self, force: Tensor) -> tuple[Tensor, Tensor]:
        h = self.encoder(self._flat_exploration(force))
        mu, logvar = h.chunk(2, dim=-1)
        return mu, logvar

    def latent(self, mu: Tensor, logvar: Tensor, mode: str = "sample", eps: Tensor | None = None) -> Tensor:
        if mode == "mean":
            return mu
        return mu + torch.exp(0.5 * logvar) * (torch.randn_like(mu) if eps is None else eps)

    def _keep(self, like: Tensor, p: float, u: Tensor | None) -> Tensor | None:
        """Inverted-dropout multiplier (0 or 1/(1-p)) shaped like `like`, from uniforms u if given;
        None when no dropout applies (eval mode, p = 0)."""
        if not self.training or p <= 0:
            return None
        u = torch.rand_like(like) if u is None else u
        return (u >= p).to(like.dtype) / (1.0 - p)

    def _dropout(self, x: Tensor, p: float, u: Tensor | None) -> Tensor:
        keep = self._keep(x, p, u)
        return x if keep is None else x * keep

    def _decode(self, decoder: nn.Module, z: Tensor, p: float, u: Tensor | None, act: str) -> Tensor:
        """One decoder on z (B, latent), dropout p from uniforms u (on the latent for "linear", on
        the hidden layer for "template"), output activation `act`; (B, out)."""
        if isinstance(decoder, _HiddenLayerDecoder):
            h = self._dropout(F.relu(decoder.hidden(z)), p, u)
            return activation(act, decoder.out(h))
        return activation(act, decoder(self._dropout(z, p, u)))

    def decode_haptic(self, z: Tensor, noise: LatentNoise | None = None) -> Tensor:
        u = noise.dropout_u if noise else None
        out = self._decode(
            self.haptic_decoder, z, self.config.vae_decoder_dropout, u, self.config.vae_output_activation
        )
        return out.reshape(z.shape[0], self.config.exploration_frames, self.config.force_channels)

    def decode_motion(self, z: Tensor, dropout: bool = True, noise: LatentNoise | None = None) -> Tensor:
        p = self.config.motion_decoder_dropout if dropout else 0.0
        u = noise.dropout_u if noise else None
        out = self._decode(self.motion_decoder, z, p, u, self.config.motion_output_activation)
        return out.reshape(z.shape[0], self.config.motion_frames, self.config.motion_channels)

    def vae_loss(self, force: Tensor, noise: LatentNoise | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Per-sample (loss, reconstruction MSE, KL), each (B,)."""
        mu, logvar = self.encode(force)
        rec = self.decode_haptic(self.latent(mu, logvar, "sample", noise.eps if noise else None), noise)
        err = (rec - force).pow(2).reshape(force.shape[0], -1)
        mse = err.sum(-1) if self.config.vae_reconstruction_reduction == "sum" else err.mean(-1)
        kl = kl_to_standard_normal(mu, logvar)
        return self.config.kl_beta * kl + mse, mse, kl

    def motion_loss(
        self, force: Tensor | None, motion: Tensor, noise: LatentNoise | None = None, posterior: Tensor | None = None
    ) -> Tensor:
        """Per-sample motion MSE (B,) of the decoded latent of each exploration. `posterior` is the
        encoder's (mu, logvar) of each exploration, concatenated (B, 2 * latent), when it is already
        known: a frozen encoder's output does not change during step 2, so the trainer computes it
        once (with `encode`) instead of every epoch."""
        if posterior is not None:
            mu, logvar = posterior.chunk(2, dim=-1)
        elif force is not None:
            mu, logvar = self.encode(force)
        else:
            raise HapticLfdError("motion_loss needs the explorations' force or their posterior")
        z = self.latent(mu, logvar, self.config.lfd_train_latent, noise.eps if noise else None)
        target = motion.reshape(motion.shape[0], -1)
        u = noise.dropout_u if noise else None
        dec = self.motion_decoder
        if isinstance(dec, _HiddenLayerDecoder) and self.config.motion_output_activation == "sigmoid":
            keep = self._keep(z.new_empty(z.shape[0], self.config.hidden_dim), self.config.motion_decoder_dropout, u)
            keep = (
                torch.ones(z.shape[0], self.config.hidden_dim, dtype=z.dtype, device=z.device) if keep is None else keep
            )
            h, o = dec.hidden, dec.out
            loss = _SigmoidMLPMSE.apply(z, h.weight, h.bias, o.weight, o.bias, target, keep)  # type: ignore[no-untyped-call]  # unannotated in torch
            return cast(Tensor, loss[0])
        if isinstance(dec, nn.Linear) and self.config.motion_output_activation == "identity":
            z = self._dropout(z, self.config.motion_decoder_dropout, u)
            return cast(Tensor, _LinearMSE.apply(z, dec.weight, dec.bias, target)[0])  # type: ignore[no-untyped-call]  # unannotated in torch
        pred = self.decode_motion(z, noise=noise).reshape(target.shape)
        return (pred - target).pow(2).mean(-1)


def load_checkpoint(path: str | Path) -> tuple[HapticLfdPolicy, PrePipeline, PostPipeline]:
    """(policy, preprocessor, postprocessor) of a verified haptic_lfd checkpoint folder
    (checkpoint_haptic_lfd: nothing in it is executed)."""
    config = read_config(path)
    policy = HapticLfdPolicy.from_pretrained(path, config=config)
    return (policy, *load_processors(path, config))

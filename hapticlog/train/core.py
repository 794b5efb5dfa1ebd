"""The batched training core: K models in one loop.

The core trains K independent models in one loop through the policy's own loss: the K models'
parameters are stacked (torch.func.stack_module_state) and HapticLfdPolicy.forward is vmapped
over them (torch.func.functional_call + vmap); the per-model losses are summed, so each model's
gradient is exactly its own, and Adam, being element-wise, updates them independently.
Every random draw (initial weights, latent noise, dropout masks, minibatch order) comes from
per-model generators seeded from the model's seed only, so a model trained in a batch of K
gets the same initial weights and noise as the same model trained alone; measured agreement of
the results is tested in tests/test_training.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    import torch
    from threadpoolctl import threadpool_limits
    from torch import Tensor
    from tqdm.auto import tqdm

    from lerobot_policy_haptic_lfd import HapticLfdConfig, HapticLfdPolicy
from hapticlog.train.checkpoints import load_plugin

_NOISE_CHUNK = 256  # steps of noise drawn at once per model (part of the reproducibility contract)


# ------------------------------------------------------------------------------------------------
# Batched core
# ------------------------------------------------------------------------------------------------
def _generator(seed: int, purpose: int) -> torch.Generator:
    import torch

    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, purpose]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


class _Noise:
    """Per-model stream of standard-normal or uniform draws of a fixed per-step shape, generated
    _NOISE_CHUNK steps at a time; stream k depends only on (seed_k, purpose, rows_k). With `rows`,
    model k draws only rows_k leading rows (its real demonstrations) and the rest is zero padding,
    so padding a model inside a batch does not change its noise."""

    def __init__(
        self, seeds: Sequence[int], purpose: int, shape: tuple[int, ...], kind: str, rows: Sequence[int] | None = None
    ) -> None:
        self.gens = [_generator(s, purpose) for s in seeds]
        self.shape, self.kind = shape, kind
        self.rows = list(rows) if rows is not None else [shape[0]] * len(seeds)
        self.buf: Tensor | None = None
        self.pos = _NOISE_CHUNK

    def next(self) -> Tensor:
        import torch

        if self.pos == _NOISE_CHUNK or self.buf is None:  # None only before the first chunk
            draw = torch.randn if self.kind == "normal" else torch.rand
            self.buf = torch.zeros(_NOISE_CHUNK, len(self.gens), *self.shape)
            for k, (g, r) in enumerate(zip(self.gens, self.rows, strict=True)):
                self.buf[:, k, :r] = draw((_NOISE_CHUNK, r, *self.shape[1:]), generator=g)
            self.pos = 0
        out = self.buf[self.pos]
        self.pos += 1
        return out  # (K, *shape)


def init_policies(config: HapticLfdConfig, seeds: Sequence[int]) -> list[HapticLfdPolicy]:
    import torch

    plugin = load_plugin()
    out = []
    for s in seeds:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(s))
            out.append(plugin.HapticLfdPolicy(config).to("cpu"))
    return out


class StackedPolicies:
    """K policies as one functional model: their parameters stacked on a leading model axis
    (torch.func.stack_module_state) and HapticLfdPolicy.forward vmapped over that axis, so the
    batched trainer computes exactly the policy's own loss. Summing the K losses before
    backward gives each model exactly its own gradient; Adam, being element-wise, then updates
    the models independently."""

    def __init__(self, policies: Sequence[HapticLfdPolicy], trainable: tuple[str, ...]) -> None:
        import copy

        from torch.func import functional_call, stack_module_state, vmap

        stacked, _ = stack_module_state(policies)  # the policy has no buffers
        self.params = {name: t.detach().requires_grad_(name.split(".")[0] in trainable) for name, t in stacked.items()}
        template = copy.deepcopy(policies[0]).to("meta").train()  # structure only, no storage
        noise_type = load_plugin().LatentNoise

        def one_model(
            params: dict[str, Tensor], batch: dict[str, Tensor], eps: Tensor, u: Tensor
        ) -> tuple[Tensor, dict[str, Tensor]]:
            out: tuple[Tensor, dict[str, Tensor]] = functional_call(
                template, params, (batch,), {"noise": noise_type(eps, u), "reduction": "none"}
            )
            return out

        self._loss: Callable[..., tuple[Tensor, dict[str, Tensor]]] = vmap(one_model)

    def trainable(self) -> list[Tensor]:
        return [t for t in self.params.values() if t.requires_grad]

    def loss(self, batch: dict[str, Tensor], eps: Tensor, u: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Per-model, per-sample loss (K, B) and loss terms of policy.forward(reduction="none")."""
        return self._loss(self.params, batch, eps, u)

    def write_back(self, policies: Sequence[HapticLfdPolicy]) -> None:
        import torch

        with torch.no_grad():
            for k, p in enumerate(policies):
                p.load_state_dict({name: t[k] for name, t in self.params.items()})


def _progress(total: int, desc: str, enabled: bool) -> tqdm:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, disable=not enabled, mininterval=0.5, leave=False)


@dataclass
class _Result:
    policies: list[HapticLfdPolicy]
    history: npt.NDArray[np.float32]  # (epochs, K) mean loss per epoch
    parts: dict[str, npt.NDArray[np.float32]]
    seconds: float


def _force_batch(config: HapticLfdConfig, x: Tensor) -> Tensor:
    """(K, B, 2400) scaled explorations as the policy's (K, B, 400, 6) observation.force."""
    return x.reshape(*x.shape[:2], config.exploration_frames, config.force_channels)


class DivergedError(HapticlogError):
    """A model's training loss became NaN or inf; `model_index` is its place in the batch."""

    def __init__(self, message: str, model_index: int) -> None:
        super().__init__(message)
        self.model_index = model_index


def _check_finite_loss(per_model: Tensor, seeds: Sequence[int], what: str, epoch: int, step: int) -> None:
    """Stop at the first NaN/inf loss: a diverged model must never be saved as a checkpoint."""
    import torch

    bad = (~torch.isfinite(per_model)).nonzero()
    if len(bad):
        k = int(bad[0, 0])
        raise DivergedError(
            f"{what} loss of the model with seed {seeds[k]} became {float(per_model[k])} at epoch {epoch + 1}, "
            f"step {step + 1}: the inputs or the learning rate make it diverge; nothing was saved",
            k,
        )


def pretrain_core(
    config: HapticLfdConfig, x: Tensor, seeds: Sequence[int], epochs: int, batch_size: int, lr: float, progress: bool
) -> _Result:
    """x: (K, M, 2400) scaled explorations (same M for every model)."""
    import torch

    plugin = load_plugin()
    K, M, _ = x.shape
    L = config.latent_dim
    policies = init_policies(config, seeds)
    model = StackedPolicies(policies, trainable=("encoder", "haptic_decoder"))
    opt = torch.optim.Adam(model.trainable(), lr=lr)
    bs = min(batch_size, M)
    n_batches = math.ceil(M / bs)
    perm_gens = [_generator(s, 3) for s in seeds]
    eps_noise = _Noise(seeds, 1, (bs, L), "normal")
    drop_noise = _Noise(seeds, 2, (bs, config.haptic_dropout_width), "uniform")
    hist = torch.zeros(epochs, K)
    rec_hist, kl_hist = torch.zeros(epochs, K), torch.zeros(epochs, K)
    rows = torch.arange(K)[:, None]
    t0 = time.perf_counter()
    with _progress(epochs, "pre-train VAE", progress) as bar:
        for e in range(epochs):
            perms = torch.stack([torch.randperm(M, generator=g) for g in perm_gens])
            ep_loss = torch.zeros(K)
            ep_rec, ep_kl = torch.zeros(K), torch.zeros(K)
            for i in range(n_batches):
                idx = perms[:, i * bs : (i + 1) * bs]
                xb = x[rows, idx]  # (K, B, D)
                B = xb.shape[1]
                per_sample, terms = model.loss(
                    {plugin.FORCE_KEY: _force_batch(config, xb)}, eps_noise.next()[:, :B], drop_noise.next()[:, :B]
                )
                per_model = per_sample.mean(-1)  # (K,)
                _check_finite_loss(per_model.detach(), seeds, "pre-training", e, e * n_batches + i)
                opt.zero_grad(set_to_none=True)
                per_model.sum().backward()  # type: ignore[no-untyped-call]  # torch's Tensor.backward is unannotated
                opt.step()
                with torch.no_grad():
                    ep_loss += per_model.detach() * B
                    ep_rec += terms["reconstruction"].sum(-1)
                    ep_kl += terms["kl"].sum(-1)
            hist[e], rec_hist[e], kl_hist[e] = ep_loss / M, ep_rec / M, ep_kl / M
            bar.update(1)
    seconds = time.perf_counter() - t0
    model.write_back(policies)
    return _Result(policies, hist.numpy(), {"reconstruction": rec_hist.numpy(), "kl": kl_hist.numpy()}, seconds)


def lfd_core(
    config: HapticLfdConfig,
    policies: list[HapticLfdPolicy],
    x: Tensor,
    y: Tensor,
    weight: Tensor,
    seeds: Sequence[int],
    epochs: int,
    lr: float,
    joint: bool,
    progress: bool,
    posteriors: Tensor | None = None,
) -> _Result:
    """x: (K, N, 2400) scaled explorations, y: (K, N, 6000) scaled motions, weight: (K, N) 1 for a
    real demonstration and 0 for padding (padded rows get zero weight in each model's mean).
    Frozen encoder unless `joint`. `posteriors` (K, N, 2 * latent), when given, are the frozen
    encoders' outputs (x is then unused): how a fixed projection (PCA, true labels) is fed to the
    same decoder and training (hapticlog.study.registered.models)."""
    import torch

    plugin = load_plugin()
    K, N, _ = x.shape
    L = config.latent_dim
    model = StackedPolicies(policies, trainable=("motion_decoder", "encoder") if joint else ("motion_decoder",))
    opt = torch.optim.Adam(model.trainable(), lr=lr, fused=True)
    batch = {plugin.ACTION_KEY: y.reshape(K, N, config.motion_frames, config.motion_channels)}
    if joint:
        batch[plugin.FORCE_KEY] = _force_batch(config, x)
    elif posteriors is not None:
        batch[plugin.POSTERIOR_KEY] = posteriors
    else:  # a frozen encoder's posterior is a constant of step 2: computed once, not every epoch
        with torch.no_grad():
            forces = _force_batch(config, x)
            batch[plugin.POSTERIOR_KEY] = torch.stack(
                [torch.cat(p.encode(f), -1) for p, f in zip(policies, forces, strict=True)]
            )
    rows = [int(r) for r in weight.sum(-1).tolist()]  # real demonstrations come first
    eps_noise = _Noise(seeds, 11, (N, L), "normal", rows)
    drop_noise = _Noise(seeds, 12, (N, config.motion_dropout_width), "uniform", rows)
    mean_weight = weight / weight.sum(-1, keepdim=True)  # (K, N)
    hist = torch.zeros(epochs, K)
    t0 = time.perf_counter()
    update_every = max(1, epochs // 200)
    checked = 0
    with _progress(epochs, "train motion decoder", progress) as bar:
        for e in range(epochs):
            per_sample, _ = model.loss(batch, eps_noise.next(), drop_noise.next())
            loss = (per_sample * mean_weight).sum(-1)  # (K,)
            opt.zero_grad(set_to_none=True)
            loss.sum().backward()  # type: ignore[no-untyped-call]  # torch's Tensor.backward is unannotated
            opt.step()
            hist[e] = loss.detach()
            if (e + 1) % update_every == 0 or e + 1 == epochs:
                # checked in blocks (the loop is hot); one Adam step per epoch, so step = epoch
                block = ~torch.isfinite(hist[checked : e + 1]).all(-1)
                if block.any():
                    row = checked + int(block.nonzero()[0, 0])
                    _check_finite_loss(hist[row], seeds, "step-2 training", row, row)
                checked = e + 1
                bar.update((e + 1) - bar.n)
    seconds = time.perf_counter() - t0
    model.write_back(policies)
    return _Result(policies, hist.numpy(), {}, seconds)


class torch_threads:
    """Run the numerical libraries with n threads (None: leave torch's setting) and restore the
    previous settings: torch's intra-op pool and, through threadpoolctl, every BLAS and OpenMP pool
    numpy, scipy and scikit-learn use. These matrices are tiny, so one thread is also the fastest on
    a busy 2-core machine (a second costs 10x in contention); and a threaded BLAS reduction may sum
    in an order that depends on the thread count, so results promised identical on every path (a
    local pool, a Ray worker that Ray starts with OMP_NUM_THREADS=1) must all run under the same
    count (issue 22: PCA and RidgeCV differed in the 7th digit between the driver and a Ray worker)."""

    def __init__(self, n: int | None) -> None:
        self.n = n
        self._limits: threadpool_limits | None = None

    def __enter__(self) -> torch_threads:
        import torch
        from threadpoolctl import threadpool_limits

        self.prev = torch.get_num_threads()
        if self.n:
            torch.set_num_threads(self.n)
            self._limits = threadpool_limits(limits=self.n)
        return self

    def __exit__(self, *exc: object) -> None:
        import torch

        if self._limits is not None:
            self._limits.restore_original_limits()
            self._limits = None
        torch.set_num_threads(self.prev)

"""Wall time of haptic_lfd training on CPU: step 1 (1000 explorations, 200 epochs, batch 32) and
step 2 (8 demonstrations, 10000 epochs), plus a batched step 2 (K models in one loop).

    .venv/bin/python scripts/bench_train.py [--batched 16] [--epochs-batched 2000]

With --batched, the batched step 2 is timed twice, alternating, in the same process: the way
hapticlog trains (HapticLfdPolicy.forward vmapped over stacked models, torch.func) and, as the
baseline, the hand-written-gradient loop hapticlog used before the policy became the only model
definition (kept below only as that speed reference, never used for training).

Data are synthetic but plausible: a press (0.01 m/s for 2 s) into a sponge of stiffness k and a
lateral +-0.05 m/s stroke whose drag scales with friction mu, in N and N·m; a circular wipe whose
depth depends on k and mu, in m. Imports are timed separately (they are not training).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np


def synthetic(n: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.arange(400) / 100.0
    k = np.exp(rng.uniform(np.log(80), np.log(1000), n))
    mu = np.exp(rng.uniform(np.log(0.2), np.log(8.0), n))
    spin = rng.uniform(0, 4, n)
    t_contact = rng.uniform(0.2, 0.6, n)
    fz = -k[:, None] * 0.01 * np.clip(np.minimum(t, 2.0)[None] - t_contact[:, None], 0, None)
    v = np.where(t < 2.0, 0.0, np.where(t < 3.0, 1.0, -1.0))
    slip = np.tanh((t - 2.0).clip(0) * 20)[None] * v[None]
    f = np.zeros((n, 400, 6))
    f[..., 2] = fz
    f[..., 0] = -np.minimum(mu, 1.5)[:, None] * np.abs(fz) * slip
    f[..., 1] = 0.05 * f[..., 0] * rng.normal(size=(n, 1))
    f[..., 3], f[..., 4] = -0.05 * f[..., 1], 0.05 * f[..., 0]
    f[..., 5] = 0.002 * spin[:, None] * np.abs(fz) * v[None]
    f += rng.normal(0, 0.05, f.shape)
    tt = np.arange(2000) / 100.0
    press = 0.02 * np.sqrt(200.0 / k) / (1 + 0.3 * mu)
    m = np.empty((n, 2000, 3))
    m[..., 0] = 0.5 + 0.05 * np.cos(2 * np.pi * tt / 4)
    m[..., 1] = 0.05 * np.sin(2 * np.pi * tt / 4)
    m[..., 2] = 0.3 - press[:, None]
    return f.astype(np.float32), m.astype(np.float32)


def handwritten_step2(policies, x, y, epochs: int, lr: float = 1e-3, p: float = 0.1) -> float:
    """The former hand-written step-2 loop (frozen encoder, sampled latent, dropout on z,
    identity output), without autograd; returns the loop's seconds. Speed reference only."""
    import torch

    with torch.no_grad():
        wm = torch.stack([q.motion_decoder.weight.T.contiguous() for q in policies]).clone()
        bm = torch.stack([q.motion_decoder.bias for q in policies]).clone()
        we = torch.stack([q.encoder.weight.T.contiguous() for q in policies])
        be = torch.stack([q.encoder.bias for q in policies])
        K, N, _ = x.shape
        L = we.shape[-1] // 2
        wm.grad, bm.grad = torch.zeros_like(wm), torch.zeros_like(bm)
        opt = torch.optim.Adam([wm, bm], lr=lr, fused=True)
        h = torch.baddbmm(be.unsqueeze(1), x, we)
        mu, std = h[..., :L], torch.exp(0.5 * h[..., L:])
        coef = torch.full((K, N), 1.0 / (N * y.shape[-1]))
        gen = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(epochs):
            eps = torch.randn(K, N, L, generator=gen)
            z = (mu + std * eps) * ((torch.rand(K, N, L, generator=gen) >= p).float() / (1 - p))
            diff = torch.baddbmm(bm.unsqueeze(1), z, wm).sub_(y)
            (torch.linalg.vector_norm(diff, dim=-1).pow(2) * coef).sum(-1)
            g = diff.mul_((2.0 * coef).unsqueeze(-1))
            wm.grad.copy_(torch.bmm(z.transpose(1, 2), g))
            bm.grad.copy_(g.sum(1))
            opt.step()
        return time.perf_counter() - t0


def bench_batched(enc, fd, md, K: int, epochs: int, repeats: int = 3) -> None:
    """Batched step 2 of K models, training loop only (set-up and saving excluded on both sides):
    hapticlog's trainer (its own loop timer, train_seconds_batch) vs the hand-written baseline,
    alternating in this process."""
    import tempfile

    import torch

    from hapticlog.train.api import train_lfd_batched
    from hapticlog.train.checkpoints import load_checkpoint
    from hapticlog.train.core import torch_threads

    policy, pre, _ = load_checkpoint(enc)
    with torch.no_grad():
        x = pre({"observation.force": torch.from_numpy(fd)})["observation.force"].reshape(1, len(fd), -1)
    x = x.float().expand(K, -1, -1).contiguous()
    y = torch.rand(K, len(fd), md[0].size)
    ours, ref = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            outs = train_lfd_batched(
                [enc] * K,
                [fd] * K,
                [md] * K,
                [f"{d}/m{k}" for k in range(K)],
                list(range(K)),
                epochs=epochs,
                progress=False,
            )
            ours.append(json.loads((outs[0] / "loss_history.json").read_text())["train_seconds_batch"])
        with torch_threads(1):
            ref.append(handwritten_step2([policy] * K, x, y, epochs))
    a, b = min(ours), min(ref)
    print(
        f"step 2 batched, {K} models x {epochs} epochs, training loop (best of {repeats}, alternating): "
        f"policy.forward via torch.func {a:.2f} s, hand-written gradients {b:.2f} s, ratio {a / b:.2f}"
    )


def import_seconds() -> float:
    """Import what training needs (torch, LeRobot's policy factory, the policy plugin), timed; a
    second call in the same process costs nothing."""
    t0 = time.perf_counter()
    import lerobot.policies.factory  # noqa: F401
    import matplotlib.pyplot  # noqa: F401

    import hapticlog.train.api  # noqa: F401
    import lerobot_policy_haptic_lfd  # noqa: F401

    return time.perf_counter() - t0


def measure_steps(d: str) -> dict:
    """Step 1 (1000 explorations, 200 epochs) then step 2 (8 demonstrations, 10000 epochs) on the
    synthetic data, checkpoints under `d`: wall and training-loop seconds and the first and last
    losses of each. Returns the figures and the step-1 checkpoint (for the batched comparison)."""
    from hapticlog.train.api import pretrain, train_lfd

    f, _ = synthetic(1000, 0)
    fd, md = synthetic(8, 1)
    t0 = time.perf_counter()
    enc = pretrain(f, f"{d}/enc", epochs=200, seed=0, progress=False)
    w1 = time.perf_counter() - t0
    h1 = json.loads((enc / "loss_history.json").read_text())
    t0 = time.perf_counter()
    lfd = train_lfd(enc, fd, md, f"{d}/lfd", epochs=10000, seed=0, progress=False)
    w2 = time.perf_counter() - t0
    h2 = json.loads((lfd / "loss_history.json").read_text())
    return {
        "encoder": enc,
        "step1_wall_s": w1,
        "step1_loop_s": h1["train_seconds_batch"],
        "step1_loss": (h1["loss"]["loss"][0], h1["loss"]["loss"][-1]),
        "step2_wall_s": w2,
        "step2_loop_s": h2["train_seconds_batch"],
        "step2_mse": (h2["loss"]["motion_mse"][0], h2["loss"]["motion_mse"][-1]),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batched", type=int, default=0, help="also time K step-2 models trained together")
    ap.add_argument("--epochs-batched", type=int, default=2000, help="epochs of the batched comparison")
    ap.add_argument("--only-batched", action="store_true", help="skip the single-model timings")
    args = ap.parse_args()
    print(f"imports: {import_seconds():.1f} s")
    from hapticlog.train.api import pretrain

    with tempfile.TemporaryDirectory() as d:
        if args.only_batched:
            f, _ = synthetic(1000, 0)
            fd, md = synthetic(8, 1)
            enc = pretrain(f, f"{d}/enc", epochs=2, seed=0, progress=False)
            bench_batched(enc, fd, md, args.batched, args.epochs_batched)
            return
        m = measure_steps(d)
        w1, w2 = m["step1_wall_s"], m["step2_wall_s"]
        print(
            f"step 1: 1000 explorations x 200 epochs (batch 32, {200 * 32} Adam steps): "
            f"wall {w1:.1f} s (training loop {m['step1_loop_s']:.1f} s), "
            f"loss {m['step1_loss'][0]:.1f} -> {m['step1_loss'][1]:.1f}"
        )
        print(
            f"step 2: 8 demos x 10000 epochs: wall {w2:.1f} s (training loop {m['step2_loop_s']:.1f} s), "
            f"mse {m['step2_mse'][0]:.4f} -> {m['step2_mse'][1]:.5f}"
        )
        print(f"step 1 + step 2 wall: {w1 + w2:.1f} s (target < 60 s)")
        if args.batched:
            bench_batched(m["encoder"], *synthetic(8, 1), args.batched, args.epochs_batched)


if __name__ == "__main__":
    main()

"""Wall time of haptic_lfd training on CPU: step 1 (1000 explorations, 200 epochs, batch 32) and
step 2 (8 demonstrations, 10000 epochs), plus a batched step 2 (K models in one loop).

    .venv/bin/python scripts/bench_train.py [--batched 16]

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batched", type=int, default=0, help="also time K step-2 models trained together")
    args = ap.parse_args()
    t0 = time.perf_counter()
    import lerobot.policies.factory  # noqa: F401
    import matplotlib.pyplot  # noqa: F401

    import lerobot_policy_haptic_lfd  # noqa: F401
    from hapticlog.training import pretrain, train_lfd, train_lfd_batched

    print(f"imports: {time.perf_counter() - t0:.1f} s")
    f, _ = synthetic(1000, 0)
    fd, md = synthetic(8, 1)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        enc = pretrain(f, f"{d}/enc", epochs=200, seed=0, progress=False)
        w1 = time.perf_counter() - t0
        h1 = json.loads((enc / "loss_history.json").read_text())
        t0 = time.perf_counter()
        lfd = train_lfd(enc, fd, md, f"{d}/lfd", epochs=10000, seed=0, progress=False)
        w2 = time.perf_counter() - t0
        h2 = json.loads((lfd / "loss_history.json").read_text())
        print(f"step 1: 1000 explorations x 200 epochs (batch 32, {200 * 32} Adam steps): "
              f"wall {w1:.1f} s (training loop {h1['train_seconds_batch']:.1f} s), "
              f"loss {h1['loss']['loss'][0]:.1f} -> {h1['loss']['loss'][-1]:.1f}")
        print(f"step 2: 8 demos x 10000 epochs: wall {w2:.1f} s (training loop {h2['train_seconds_batch']:.1f} s), "
              f"mse {h2['loss']['motion_mse'][0]:.4f} -> {h2['loss']['motion_mse'][-1]:.5f}")
        print(f"step 1 + step 2 wall: {w1 + w2:.1f} s (target < 60 s)")
        if args.batched:
            K = args.batched
            t0 = time.perf_counter()
            train_lfd_batched([enc] * K, [fd] * K, [md] * K, None, list(range(K)), epochs=10000,
                              progress=False, save=False)
            wk = time.perf_counter() - t0
            print(f"step 2 batched: {K} models x 10000 epochs in one loop: {wk:.1f} s ({wk / K:.2f} s per model)")


if __name__ == "__main__":
    main()

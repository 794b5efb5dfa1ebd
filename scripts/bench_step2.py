"""What step 2 of the primary cell costs per replicate, and how much of it the optimiser alone costs:
the measurement behind docs/results.md's account of issue 13's 45-minute target (10 000 epochs, 40
decoders per replicate, 20 replicates on 2 cores, as pre-registered).

    .venv/bin/python scripts/bench_step2.py [EPOCHS]

Trains the replicate's step-2 models on random data of the study's shapes, stacked as the study
stacks them (hapticlog.study.registered.models.generate_all: the 32 frozen-encoder decoders of the 4 splits in
one batched loop, the 8 joint baselines in another; 6 or 8 demonstrations each; one thread, as each
study worker runs), and reports CPU seconds per replicate at 10 000 epochs. Beside it, torch's fused
Adam step alone on the same number of parameters: a part that a faster forward and backward pass
would not remove. CPU time (time.process_time): the machine is shared, wall time would count the
neighbours; run it with nothing else running, since two processes side by side each run slower.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

REPLICATES, CORES, TARGET_MIN = 20, 2, 45


def _adam_seconds(n_params: int, steps: int) -> float:
    import torch

    p = torch.zeros(n_params, requires_grad=True)
    p.grad = torch.randn(n_params)
    opt = torch.optim.Adam([p], lr=1e-3, fused=True)
    for _ in range(5):
        opt.step()
    t = time.process_time()
    for _ in range(steps):
        opt.step()
    return (time.process_time() - t) / steps


def main() -> None:
    import torch

    from hapticlog.study.registered import models as lab_models
    from hapticlog.study.registered.cells import PRIMARY

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("epochs", nargs="?", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = dataclasses.replace(lab_models.policy_config(PRIMARY), lfd_epochs=args.epochs)
    rng = np.random.default_rng(0)
    L = config.latent_dim
    scale = PRIMARY.lfd_epochs / args.epochs
    total, adam_total = 0.0, 0.0
    print(f"primary cell, step 2 per replicate ({PRIMARY.lfd_epochs} epochs, measured over {args.epochs}):")
    for joint, k in ((False, 32), (True, 8)):
        width = config.exploration_dim if joint else 2 * L
        jobs = [
            {
                "x": rng.random((6 + 2 * (i % 2), width), dtype=np.float32),
                "y": rng.random((6 + 2 * (i % 2), config.motion_dim), dtype=np.float32),
                "seed": i,
            }
            for i in range(k)
        ]
        lab_models.train_decoders(dataclasses.replace(config, lfd_epochs=5), jobs[:1], joint)  # warm-up
        t = time.process_time()
        policies, _ = lab_models.train_decoders(config, jobs, joint)
        seconds = (time.process_time() - t) * scale
        parts = ("motion_decoder", "encoder") if joint else ("motion_decoder",)
        n = k * sum(p.numel() for part in parts for p in getattr(policies[0], part).parameters())
        adam = _adam_seconds(n, 100) * PRIMARY.lfd_epochs
        total, adam_total = total + seconds, adam_total + adam
        kind = "joint baselines (encoder and decoder)" if joint else "frozen-encoder decoders"
        print(
            f"  {k} {kind}, {n // k} trained parameters each: {seconds:.0f} CPU-s, of which fused Adam alone {adam:.0f} s"
        )
    wall = REPLICATES * total / CORES / 60
    print(f"  in all {total:.0f} CPU-s (fused Adam alone {adam_total:.0f} s)")
    print(
        f"{REPLICATES} replicates on {CORES} cores: step 2 alone {wall:.0f} min, its optimiser alone "
        f"{REPLICATES * adam_total / CORES / 60:.0f} min (issue 13's target: {TARGET_MIN} min for everything)"
    )


if __name__ == "__main__":
    main()

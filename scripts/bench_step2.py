"""What step 2 of the primary cell costs per replicate, and how much of it the optimiser alone costs:
the measurement behind docs/results.md's account of issue 13's 45-minute target (10 000 epochs, 40
decoders per replicate, 20 replicates on 2 cores, as pre-registered).

    .venv/bin/python scripts/bench_step2.py [EPOCHS] [--kernel transposed] [--drift]

Trains the replicate's step-2 models on random data of the study's shapes, stacked as the study
stacks them (hapticlog.study.registered.models.generate_all: the 32 frozen-encoder decoders of the 4 splits in
one batched loop, the 8 joint baselines in another; 6 or 8 demonstrations each; one thread, as each
study worker runs), and reports CPU seconds per replicate at 10 000 epochs. Beside it, torch's fused
Adam step alone on the same number of parameters: a part that a faster forward and backward pass
would not remove. `--kernel transposed` measures the same with the fused backward's dW computed as
(z^T g)^T instead of g^T z (a faster orientation of the same sums, rounding differently; docs/results.md
section 6 note 2 says why it was not adopted); `--drift` trains 4 decoders for the full 10 000 epochs
with each kernel and prints how far apart they end. CPU time (time.process_time): the machine is shared, wall time would count the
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


def _transposed_backward(ctx, grad_loss, _grad_diff):
    """_LinearMSE.backward with dW = (z^T g)^T: torch's batched multiply of the transposed (6000, B)
    operand in g^T z is its slow path."""
    import torch

    z, weight, diff = ctx.saved_tensors
    g = diff.mul_((grad_loss * (2.0 / diff.shape[-1])).unsqueeze(-1))
    dz = torch.matmul(g, weight) if ctx.needs_input_grad[0] else None
    return dz, torch.matmul(z.mT.contiguous(), g).mT, g.sum(-2), None


def _drift(config) -> None:
    """Both kernels over the full step 2 of 4 frozen-encoder decoders: how far apart they end."""
    import torch

    from hapticlog.study.registered import models as lab_models
    from lerobot_policy_haptic_lfd.modeling_haptic_lfd import _LinearMSE

    rng = np.random.default_rng(0)
    L = config.latent_dim
    jobs = []
    for i in range(4):
        n = 6 + 2 * (i % 2)
        posterior = np.concatenate([rng.standard_normal((n, L)), np.full((n, L), -6.0)], -1)
        jobs.append(
            {
                "x": posterior.astype(np.float32),
                "y": (0.9 * rng.random((n, config.motion_dim))).astype(np.float32),
                "seed": i,
            }
        )
    z = torch.from_numpy(jobs[1]["x"][:, :L])
    current = _LinearMSE.backward
    out = {}
    for name, backward in (("current", current), ("transposed", _transposed_backward)):
        _LinearMSE.backward = staticmethod(backward)
        t = time.process_time()
        policies, _ = lab_models.train_decoders(config, jobs, False)
        print(f"  {name} kernel: {time.process_time() - t:.1f} CPU-s for 4 decoders x {config.lfd_epochs} epochs")
        with torch.no_grad():
            out[name] = [(p.motion_decoder.weight.clone(), p.decode_motion(z, dropout=False)) for p in policies]
    _LinearMSE.backward = staticmethod(current)
    for k, ((wa, ma), (wb, mb)) in enumerate(zip(out["current"], out["transposed"], strict=True)):
        print(
            f"  decoder {k}: weights differ by <= {float((wa - wb).abs().max()):.2g}, its motions (scaled units, "
            f"range [0, 0.9]) by <= {float((ma - mb).abs().max()):.2g}; identical: {torch.equal(wa, wb)}"
        )


def measure(epochs: int = 200, say=print) -> dict:
    """CPU seconds of one primary replicate's step 2 (scaled from `epochs` to the cell's 10 000),
    per stack and in all, and of the fused Adam step alone; one thread, restored afterwards."""
    from hapticlog.study.registered import models as lab_models
    from hapticlog.study.registered.cells import PRIMARY
    from hapticlog.train.core import torch_threads

    config = dataclasses.replace(lab_models.policy_config(PRIMARY), lfd_epochs=epochs)
    rng = np.random.default_rng(0)
    L = config.latent_dim
    scale = PRIMARY.lfd_epochs / epochs
    stacks = []
    say(f"primary cell, step 2 per replicate ({PRIMARY.lfd_epochs} epochs, measured over {epochs}):")
    with torch_threads(1):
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
            kind = "joint baselines (encoder and decoder)" if joint else "frozen-encoder decoders"
            stacks.append({"kind": kind, "models": k, "parameters": n // k, "cpu_s": seconds, "adam_cpu_s": adam})
            say(
                f"  {k} {kind}, {n // k} trained parameters each: {seconds:.0f} CPU-s, of which fused Adam alone {adam:.0f} s"
            )
    total = sum(s["cpu_s"] for s in stacks)
    adam_total = sum(s["adam_cpu_s"] for s in stacks)
    return {
        "epochs_measured": epochs,
        "stacks": stacks,
        "cpu_s": total,
        "adam_cpu_s": adam_total,
        # the cell's 20 replicates, CORES at a time, step 2 alone
        "cell_minutes": REPLICATES * total / CORES / 60,
        "cell_adam_minutes": REPLICATES * adam_total / CORES / 60,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "epochs", nargs="?", type=int, default=200, help="epochs measured (scaled to 10 000; at least 1, default 200)"
    )
    parser.add_argument(
        "--kernel",
        choices=("current", "transposed"),
        default="current",
        help="the fused backward's dW as policy's g^T z (current) or as (z^T g)^T",
    )
    parser.add_argument("--drift", action="store_true", help="compare the kernels over 10 000 epochs")
    args = parser.parse_args()
    if args.epochs < 1:
        parser.error(f"epochs={args.epochs}: measure at least 1 epoch")
    if args.drift:
        from hapticlog.study.registered import models as lab_models
        from hapticlog.study.registered.cells import PRIMARY
        from hapticlog.train.core import torch_threads

        with torch_threads(1):
            _drift(lab_models.policy_config(PRIMARY))
        return
    if args.kernel == "transposed":
        from lerobot_policy_haptic_lfd.modeling_haptic_lfd import _LinearMSE

        _LinearMSE.backward = staticmethod(_transposed_backward)
    print(f"fused backward kernel: {args.kernel}")
    m = measure(args.epochs)
    print(f"  in all {m['cpu_s']:.0f} CPU-s (fused Adam alone {m['adam_cpu_s']:.0f} s)")
    print(
        f"{REPLICATES} replicates on {CORES} cores: step 2 alone {m['cell_minutes']:.0f} min, its optimiser alone "
        f"{m['cell_adam_minutes']:.0f} min (issue 13's target: {TARGET_MIN} min for everything)"
    )


if __name__ == "__main__":
    main()

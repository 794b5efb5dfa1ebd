"""What one step-2 epoch of the primary cell costs, against the floor that memory traffic sets: why
`hapticlog experiment`'s primary cell cannot meet issue 13's 45-minute target on 2 cores without
changing the pre-registered protocol (10 000 epochs, 40 decoders per replicate, 20 replicates).

    .venv/bin/python scripts/bench_step2.py [EPOCHS] [--models K]

Trains K template decoders (the primary cell's width) on random data in the study's batched loop
(hapticlog.study.lab_study._train, one thread, as each study worker runs), reports CPU milliseconds
per epoch and per model, and the bytes one epoch must move per model at the least (the decoder's
parameters read in the forward pass, their gradients written, and Adam's read-modify-write of
parameter, gradient and both moments: 4 B each), with the memory bandwidth that rate implies. CPU time
(time.process_time) is used: the machine is shared, so wall time would count the neighbours.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def main() -> None:
    import torch

    from hapticlog.study import lab_study
    from hapticlog.study.cells import PRIMARY

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("epochs", nargs="?", type=int, default=300)
    parser.add_argument("--models", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cell = dataclasses.replace(PRIMARY, lfd_epochs=args.epochs)
    config = lab_study.policy_config(cell)
    rng = np.random.default_rng(0)
    L = config.latent_dim
    jobs = [
        {"x": rng.random((8, 2 * L), dtype=np.float32), "y": rng.random((8, 6000), dtype=np.float32), "seed": i}
        for i in range(args.models)
    ]
    lab_study._train(dataclasses.replace(config, lfd_epochs=5), jobs[:1], False)  # warm-up
    t = time.process_time()
    policies, _ = lab_study._train(config, jobs, False)
    cpu = time.process_time() - t
    params = sum(p.numel() for p in policies[0].motion_decoder.parameters())
    per_model_ms = cpu / args.epochs / args.models * 1000
    floor_bytes = params * 4 * (1 + 1 + 7)  # forward read, gradient write, Adam: read p g m v, write p m v
    print(
        f"{args.models} template decoders (hidden {config.hidden_dim}, {params} parameters each), {args.epochs} epochs"
    )
    print(f"CPU per epoch: {cpu / args.epochs * 1000:.2f} ms, per model {per_model_ms:.3f} ms")
    print(
        f"least memory traffic per model and epoch: {floor_bytes / 1e6:.1f} MB -> {floor_bytes / per_model_ms / 1e6:.1f} GB/s achieved"
    )
    decoders, epochs = 40, PRIMARY.lfd_epochs  # per replicate (plan_text: "40 step-2 trainings")
    step2 = decoders * epochs * per_model_ms / 1000
    print(
        f"primary cell, step 2 alone: {decoders} decoders x {epochs} epochs = {step2:.0f} CPU-s per replicate at this rate;"
    )
    print(
        f"  20 replicates on 2 cores: {20 * step2 / 2 / 60:.0f} min for step 2 alone (issue 13's target: 45 min in all)"
    )


if __name__ == "__main__":
    main()

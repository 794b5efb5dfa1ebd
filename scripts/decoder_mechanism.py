"""Why registration 1's template motion decoder generates motions the replay refuses (issue 23),
measured: for each decoder reading and each named regularisation, the output weights' component off
the span of what training shows the output layer, the generated motions' peak speed and
acceleration, and how many of them the replay plan check refuses.

    nice -n 10 .venv/bin/python scripts/decoder_mechanism.py [--write-docs] [--configs a,b] [--epochs N]
        [--json PATH] [--from-json PATH]

Data. Registration 1's replicate 0 (`CELLS["template"]`, `replicate_seeds(cell, 0)`: the replicate
the independent review measured), made by the study's own code in hapticlog/study/registered/replicate.py and models.py:
`lab_robot` with the replicate's lab seed, `lab_data` (the 12 grid sponges' exploration and
demonstration, trial 0; the 200 probe explorations are skipped: they are recorded after the grid, so
the grid data are the same), per split the training demonstrations' statistics (`compute_stats`),
their scaled motions (`_scaled_motion`) and the oracle posterior (`oracle_posterior`: true log k,
log mu standardised on the split's training sponges, zero-padded to the 5 latent dimensions, logvar
-30). Only registration 1's seeds are used: nothing of registration 2's confirmatory replicates
(seed base 20261221) is drawn or touched.

Encoder. The oracle latents, so that only the motion decoder is measured. All 4 splits; each
configuration trains one decoder per split on the split's training demonstrations (6 or 8) with the
study's seed for the oracle model (init + 1000 (split index + 1) + 99) and generates the motions of
the split's test sponges: 20 test motions (stiffness splits 6 each, friction splits 4 each).

Training. The study's step 2: 10 000 epochs, full batch, Adam lr 1e-3, z sampled from the posterior
(std 3e-7), dropout 0.1, the 4 splits' models in one batched `lfd_core` call (K = 4) with the
posteriors given, as `models.train_decoders` does (the study batched them with the other encoders'
models, K = 32: see Checks). Options `lfd_core` has no argument for: zero-initialised output layer
(the policies are built by `init_policies` and their output layer's weight, bias or both zeroed
before `lfd_core`); weight decay (`lfd_loop` below: lfd_core's loop, same loss, noise streams and
fused optimiser, with torch.optim.Adam's `weight_decay`, i.e. wd * param added to the gradient of
every motion-decoder parameter, or with torch.optim.AdamW's decoupled decay, each step multiplying
every parameter by 1 - lr wd; the script checks that at weight_decay 0 it reproduces `lfd_core`'s
loss curve of `template`, and prints the largest difference).

Configurations (rows). `template`: registration 1's motion decoder, Linear(5, 32) -> ReLU -> dropout
0.1 -> Linear(32, 6000) -> sigmoid. `literal`: the paper's "1 fully connected layer with a dropout
rate of 0.1" (registration 2's primary): dropout 0.1 on z -> Linear(5, 6000), identity. The rest are
regularisations the paper does not name, each a named configuration and never a primary:
`template+zero_init_output` (the output layer's weight and bias start at 0),
`template+zero_init_output_weight` (only its weight; the bias keeps its random initialisation),
`template+zero_init_output_bias` (only its bias), `template+weight_decay_0.1`,
`template+weight_decay_1.0` (Adam's L2 decay), `template+adamw_0.1`, `template+adamw_1.0` (decoupled
decay, measured beside Adam's because Adam's leaves an almost motionless output at both strengths,
see the table; AdamW shrinks every parameter by a fixed factor per step, e^-0.1 and e^-1 per 1000
steps, whatever the gradient's scale), `template+no_dropout` (dropout 0), and `template+lowpass`:
the `template` models' generated motions (the same trained weights) through a zero-phase Butterworth
low-pass (order 4, applied forward and backward with scipy.signal.sosfiltfilt along time, per axis,
in metres). Its cut-off, per split, is the demonstrations' own bandwidth: the frequency below which
99.9 % of a training demonstration's velocity energy lies (velocity by first differences, its mean
removed, power summed over x, y, z), the largest over the split's training demonstrations, rounded
up to a whole Hz. Velocity, not position or acceleration: when this was written, 99 % of the
replicate's demonstrations' position energy (mean removed) lay below 0.7 Hz, the wipe's slow
strokes, while 99 % of their acceleration energy was reached only at about 44 Hz, their own
frame-to-frame jitter.

Measures.
* Off-span norm. The motion decoder's output layer computes W x + b (W: 6000 x d, b: 6000) from its
  input x: the hidden activations h = relu(W1 z + b1) for `template` (d = 32; without dropout, i.e.
  as at generation), the latent z itself for `literal` (d = 5). With the affine map written as W~ =
  [W | b] acting on x~ = [x; 1], the training inputs x~_i (the split's training latents, the
  posterior means) span a subspace S of R^(d+1); P is the orthogonal projector onto S (from the SVD
  of the stacked x~_i, rank by numpy's default tolerance). The off-span norm is the Frobenius norm
  of W~ (I - P): the part of the layer the training inputs do not determine. A plain gradient step
  through them leaves it unchanged (every such gradient row of W~ lies in S); what is there comes
  from the initialisation, Adam's element-wise steps and dropout's masked inputs (for `template`, the
  masked h is in general not in S). Measured at initialisation (with the initial W1, b1 for h) and
  after training (the trained ones), and for what training changed, (W~_trained - W~_init) (I - P)
  with the trained span; the table gives each one's range over the 4 splits.
* Off-span output at test: for each test input x~_t, r_t = W~ (I - P) x~_t, the part of the test
  output (6000 = 2000 frames x 3 axes, in the layer's output units: logits for `template`, scaled
  motion for `literal`) that comes from the off-span part; its RMS, and the RMS of its second
  difference over frames (how jagged it is: about sqrt(6) x its RMS for independent values from
  frame to frame, near 0 for a smooth one); median over the 20. (`literal`'s oracle latents are 0 in
  dimensions 3-5 for every sponge, so its off-span weights include three columns no input, training
  or test, excites.)
* Peak speed (m/s) and peak acceleration (m/s^2) of each generated test motion: the largest norm of
  the first and second finite differences at 100 Hz (x[t+1] - x[t]) / dt and (x[t+1] - 2 x[t] +
  x[t-1]) / dt^2, as the replay check computes them; median and range over the 20.
* Refused: the replay plan check `check_motion(robot, motion, default_limits(robot,
  **STUDY_LIMITS))` (the study's limits: speed 0.25 m/s, acceleration 12 m/s^2, the box; nothing is
  played), out of 20.
* Motion RMSE (mm) of each generated motion to the test sponge's own demonstration over wipe frames
  300-1999 (the study's xyz endpoint), median over the 20: whether a configuration that is refused
  less still follows the sponge or only the mean demonstration (the `mean of training demos` row).
Reference rows: the test sponges' own demonstrations, the same through the low-pass (what the filter
does to a motion the check accepts; its RMSE is the filter's own distortion), and the mean of each
split's training demonstrations (what the decoder fits when it ignores z).

Checks. The `template` row's 20 refusals are compared with registration 1's record of the same cases
(docs/results/results.json, replicate 0, model `oracle`): the same limit, first frame over it and
frame of the peak, and the peak within 1 % (the study batched these decoders with 28 others; the
peaks differ in the third or fourth digit). Everything runs single-threaded (`torch_threads(1)`, as
every replicate) and every seed is fixed: the script is deterministic (three runs in separate
processes, while it was written, gave identical numbers in every row they shared).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FPS = 100.0
REPLICATE = 0
LOWPASS_ORDER = 4
BANDWIDTH_FRACTION = 0.999  # of a demonstration's velocity energy
DOCS_BEGIN = "<!-- decoder_mechanism: begin (written by scripts/decoder_mechanism.py --write-docs) -->"
DOCS_END = "<!-- decoder_mechanism: end -->"


@dataclasses.dataclass(frozen=True)
class Spec:
    """One configuration: the architecture preset and what is changed about its step 2."""

    architecture: str = "template"
    zero_init: tuple[str, ...] = ()  # parameters of the output layer set to 0 before training: weight, bias
    weight_decay: float | None = None  # None: lfd_core (no weight decay); a number: lfd_loop
    decoupled: bool = False  # weight decay as AdamW's (param *= 1 - lr wd each step), not Adam's L2
    dropout: float | None = None  # None: the preset's 0.1
    lowpass: bool = False  # post-process the generated motion (same trained weights)
    paper: str = ""  # what the paper says of it, for the table

    def training(self) -> tuple:
        """What determines the trained weights (the low-pass does not)."""
        return (self.architecture, self.zero_init, self.weight_decay, self.decoupled, self.dropout)


NOT_IN_PAPER = "not in the paper"
CONFIGURATIONS: dict[str, Spec] = {
    "template": Spec(paper="registration 1's reading (hidden layer)"),
    "literal": Spec(architecture="literal", paper="the paper's text (one layer)"),
    "template+zero_init_output": Spec(zero_init=("weight", "bias"), paper=NOT_IN_PAPER),
    "template+zero_init_output_weight": Spec(zero_init=("weight",), paper=NOT_IN_PAPER),
    "template+zero_init_output_bias": Spec(zero_init=("bias",), paper=NOT_IN_PAPER),
    "template+weight_decay_0.1": Spec(weight_decay=0.1, paper=NOT_IN_PAPER),
    "template+weight_decay_1.0": Spec(weight_decay=1.0, paper=NOT_IN_PAPER),
    "template+adamw_0.1": Spec(weight_decay=0.1, decoupled=True, paper=NOT_IN_PAPER),
    "template+adamw_1.0": Spec(weight_decay=1.0, decoupled=True, paper=NOT_IN_PAPER),
    "template+no_dropout": Spec(dropout=0.0, paper="the paper has dropout 0.1"),
    "template+lowpass": Spec(lowpass=True, paper=NOT_IN_PAPER),
}


# -- the measures (pure numpy; tests/test_decoder_mechanism.py pins them) -----------------------------


def span_projector(inputs: np.ndarray, affine: bool = True) -> np.ndarray:
    """Orthogonal projector (D, D) onto the span of the rows of `inputs` (n, d), each extended by a
    constant 1 when `affine` (D = d + 1; the bias's direction), else D = d. Rank by numpy's default
    tolerance (largest singular value x max(n, D) x machine epsilon)."""
    x = np.asarray(inputs, np.float64)
    if affine:
        x = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    tol = (s.max() if len(s) else 0.0) * max(x.shape) * np.finfo(np.float64).eps
    basis = vt[s > tol]
    return basis.T @ basis


def off_span(weight: np.ndarray, inputs: np.ndarray, bias: np.ndarray | None = None) -> np.ndarray:
    """The component of a linear layer's matrix orthogonal to the span of its inputs: W (I - P) for
    W (out, d) and the span of the rows of `inputs` (n, d); with `bias` (out,), [W | b] (I - P) with
    P onto the span of the rows [x_i, 1]."""
    w = np.asarray(weight, np.float64)
    if bias is not None:
        w = np.concatenate([w, np.asarray(bias, np.float64)[:, None]], axis=1)
    p = span_projector(inputs, affine=bias is not None)
    return w - w @ p


def off_span_norm(weight: np.ndarray, inputs: np.ndarray, bias: np.ndarray | None = None) -> float:
    """Frobenius norm of `off_span(weight, inputs, bias)`."""
    return float(np.linalg.norm(off_span(weight, inputs, bias)))


def peak_speed_acceleration(motion: np.ndarray, fps: float = FPS) -> tuple[float, float]:
    """Largest speed (m/s) and acceleration (m/s^2) of a motion (T, 3) in metres sampled at `fps`:
    the norms of its first and second finite differences, as the replay check computes them."""
    m = np.asarray(motion, np.float64)
    dt = 1.0 / fps
    speed = np.linalg.norm(np.diff(m, axis=0), axis=1) / dt
    acc = np.linalg.norm(np.diff(m, n=2, axis=0), axis=1) / dt**2
    return float(speed.max()), float(acc.max())


def velocity_bandwidth(motion: np.ndarray, fraction: float = BANDWIDTH_FRACTION, fps: float = FPS) -> float:
    """The frequency (Hz) below which `fraction` of a motion's (T, 3) velocity energy lies: velocity
    by first differences, mean removed, power spectrum summed over the axes."""
    v = np.diff(np.asarray(motion, np.float64), axis=0) * fps
    v = v - v.mean(axis=0)
    power = (np.abs(np.fft.rfft(v, axis=0)) ** 2).sum(axis=1)
    cumulative = np.cumsum(power) / power.sum()
    return float(np.fft.rfftfreq(len(v), 1.0 / fps)[np.searchsorted(cumulative, fraction)])


def lowpass(motion: np.ndarray, cutoff_hz: float, order: int = LOWPASS_ORDER, fps: float = FPS) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a motion (T, 3) along time: `order` forward and backward
    (scipy.signal.sosfiltfilt, so the magnitude is squared and -6 dB at the cut-off)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(order, cutoff_hz, btype="low", fs=fps, output="sos")
    return sosfiltfilt(sos, np.asarray(motion, np.float64), axis=0)


# -- training -----------------------------------------------------------------------------------------


def lfd_loop(
    config, policies, posteriors, y, weight, seeds, epochs: int, lr: float, weight_decay: float, decoupled: bool = False
):
    """`lfd_core`'s frozen-posterior step 2 with Adam's `weight_decay`, which lfd_core has no argument
    for (hapticlog/train/core.py is the registered study's training code and stays as it is): the same
    StackedPolicies loss (the policy's own motion_loss, vmapped), the same per-model noise streams
    (purposes 11 and 12, real rows only), the same full-batch weighted mean and fused Adam. Returns
    the loss history (epochs, K) and writes the trained weights back into `policies`.
    With `decoupled`, torch.optim.AdamW instead (each step multiplies every parameter by 1 - lr wd).
    tests/test_decoder_mechanism.py checks that at weight_decay 0 it gives lfd_core's history."""
    import torch

    from hapticlog.train.core import StackedPolicies, _Noise
    from lerobot_policy_haptic_lfd import ACTION_KEY, POSTERIOR_KEY

    K, N, _ = posteriors.shape
    model = StackedPolicies(policies, trainable=("motion_decoder",))
    optimiser = torch.optim.AdamW if decoupled else torch.optim.Adam
    opt = optimiser(model.trainable(), lr=lr, weight_decay=weight_decay, fused=True)
    batch = {
        ACTION_KEY: y.reshape(K, N, config.motion_frames, config.motion_channels),
        POSTERIOR_KEY: posteriors,
    }
    rows = [int(r) for r in weight.sum(-1).tolist()]
    eps_noise = _Noise(seeds, 11, (N, config.latent_dim), "normal", rows)
    drop_noise = _Noise(seeds, 12, (N, config.motion_dropout_width), "uniform", rows)
    mean_weight = weight / weight.sum(-1, keepdim=True)
    hist = torch.zeros(epochs, K)
    for e in range(epochs):
        per_sample, _ = model.loss(batch, eps_noise.next(), drop_noise.next())
        loss = (per_sample * mean_weight).sum(-1)
        opt.zero_grad(set_to_none=True)
        loss.sum().backward()
        opt.step()
        hist[e] = loss.detach()
    if not torch.isfinite(hist).all():
        raise RuntimeError("a decoder's loss became non-finite")
    model.write_back(policies)
    return hist.numpy()


def output_layer(state: dict, hidden: bool) -> tuple[np.ndarray, np.ndarray]:
    """(W, b) of a motion decoder's output layer from its state dict."""
    key = "out." if hidden else ""
    return state[key + "weight"].double().numpy(), state[key + "bias"].double().numpy()


def layer_inputs(state: dict, z: np.ndarray, hidden: bool) -> np.ndarray:
    """What the output layer sees for latents z (n, L): relu(W1 z + b1) (no dropout), or z."""
    z = np.asarray(z, np.float64)
    if not hidden:
        return z
    w1, b1 = state["hidden.weight"].double().numpy(), state["hidden.bias"].double().numpy()
    return np.maximum(z @ w1.T + b1, 0.0)


def fit(config, jobs: list[dict], epochs: int, spec: Spec):
    """Train the jobs' decoders (one per split) in one batch, as models.train_decoders does. Returns the
    trained policies (eval mode), their motion decoders' initial state dicts and the loss history."""
    import torch

    from hapticlog.train.core import init_policies, lfd_core

    K = len(jobs)
    n = max(len(j["y"]) for j in jobs)
    x = torch.zeros(K, n, 2 * config.latent_dim)
    y = torch.zeros(K, n, config.motion_dim)
    w = torch.zeros(K, n)
    for k, j in enumerate(jobs):
        rows = len(j["y"])
        x[k, :rows] = torch.from_numpy(j["x"])
        y[k, :rows] = torch.from_numpy(j["y"])
        w[k, :rows] = 1.0
    seeds = [j["seed"] for j in jobs]
    policies = init_policies(config, seeds)
    for p in policies:
        layer = p.motion_decoder.out if config.motion_hidden_layer else p.motion_decoder
        with torch.no_grad():
            for name in spec.zero_init:
                getattr(layer, name).zero_()
    init = [copy.deepcopy(p.motion_decoder.state_dict()) for p in policies]
    if spec.weight_decay is None:
        hist = lfd_core(config, policies, x, y, w, seeds, epochs, config.lfd_lr, False, False, posteriors=x).history
    else:
        hist = lfd_loop(config, policies, x, y, w, seeds, epochs, config.lfd_lr, spec.weight_decay, spec.decoupled)
    return [p.eval() for p in policies], init, hist, (x, y, w, seeds)


# -- the measurement ----------------------------------------------------------------------------------


def make_data(say) -> dict:
    """Replicate 0's lab data of registration 1, by the study's code."""
    from hapticlog.study.registered import replicate as ls
    from hapticlog.study.registered.cells import CELLS

    cell = CELLS["template"]
    seeds = ls.replicate_seeds(cell, REPLICATE)
    t0 = time.perf_counter()
    robot = ls.lab_robot(cell, seeds["lab"])
    # the probe explorations come after the grid's in lab_data: skipping them leaves the grid's data
    lab = ls.lab_data(dataclasses.replace(cell, probe_explorations=0), robot, seeds)
    say(f"lab data (registration 1, replicate {REPLICATE}): {time.perf_counter() - t0:.0f} s")
    return {"cell": cell, "seeds": seeds, "robot": robot, "lab": lab}


def config_for(cell, spec: Spec, epochs: int):
    from hapticlog.study.registered import models as lm

    extra = {} if spec.dropout is None else {"motion_decoder_dropout": spec.dropout}
    return lm.policy_config(dataclasses.replace(cell, architecture=spec.architecture, lfd_epochs=epochs), **extra)


def split_jobs(data: dict, config) -> list[dict]:
    """Per split: oracle posteriors of the training sponges, their scaled motions, the study's seed,
    the test sponges' latents, the motion statistics."""
    import lerobot_policy_haptic_lfd as plugin
    from hapticlog.study.config import split_sponges
    from hapticlog.study.registered import models as lm
    from hapticlog.study.registered import replicate as ls

    cell, lab, seeds = data["cell"], data["lab"], data["seeds"]
    L = config.latent_dim
    index = {n: i for i, n in enumerate(ls.GRID_NAMES)}
    jobs = []
    for s_i, split in enumerate(cell.splits):
        train, test = split_sponges(split)
        tr, te = [index[n] for n in train], [index[n] for n in test]
        stats = plugin.compute_stats(config, forces=lab["grid_force"][tr], motion=lab["demo_state"][tr])
        oracle = lm.oracle_posterior(lab["grid_labels"], lab["grid_labels"][tr], L)
        jobs.append(
            {
                "split": split,
                "train": train,
                "test": test,
                "x": oracle[tr],
                "y": lm.scaled_motion(config, stats, lab["grid_force"][tr], lab["demo_state"][tr]),
                "z_train": oracle[tr, :L],
                "z_test": oracle[te, :L],
                "stats": {k: v for k, v in stats.items() if k != "observation.force"},
                "seed": seeds["init"] + 1000 * (s_i + 1) + 99,  # the study's oracle model
                "cutoff_hz": math.ceil(max(velocity_bandwidth(lab["demo_state"][i]) for i in tr)),
            }
        )
    return jobs


def refusal(robot, motion: np.ndarray) -> str | None:
    """The replay plan check's refusal of a motion under the study's limits, or None."""
    from hapticlog.replay.player import check_motion, default_limits
    from hapticlog.replay.safety import SafetyError
    from hapticlog.study.config import STUDY_LIMITS

    try:
        check_motion(robot, motion, default_limits(robot, **STUDY_LIMITS))
    except SafetyError as err:
        return f"refused: {err}"
    return None


def motion_rows(data: dict, motions: list[np.ndarray], sponges: list[str]) -> dict:
    """Peak speed, peak acceleration, refusal and motion RMSE of each motion (on its test sponge)."""
    from hapticlog.study.registered import replicate as ls

    cell, lab = data["cell"], data["lab"]
    index = {n: i for i, n in enumerate(ls.GRID_NAMES)}
    out: dict[str, list] = {"sponge": [], "peak_speed": [], "peak_acc": [], "refusal": [], "rmse_mm": []}
    for sponge, m in zip(sponges, motions, strict=True):
        v, a = peak_speed_acceleration(m)
        d = m[cell.wipe_start :] - lab["demo_state"][index[sponge], cell.wipe_start :]
        out["sponge"].append(sponge)
        out["peak_speed"].append(v)
        out["peak_acc"].append(a)
        out["refusal"].append(refusal(data["robot"], m))
        out["rmse_mm"].append(1000 * float(np.sqrt(np.mean(np.sum(d**2, axis=1)))))
    return out


def measure(data: dict, names: list[str], epochs: int, loop_check: bool, say) -> dict:
    from hapticlog.study.registered import models as lm
    from hapticlog.study.registered import replicate as ls

    cell, lab = data["cell"], data["lab"]
    trained: dict[tuple, dict] = {}
    results: dict[str, dict] = {}
    for name in names:
        spec = CONFIGURATIONS[name]
        config = config_for(cell, spec, epochs)
        jobs = split_jobs(data, config)
        key = spec.training()
        if key not in trained:
            t0 = time.perf_counter()
            policies, init, hist, tensors = fit(config, jobs, epochs, spec)
            trained[key] = {"policies": policies, "init": init, "hist": hist, "tensors": tensors}
            say(f"{name}: trained 4 decoders x {epochs} epochs in {time.perf_counter() - t0:.0f} s")
        t = trained[key]
        hidden = config.motion_hidden_layer
        norms_init, norms_trained, norms_change, test_off, test_rough = [], [], [], [], []
        motions, sponges, splits = [], [], []
        for job, policy, init in zip(jobs, t["policies"], t["init"], strict=True):
            final = {k: v.detach() for k, v in policy.motion_decoder.state_dict().items()}
            for state, norms in ((init, norms_init), (final, norms_trained)):
                w, b = output_layer(state, hidden)
                norms.append(off_span_norm(w, layer_inputs(state, job["z_train"], hidden), b))
            w, b = output_layer(final, hidden)
            w0, b0 = output_layer(init, hidden)
            x_train = layer_inputs(final, job["z_train"], hidden)
            norms_change.append(off_span_norm(w - w0, x_train, b - b0))
            perp = off_span(w, x_train, b)
            x_test = layer_inputs(final, job["z_test"], hidden)
            x_test = np.concatenate([x_test, np.ones((len(x_test), 1))], axis=1)
            for r in x_test @ perp.T:
                test_off.append(float(np.sqrt(np.mean(r**2))))
                rough = np.diff(r.reshape(config.motion_frames, config.motion_channels), n=2, axis=0)
                test_rough.append(float(np.sqrt(np.mean(rough**2))))
            generated = lm.decode(config, policy, job["stats"], job["z_test"])
            if spec.lowpass:
                generated = np.stack([lowpass(m, job["cutoff_hz"]) for m in generated])
            motions += list(generated)
            sponges += job["test"]
            splits += [job["split"]] * len(job["test"])
        results[name] = {
            "paper": spec.paper,
            "off_span_init": norms_init,
            "off_span_trained": norms_trained,
            "off_span_change": norms_change,
            "test_off_span_rms": test_off,
            "test_off_span_second_difference_rms": test_rough,
            "split": splits,
            "final_loss": [float(v) for v in t["hist"][-100:].mean(0)],
            **motion_rows(data, motions, sponges),
        }
        if spec.lowpass:
            results[name]["cutoff_hz"] = {j["split"]: j["cutoff_hz"] for j in jobs}
    # reference rows: the test sponges' own demonstrations, and the mean of the training demonstrations
    config = config_for(cell, CONFIGURATIONS["template"], epochs)
    jobs = split_jobs(data, config)
    index = {n: i for i, n in enumerate(ls.GRID_NAMES)}
    sponges = [n for j in jobs for n in j["test"]]
    splits = [j["split"] for j in jobs for _ in j["test"]]
    own = [lab["demo_state"][index[n]] for n in sponges]
    mean = [lab["demo_state"][[index[n] for n in j["train"]]].mean(0) for j in jobs for _ in j["test"]]
    results["demonstrations"] = {"paper": "the test sponges' own", "split": splits, **motion_rows(data, own, sponges)}
    cutoffs = [j["cutoff_hz"] for j in jobs for _ in j["test"]]
    smooth = [lowpass(m, c) for m, c in zip(own, cutoffs, strict=True)]
    results["demonstrations, low-passed"] = {
        "paper": "what the low-pass does to a good motion",
        "split": splits,
        **motion_rows(data, smooth, sponges),
    }
    results["mean of training demos"] = {"paper": "ignores z", "split": splits, **motion_rows(data, mean, sponges)}
    report: dict = {"epochs": epochs, "replicate": REPLICATE, "seeds": data["seeds"], "rows": results}
    if loop_check and "template" in names:
        t = trained[CONFIGURATIONS["template"].training()]
        config = config_for(cell, CONFIGURATIONS["template"], epochs)
        x, y, w, seeds = t["tensors"]
        from hapticlog.train.core import init_policies

        t0 = time.perf_counter()
        hist = lfd_loop(config, init_policies(config, seeds), x, y, w, seeds, epochs, config.lfd_lr, 0.0)
        diff = np.abs(hist - t["hist"])
        report["loop_check"] = {
            "max_abs_loss_difference": float(diff.max()),
            "max_relative_loss_difference": float((diff / np.abs(t["hist"])).max()),
        }
        say(f"loop check (lfd_loop at weight_decay 0 vs lfd_core, template): {time.perf_counter() - t0:.0f} s")
    return report


def study_record_check(report: dict) -> dict | None:
    """Registration 1's record of replicate 0's oracle cases against the `template` row."""
    path = ROOT / "docs" / "results" / "results.json"
    rows = report["rows"]
    if "template" not in rows or not path.is_file():
        return None
    from hapticlog.study.registered.cells import CELLS

    recorded = json.loads(path.read_text())
    cell = {k: v for k, v in recorded["cell"].items() if k != "name"}
    want = {k: v for k, v in CELLS["template"].to_json().items() if k in cell}
    if cell != want or report["epochs"] != CELLS["template"].lfd_epochs:
        return None
    cases = {
        (c["split"], c["sponge"]): c["failure"]
        for c in recorded["per_replicate_cases"][REPLICATE]
        if c["model"] == "oracle"
    }
    row = rows["template"]
    mine = dict(zip(zip(row["split"], row["sponge"], strict=True), row["refusal"], strict=True))
    parsed = {k: (_parse_refusal(v), _parse_refusal(cases.get(k))) for k, v in mine.items()}
    agree = [
        a is not None and b is not None and a[:3] == b[:3] and abs(a[3] - b[3]) <= 0.01 * b[3]
        for a, b in parsed.values()
    ]
    peaks = [abs(a[3] - b[3]) / b[3] for a, b in parsed.values() if a is not None and b is not None]
    return {
        "identical": sum(cases.get(k) == v for k, v in mine.items()),
        "agree": int(sum(agree)),
        "of": len(mine),
        "largest_peak_difference": max(peaks, default=None),
    }


def _parse_refusal(message: str | None) -> tuple[str, int, int, float] | None:
    """(which limit, first frame over it, frame of the peak, peak) of a speed or acceleration refusal."""
    import re

    m = re.search(
        r"(too fast|accelerates too hard) at frame (\d+):.*\(peak ([\d.]+) \S+ at frame (\d+)\)", message or ""
    )
    return None if m is None else (m[1], int(m[2]), int(m[4]), float(m[3]))


# -- output -------------------------------------------------------------------------------------------


def _range(values: list[float], fmt: str) -> str:
    return f"{min(values):{fmt}}-{max(values):{fmt}}"


def _med(values: list[float], fmt: str) -> str:
    return f"{np.median(values):{fmt}} ({_range(values, fmt)})"


def _refused(refusals: list) -> str:
    n = sum(r is not None for r in refusals)
    fast = sum(r is not None and "too fast" in r for r in refusals)
    hard = sum(r is not None and "accelerates too hard" in r for r in refusals)
    other = n - fast - hard
    parts = [f"{fast} speed", f"{hard} acc."] + ([f"{other} other"] if other else [])
    return f"{n}/{len(refusals)}" + (f" ({', '.join(parts)})" if n else "")


def table(report: dict) -> str:
    lines = [
        "| configuration | in the paper / what it is | off-span norm: init | trained | change | off-span test output: RMS "
        "| its 2nd difference RMS | peak speed m/s, median (range) | peak acceleration m/s², median (range) | refused "
        "| motion RMSE mm, median |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in report["rows"].items():
        weights = (
            [
                _range(r["off_span_init"], ".1f"),
                _range(r["off_span_trained"], ".1f"),
                _range(r["off_span_change"], ".1f"),
                f"{np.median(r['test_off_span_rms']):.3f}",
                f"{np.median(r['test_off_span_second_difference_rms']):.4f}",
            ]
            if "off_span_init" in r
            else ["–"] * 5
        )
        label = f"`{name}`" if name in CONFIGURATIONS else name
        lines.append(
            f"| {label} | {r['paper']} | "
            + " | ".join(weights)
            + f" | {_med(r['peak_speed'], '.3f')} | {_med(r['peak_acc'], '.2f')} | {_refused(r['refusal'])} "
            f"| {np.median(r['rmse_mm']):.1f} |"
        )
    return "\n".join(lines) + "\n"


def notes(report: dict) -> str:
    out = [
        f"Measured by `{report['command']}` ({report['seconds'] / 60:.0f} min on the 2-core machine at nice 10, "
        f"beside another job; `--write-docs` also writes this block, docs/decoder_mechanism.png and "
        f"docs/decoder_mechanism.json): registration 1's replicate {report['replicate']}, oracle latents, the 4 "
        f"splits' 20 test motions, {report['epochs']} epochs. Limits: speed 0.25 m/s, acceleration 12 m/s²; "
        "a refusal is counted under the check's first violation (speed is checked before acceleration)."
    ]
    low = report["rows"].get("template+lowpass")
    if low:
        cut = ", ".join(f"{s.replace('_', ' ')} {c} Hz" for s, c in low["cutoff_hz"].items())
        out.append(f"Low-pass cut-offs (the training demonstrations' 99.9 % velocity bandwidth): {cut}.")
    check = report.get("study_record_check")
    if check:
        out.append(
            "Against registration 1's record of the same 20 cases (docs/results/results.json, replicate 0, model "
            f"`oracle`), the `template` row's refusals agree in {check['agree']} of {check['of']} (the same limit, "
            f"first frame over it and frame of the peak, the peak within 1 %; largest peak difference "
            f"{100 * (check['largest_peak_difference'] or 0):.2f} %), {check['identical']} of them to the last digit. "
            "The study trained these decoders in one batch of 32 models with the other encoders', this script in "
            "one of 4; that the small differences come from that batching was not tested."
        )
    loop = report.get("loop_check")
    if loop:
        exact = loop["max_abs_loss_difference"] == 0
        to = (
            "exactly (every loss value identical)"
            if exact
            else f"to {loop['max_abs_loss_difference']:.1e} (relative {loop['max_relative_loss_difference']:.1e})"
        )
        out.append(
            "`lfd_loop` (the loop used for weight decay) at weight decay 0 reproduces `lfd_core`'s loss curve of "
            f"`template` (4 models x {report['epochs']} epochs) {to}."
        )
    return "\n\n".join(out) + "\n"


def plot(report: dict, path: Path) -> None:
    """Peak speed and peak acceleration of every test motion, one row per configuration, against
    the replay limit and the demonstrations' range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["rows"]
    names = [n for n in rows if n != "demonstrations"]
    demo = rows["demonstrations"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.42 * len(names) + 1.6), sharey=True)
    rng = np.random.default_rng(0)
    for ax, key, limit, unit in (
        (axes[0], "peak_speed", 0.25, "peak speed (m/s)"),
        (axes[1], "peak_acc", 12.0, "peak acceleration (m/s²)"),
    ):
        lo, hi = min(demo[key]), max(demo[key])
        ax.axvspan(lo, hi, color="tab:green", alpha=0.3, label=f"the test sponges' demonstrations ({lo:.2f}-{hi:.2f})")
        ax.axvline(limit, color="tab:red", ls="--", label=f"replay limit ({limit:g})")
        for i, n in enumerate(names):
            vals = np.asarray(rows[n][key])
            refused = np.asarray([r is not None for r in rows[n]["refusal"]])
            ys = i + rng.uniform(-0.2, 0.2, len(vals))
            ax.scatter(vals[~refused], ys[~refused], s=12, color="tab:blue", label="accepted" if i == 0 else None)
            ax.scatter(
                vals[refused],
                ys[refused],
                s=14,
                color="tab:red",
                marker="x",
                label="refused (either limit)" if i == 0 else None,
            )
        ax.set_xscale("log")
        ax.set_xlabel(unit)
        ax.grid(axis="x", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0].set_yticks(range(len(names)))
    axes[0].set_yticklabels(names, fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle(
        f"Generated test motions, 20 per row (registration 1, replicate {report['replicate']}, oracle latents, "
        "scripts/decoder_mechanism.py)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_docs(md: str, path: Path) -> None:
    text = path.read_text()
    if DOCS_BEGIN not in text or DOCS_END not in text:
        raise SystemExit(f"{path} has no {DOCS_BEGIN} ... {DOCS_END} block to write into")
    head, rest = text.split(DOCS_BEGIN, 1)
    _, tail = rest.split(DOCS_END, 1)
    path.write_text(head + DOCS_BEGIN + "\n" + md + DOCS_END + tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--configs", default=",".join(CONFIGURATIONS), help="comma-separated configuration names")
    ap.add_argument("--epochs", type=int, default=10000, help="step-2 epochs (the study's 10000)")
    ap.add_argument("--json", type=Path, help="write every number here")
    ap.add_argument("--no-loop-check", action="store_true", help="skip lfd_loop vs lfd_core on template")
    ap.add_argument(
        "--write-docs",
        action="store_true",
        help="write the table into docs/policy.md, docs/decoder_mechanism.png and docs/decoder_mechanism.json",
    )
    ap.add_argument("--from-json", type=Path, help="print (and with --write-docs write) a saved --json report; no run")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.configs.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONFIGURATIONS]
    if unknown:
        ap.error(f"unknown configuration {unknown[0]!r}; use {', '.join(CONFIGURATIONS)}")

    from hapticlog.train.core import torch_threads

    def say(msg: str) -> None:
        print(f"[decoder_mechanism] {msg}", file=sys.stderr, flush=True)

    if args.from_json:
        report = json.loads(args.from_json.read_text())
    else:
        t0 = time.perf_counter()
        with torch_threads(1):
            data = make_data(say)
            try:
                report = measure(data, names, args.epochs, not args.no_loop_check, say)
            finally:
                data["robot"].disconnect()
        report["study_record_check"] = study_record_check(report)
        report["seconds"] = round(time.perf_counter() - t0, 1)
        command = "nice -n 10 .venv/bin/python scripts/decoder_mechanism.py"
        if args.configs != ",".join(CONFIGURATIONS):
            command += f" --configs {args.configs}"
        if args.epochs != 10000:
            command += f" --epochs {args.epochs}"
        report["command"] = command
    md = table(report) + "\n" + notes(report)
    print(md)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.write_docs:
        write_docs(md, ROOT / "docs" / "policy.md")
        plot(report, ROOT / "docs" / "decoder_mechanism.png")
        (ROOT / "docs" / "decoder_mechanism.json").write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

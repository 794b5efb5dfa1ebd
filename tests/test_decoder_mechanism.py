"""The measures of scripts/decoder_mechanism.py against hand-worked cases: the off-span norm of a
layer's matrix, the finite-difference peak speed and acceleration, the bandwidth and low-pass of a
motion, and its training loop (Adam weight decay) against lfd_core's. Tiny sizes, a few seconds."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("decoder_mechanism", ROOT / "scripts" / "decoder_mechanism.py")
assert _spec is not None and _spec.loader is not None
mech = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = mech  # a dataclass's module must be importable by name
_spec.loader.exec_module(mech)


def test_off_span_norm_of_a_3x2_matrix_and_a_one_dimensional_span():
    w = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    # inputs along e1 only: the off-span part is the second column, (2, 4, 6), norm sqrt(56)
    assert mech.off_span_norm(w, np.array([[2.0, 0.0], [-1.0, 0.0]])) == pytest.approx(math.sqrt(56.0), rel=1e-12)
    np.testing.assert_allclose(mech.off_span(w, np.array([[3.0, 0.0]])), [[0, 2], [0, 4], [0, 6]], atol=1e-12)
    # inputs along (1, 1)/sqrt(2): W (I - P) has rows (a - b)/2 (1, -1), norm sqrt(3 * 2 * (1/2)^2)
    assert mech.off_span_norm(w, np.array([[1.0, 1.0]])) == pytest.approx(math.sqrt(1.5), rel=1e-12)
    # inputs spanning the plane: nothing is off the span
    assert mech.off_span_norm(w, np.array([[1.0, 0.0], [1.0, 1.0]])) == pytest.approx(0.0, abs=1e-12)


def test_off_span_norm_with_the_bias_direction():
    # [W | b] = [[1, 3], [2, 4]] on [x, 1]; one input x = 2: the span is (2, 1)/sqrt(5), the off-span
    # direction (1, -2)/sqrt(5), and [W | b] (1, -2)/sqrt(5) = (-5, -6)/sqrt(5): norm^2 = 61/5
    w, b = np.array([[1.0], [2.0]]), np.array([3.0, 4.0])
    assert mech.off_span_norm(w, np.array([[2.0]]), b) == pytest.approx(math.sqrt(61 / 5), rel=1e-12)
    # two different inputs span [x, 1] completely; without the bias they span x and leave nothing either
    assert mech.off_span_norm(w, np.array([[1.0], [-1.0]]), b) == pytest.approx(0.0, abs=1e-12)
    assert mech.off_span_norm(w, np.array([[2.0]])) == pytest.approx(0.0, abs=1e-12)
    # the same input twice is still a one-dimensional span (rank by tolerance, not by row count)
    assert mech.off_span_norm(w, np.array([[2.0], [2.0]]), b) == pytest.approx(math.sqrt(61 / 5), rel=1e-9)


def test_peak_speed_and_acceleration_of_a_sine():
    t = np.arange(2000) / 100.0
    amplitude, f = 0.01, 1.0  # 1 cm at 1 Hz: peak speed A w = 0.0628 m/s, peak acceleration A w^2 = 0.395 m/s^2
    w = 2 * math.pi * f
    motion = np.zeros((len(t), 3))
    motion[:, 0] = amplitude * np.sin(w * t)
    speed, acc = mech.peak_speed_acceleration(motion)
    assert speed == pytest.approx(amplitude * w, rel=5e-3)
    assert acc == pytest.approx(amplitude * w**2, rel=5e-3)
    # on a circle the finite differences are exactly constant: 2 A sin(w dt / 2) / dt and 4 A sin^2(w dt / 2) / dt^2
    circle = np.stack([amplitude * np.cos(w * t), amplitude * np.sin(w * t), np.full_like(t, 0.2)], axis=1)
    speed, acc = mech.peak_speed_acceleration(circle)
    dt = 0.01
    assert speed == pytest.approx(2 * amplitude * math.sin(w * dt / 2) / dt, rel=1e-9)
    assert acc == pytest.approx(4 * amplitude * math.sin(w * dt / 2) ** 2 / dt**2, rel=1e-9)


def test_a_one_millimetre_spike_is_0_1_m_per_s_and_20_m_per_s2():
    motion = np.zeros((50, 3))
    motion[25, 2] = 0.001  # steps +1 mm, -1 mm; second differences +1, -2, +1 mm at 100 Hz
    speed, acc = mech.peak_speed_acceleration(motion)
    assert speed == pytest.approx(0.1, rel=1e-12)
    assert acc == pytest.approx(20.0, rel=1e-12)


def test_velocity_bandwidth_and_the_zero_phase_lowpass():
    t = np.arange(2000) / 100.0
    slow = np.stack([0.02 * np.sin(2 * math.pi * 1.0 * t), np.zeros_like(t), np.zeros_like(t)], axis=1)
    fast = np.stack([np.zeros_like(t), 0.001 * np.sin(2 * math.pi * 40.0 * t), np.zeros_like(t)], axis=1)
    # to one frequency bin of the 1999 velocity samples. Velocity amplitudes 2 pi 0.02 = 0.13 m/s at 1 Hz and
    # 2 sin(0.4 pi) 0.001 / 0.01 = 0.19 m/s at 40 Hz: the 1 Hz term holds 30 % of the energy, the 40 Hz 70 %
    assert mech.velocity_bandwidth(slow) == pytest.approx(1.0, abs=0.06)
    assert mech.velocity_bandwidth(slow + fast, fraction=0.2) == pytest.approx(1.0, abs=0.06)
    assert mech.velocity_bandwidth(slow + fast, fraction=0.5) == pytest.approx(40.0, abs=0.06)
    out = mech.lowpass(slow + fast, 12.0)
    inner = slice(200, 1800)  # away from the ends' padding
    # 1 Hz passes unchanged and without lag (zero phase); 40 Hz is cut by (12/40)^8 ~ 7e-5
    np.testing.assert_allclose(out[inner, 0], slow[inner, 0], atol=1e-5)
    assert np.abs(out[inner, 1]).max() < 1e-3 * 0.001


def _tiny_jobs():
    import torch

    from lerobot_policy_haptic_lfd import HapticLfdConfig, architecture_fields

    config = HapticLfdConfig(
        device="cpu", **{**architecture_fields("template"), "hidden_dim": 4}, motion_frames=10, n_action_steps=10
    )
    rng = np.random.default_rng(0)
    K, N, L = 2, 3, config.latent_dim
    post = torch.zeros(K, N, 2 * L)
    post[..., :L] = torch.from_numpy(rng.normal(size=(K, N, L)).astype(np.float32))
    post[..., L:] = -30.0
    y = torch.from_numpy(rng.uniform(0, 0.9, size=(K, N, config.motion_dim)).astype(np.float32))
    w = torch.ones(K, N)
    w[1, 2] = 0.0  # model 1 has 2 demonstrations and a padded row
    post[1, 2], y[1, 2] = 0.0, 0.0
    return config, post, y, w, [11, 12]


def test_the_weight_decay_loop_is_lfd_core_at_weight_decay_0():
    import torch

    from hapticlog.train.core import init_policies, lfd_core

    config, post, y, w, seeds = _tiny_jobs()
    core = init_policies(config, seeds)
    want = lfd_core(config, core, post, y, w, seeds, 20, 1e-3, False, False, posteriors=post).history
    loop = init_policies(config, seeds)
    got = mech.lfd_loop(config, loop, post, y, w, seeds, 20, 1e-3, 0.0)
    np.testing.assert_array_equal(got, want)
    for a, b in zip(core, loop, strict=True):
        for (name, p), q in zip(
            a.motion_decoder.state_dict().items(), b.motion_decoder.state_dict().values(), strict=True
        ):
            assert torch.equal(p, q), name
    # and the decay is applied, as Adam's L2 term or as AdamW's decoupled shrinking: the weights shrink,
    # differently
    coupled, decoupled = init_policies(config, seeds), init_policies(config, seeds)
    mech.lfd_loop(config, coupled, post, y, w, seeds, 20, 1e-3, 1.0)
    mech.lfd_loop(config, decoupled, post, y, w, seeds, 20, 1e-3, 1.0, decoupled=True)
    for a, b, c in zip(core, coupled, decoupled, strict=True):
        norm = a.motion_decoder.out.weight.norm()
        assert b.motion_decoder.out.weight.norm() < norm
        assert c.motion_decoder.out.weight.norm() < norm
        assert not torch.equal(b.motion_decoder.out.weight, c.motion_decoder.out.weight)

"""The pre-registered statistics (hapticlog.study.registered.statistics, used by both registrations), each
pinned to a value worked by hand or by an independent computation (issue 24, item 2): Holm's
adjusted p-values and levels, Hedges' g, the paired percentile bootstrap (which indices it draws,
its interval and p against the exact bootstrap distribution enumerated over all n^n resamples,
and against scipy.stats.bootstrap), the per-replicate paired difference, and the H4 slope against
log10 M (against scipy.stats.linregress).

scripts/mutation_check.py applies one-line bugs to these formulas and expects this module to fail
on each."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import scipy.stats

from hapticlog.study.registered import failure_rule
from hapticlog.study.registered import statistics as st
from hapticlog.study.registered.cells import BOOTSTRAP_SEED, PRIMARY

# -- Holm -----------------------------------------------------------------------------------------


def test_holm_adjusted_p_values_worked_by_hand():
    # sorted: 0.001 (x5), 0.02 (x4), 0.02 (x3), 0.04 (x2), 0.3 (x1), each at least the one before:
    # 0.005, 0.08, max(0.08, 0.06), max(0.08, 0.08), 0.3; in the input order
    assert st.holm([0.04, 0.001, 0.3, 0.02, 0.02]) == pytest.approx([0.08, 0.005, 0.3, 0.08, 0.08], rel=1e-12)
    # capped at 1, and the cap carried down the step
    assert st.holm([0.6, 0.5, 0.9]) == pytest.approx([1.0, 1.0, 1.0], rel=1e-12)
    assert st.holm([0.2, 0.01, 0.3]) == pytest.approx([0.4, 0.03, 0.4], rel=1e-12)
    assert st.holm([0.03]) == [0.03]


def test_holm_levels_worked_by_hand():
    """The level each test is held to in the step-down: alpha / m for the smallest p, ..., alpha
    for the largest; the interval of each comparison is drawn at that level."""
    assert st.holm_alpha([0.04, 0.001, 0.3, 0.02]) == pytest.approx([0.025, 0.0125, 0.05, 0.05 / 3], rel=1e-12)
    assert st.holm_alpha([0.2, 0.1], alpha=0.1) == pytest.approx([0.1, 0.05], rel=1e-12)


def test_holm_rejects_exactly_where_the_step_down_procedure_does():
    """Adjusted p < alpha where the step-down procedure, run by hand, rejects: stop at the first
    sorted p above its level alpha / (m - rank); all later ones are kept."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        ps = list(rng.choice([0.0011, 0.0042, 0.0098, 0.0131, 0.0199, 0.026, 0.051, 0.2], size=rng.integers(1, 8)))
        m = len(ps)
        reject = [False] * m
        for rank, i in enumerate(sorted(range(m), key=lambda i: ps[i])):
            if ps[i] >= 0.05 / (m - rank):
                break
            reject[i] = True
        assert [a < 0.05 for a in st.holm(ps)] == reject, ps


# -- Hedges' g ------------------------------------------------------------------------------------


def test_hedges_g_worked_by_hand():
    """One-sample g of the paired differences: mean / SD (n - 1) x J, J = 1 - 3 / (4 df - 1), df =
    R - 1. d = 1, 2, 3, 4: mean 2.5, SD sqrt(5/3), J = 1 - 3/11 = 8/11, g = 20 sqrt(3/5) / 11."""
    assert st.hedges_g(np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(20 * math.sqrt(0.6) / 11, rel=1e-12)
    # d = -2, 0, 5: mean 1, SD sqrt(13), J = 1 - 3/7 = 4/7
    assert st.hedges_g(np.array([-2.0, 0.0, 5.0])) == pytest.approx(4 / (7 * math.sqrt(13)), rel=1e-12)
    assert st.hedges_g(-np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(-20 * math.sqrt(0.6) / 11, rel=1e-12)
    assert math.isnan(st.hedges_g(np.array([1.0, 2.0])))  # fewer than 3 replicates: no g
    assert math.isnan(st.hedges_g(np.full(5, 2.0)))  # no spread: no g
    assert st.paired(np.array([1.0, 2.0, 3.0, 4.0]))["g"] == pytest.approx(20 * math.sqrt(0.6) / 11, rel=1e-12)


# -- the paired percentile bootstrap --------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 5, 20])
def test_the_bootstrap_draws_every_replicate_equally_often_the_last_included(n):
    """Resampling n replicates with replacement: each index is drawn with probability 1/n in every
    one of the N_BOOT x n draws. Read off the bootstrap means of an indicator: for d = e_j, the
    mean of the bootstrap means is (draws of j) / (N_BOOT n), 1/n within a few standard errors
    (here 1 / (n sqrt(N_BOOT)) = 1 % of 1/n); a resampler that never draws the last replicate gives 0."""
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        boot = st.bootstrap_means(e, np.random.default_rng(BOOTSTRAP_SEED))
        assert boot.shape == (st.N_BOOT,)
        assert boot.mean() * n == pytest.approx(1.0, abs=0.05), j
        assert boot.max() > 0  # drawn at all


# the exact bootstrap distribution of the mean of D: all 6^6 = 46 656 resamples, equally likely
D = np.array([0.846, 1.322, 0.83, -0.803, 1.405, 0.946])


@pytest.fixture(scope="module")
def exact_means() -> np.ndarray:
    idx = np.array(list(itertools.product(range(len(D)), repeat=len(D))))
    return D[idx].mean(axis=1)


@pytest.mark.parametrize("alpha", [0.05, 0.0125])
def test_the_bootstrap_interval_and_p_against_the_exact_bootstrap_distribution(exact_means, alpha):
    """The percentile interval at level 1 - alpha is the alpha/2 and 1 - alpha/2 quantiles of the
    bootstrap means; the two-sided p is 2 min(P(mean* <= 0), P(mean* >= 0)). Against the exact
    distribution, to the Monte Carlo error of 10 000 resamples (quantiles: 0.03 SD; p: 0.002)."""
    res = st.paired(D, alpha=alpha)
    sd = exact_means.std()
    lo, hi = np.quantile(exact_means, [alpha / 2, 1 - alpha / 2])
    assert abs(res["ci"][0] - lo) < 0.1 * sd and abs(res["ci"][1] - hi) < 0.1 * sd, (res["ci"], lo, hi)
    p = 2 * min(np.mean(exact_means <= 0), np.mean(exact_means >= 0))
    assert p == pytest.approx(0.0170, abs=5e-4)  # the exact bootstrap p of D
    assert res["p"] == pytest.approx(p, abs=0.006)
    assert res["mean"] == pytest.approx(D.mean(), rel=1e-15) and res["n"] == 6


@pytest.mark.parametrize("alpha", [0.05, 0.0125])
def test_the_bootstrap_interval_against_scipy(alpha):
    """scipy.stats.bootstrap's percentile interval of the mean on 20 replicates, from its own
    resamples: the same to the two Monte Carlo errors (about 0.04 SD of the bootstrap means)."""
    x = np.random.default_rng(3).normal(0.4, 1.0, 20)
    res = st.paired(x, alpha=alpha)
    ref = scipy.stats.bootstrap(
        (x,),
        np.mean,
        confidence_level=1 - alpha,
        n_resamples=st.N_BOOT,
        method="percentile",
        random_state=np.random.default_rng(0),
    ).confidence_interval
    sd = x.std() / math.sqrt(len(x))  # SD of the bootstrap means
    assert abs(res["ci"][0] - ref.low) < 0.12 * sd and abs(res["ci"][1] - ref.high) < 0.12 * sd, (res["ci"], ref)


def test_bootstrap_p_at_the_extremes():
    assert st.paired(np.array([0.5, 1.0, 1.5, 2.0]))["p"] == 0.0  # every resample mean above 0
    # symmetric about 0: P(mean* <= 0) = P(mean* >= 0) > 1/2, so p is capped at 1
    assert st.paired(np.array([-1.0, 1.0, -2.0, 2.0]))["p"] == 1.0


def test_the_paired_difference_is_b_minus_a_mean_over_the_split_s_sponges():
    """d_r = mean over the test sponges of (E_B - E_A): positive when A is better."""
    split = "friction_interpolation"
    a = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 2.0], [0.0, 1.0, 5.0], [1.0, 1.0, 1.0]])
    b = a + np.array([[3.0, 0.0, 0.0], [1.0, 1.0, 4.0], [2.0, 2.0, 2.0], [0.0, 0.0, 3.0]])
    values = {("force_rmse", split, "A"): a, ("force_rmse", split, "B"): b}
    failed = {(split, "A"): np.zeros((4, 3), bool), (split, "B"): np.zeros((4, 3), bool)}
    row = st.compare(values, failed, "force_rmse", "A", "B", [split])[split]
    assert row["per_replicate"] == pytest.approx([1.0, 2.0, 2.0, 1.0], rel=1e-15)
    assert row["mean"] == pytest.approx(1.5, rel=1e-15) and row["p"] == 0.0
    # one comparison: Holm's level is alpha itself, the 95 % interval
    assert row["ci_level"] == pytest.approx(0.95) and row["p_holm"] == 0.0
    assert row["g"] == pytest.approx(1.5 / math.sqrt(1 / 3) * (1 - 3 / 11), rel=1e-12)


# -- H4: the slope against log10 M ----------------------------------------------------------------


def test_the_m_slope_is_the_least_squares_slope_against_log10_m_per_replicate():
    """Registration 1: per replicate, E averaged over the splits and their sponges at each M, its
    least-squares slope against log10 M (scipy.stats.linregress here)."""
    cell = dataclasses.replace(PRIMARY, splits=("friction_interpolation", "stiffness_extrapolation"))
    rng = np.random.default_rng(11)
    R, n = 5, 3
    values = {
        ("force_rmse", s, f"pretrained_{m}"): rng.normal(10.0 - math.log10(m), 1.0, (R, n))
        for s in cell.splits
        for m in cell.m_values
    }
    logm = np.log10(cell.m_values)
    per_m = np.array(
        [
            [np.mean([values[("force_rmse", s, f"pretrained_{m}")][r] for s in cell.splits]) for m in cell.m_values]
            for r in range(R)
        ]
    )
    want = [scipy.stats.linregress(logm, row).slope for row in per_m]
    trend = st.m_trend(values, cell, "force_rmse")
    assert trend["per_replicate"] == pytest.approx(want, abs=1e-8)
    assert trend["mean"] == pytest.approx(np.mean(want), abs=1e-8)
    assert trend["mean_by_m"] == pytest.approx(per_m.mean(0).tolist(), rel=1e-12)


def test_the_failure_rule_m_slope_uses_the_cases_complete_at_every_m():
    """Registration 2: per replicate, the mean over the (split, sponge) cases where every M
    completed, its least-squares slope against log10 M."""
    cell = dataclasses.replace(PRIMARY, splits=("friction_interpolation",), m_values=(10, 100, 1000))
    v = {
        10: np.array([[5.0, 7.0, math.nan], [4.0, 4.0, 4.0]]),
        100: np.array([[4.0, math.nan, 100.0], [3.0, 2.0, 1.0]]),
        1000: np.array([[2.0, 0.0, 100.0], [3.0, 0.0, 0.0]]),
    }
    values = {("force_rmse", "friction_interpolation", f"pretrained_{m}"): x for m, x in v.items()}
    failed = {("friction_interpolation", f"pretrained_{m}"): np.isnan(x) for m, x in v.items()}
    # replicate 0: only sponge 0 is complete at every M: 5, 4, 2; replicate 1: all three, 4, 2, 1
    want = [scipy.stats.linregress([1, 2, 3], [5, 4, 2]).slope, scipy.stats.linregress([1, 2, 3], [4, 2, 1]).slope]
    trend = failure_rule.m_trend(values, failed, cell, "force_rmse", True)
    assert trend["per_replicate"] == pytest.approx(want, abs=1e-8)  # -1.5 both
    assert trend["mean_by_m"] == pytest.approx([4.5, 3.0, 1.5], rel=1e-12)
    assert trend["failure_rate_by_m"] == pytest.approx([1 / 6, 1 / 6, 0.0], rel=1e-12)

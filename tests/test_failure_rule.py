"""Registration 2's failure rule (hapticlog.study.registered.failure_rule) on constructed replicate records
whose right answer is known by construction, each case able to fail."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hapticlog.study.config import split_sponges
from hapticlog.study.registered import failure_rule, statistics
from hapticlog.study.registered.cells import PRIMARY

CELL = PRIMARY
A = "pretrained_1000"
R = 10  # replicates per constructed study (the bootstrap's cost grows with it)


def _records(force, failed=lambda split, model, r, k: False, seed: int = 0) -> list[dict]:
    """R replicate records of every model and test sponge: force(split, model, r, k, rng) gives the
    normal-force RMSE (z and xyz are the same value here); failed(...) whether that playback failed."""
    rng = np.random.default_rng(seed)
    out = []
    for r in range(R):
        cases = []
        for split in CELL.splits:
            for k, sponge in enumerate(split_sponges(split)[1]):
                for model in CELL.models():
                    bad = failed(split, model, r, k)
                    value = None if bad else float(force(split, model, r, k, rng))
                    cases.append(
                        {
                            "split": split,
                            "model": model,
                            "sponge": sponge,
                            "force_rmse": value,
                            "z_rmse": value,
                            "xyz_rmse": value,
                            "failed": bad,
                            "failure": "refused: constructed" if bad else None,
                        }
                    )
        out.append({"replicate": r, "cases": cases, "probe_r2": {m: [0.5, 0.5] for m in (A, "baseline")}})
    return out


def _oracle_good(split, model, r, k, rng):
    """The oracle 5 N better than the mean demonstration; A 4 N better than the baseline; noise 1 N."""
    base = {"oracle": 5.0, "mean_demo": 10.0, A: 6.0, "baseline": 10.0}.get(model, 10.0)
    return base + rng.normal(0, 1)


def test_complete_pairs_is_the_mean_over_sponges_where_both_completed():
    nan = math.nan
    va = np.array([[1.0, nan, 3.0], [nan, nan, 1.0], [2.0, 2.0, nan]])
    vb = np.array([[2.0, 5.0, 7.0], [4.0, nan, nan], [nan, nan, 9.0]])
    # replicate 0: sponges 0 and 2 -> (1 + 4) / 2; replicate 1: none; replicate 2: none
    np.testing.assert_array_equal(failure_rule.complete_pairs(va, vb), [2.5])


def test_a_clear_benefit_with_every_playback_completed_is_supported():
    res = failure_rule.analyse(_records(_oracle_good), CELL)
    assert res["positive_control"]["gate"]["passed"]
    h1 = res["h1_force"]
    assert h1["verdict"] == "supported" and len(h1["significant_splits"]) == 4
    d = res["comparisons"][f"force_rmse:{A}_vs_baseline"]["stiffness_interpolation"]
    assert d["mean"] == pytest.approx(4.0, abs=0.5) and d["interpretable"]


def test_ties_between_failures_never_carry_a_verdict():
    """The baseline fails every playback: registration 1's imputation makes A 'supported' through
    the baseline's refusals alone; registration 2 says the comparison cannot be made."""
    always_fails = lambda split, model, r, k: model == "baseline"  # noqa: E731
    records = _records(lambda s, m, r, k, rng: (5.0 if m == "oracle" else 10.0) + rng.normal(0, 1), always_fails)
    old = statistics.analyse(records, CELL)
    assert old["h1_force"]["verdict"] == "supported"  # what registration 1's rule returns here
    new = failure_rule.analyse(records, CELL)
    assert new["h1_force"]["interpretable_splits"] == []
    assert new["h1_force"]["verdict"] == "not testable (failures)"
    assert new["comparisons"][f"force_rmse:{A}_vs_baseline"]["friction_interpolation"]["per_replicate"] == []


def test_both_failing_everywhere_gives_no_difference_of_zero():
    both = lambda split, model, r, k: model in (A, "baseline")  # noqa: E731
    new = failure_rule.analyse(_records(_oracle_good, both), CELL)
    for row in new["comparisons"][f"force_rmse:{A}_vs_baseline"].values():
        assert row["per_replicate"] == [] and not row["interpretable"] and row["p_holm"] == 1.0


def test_a_failed_positive_control_makes_every_hypothesis_not_testable():
    no_dependence = lambda split, model, r, k, rng: 10.0 + rng.normal(0, 1) - (4.0 if model == A else 0.0)  # noqa: E731
    res = failure_rule.analyse(_records(no_dependence), CELL)
    assert not res["positive_control"]["gate"]["passed"]
    assert res["h1_force"]["verdict"] == "not testable (the positive control failed)"
    assert res["h4_trend"]["force_rmse"]["supported"] is None


def test_failing_more_often_refutes():
    """A at least as good where it plays, but refused on half its playbacks: A fails more often."""
    half = lambda split, model, r, k: model == A and (r + k) % 2 == 0  # noqa: E731
    res = failure_rule.analyse(_records(_oracle_good, half), CELL)
    h1 = res["h1_force"]
    assert h1["splits_more_failures"] == list(CELL.splits)
    assert h1["verdict"] == "refuted"


@pytest.mark.parametrize(("fail_every", "interpretable"), [(5, True), (4, False)])
def test_the_completion_threshold_is_80_percent(fail_every, interpretable):
    """Every 5th playback failed: 80 % complete, interpretable; every 4th: 75 %, not."""
    n = {s: len(split_sponges(s)[1]) for s in CELL.splits}
    some = lambda split, model, r, k: model == "baseline" and (r * n[split] + k) % fail_every == 0  # noqa: E731
    res = failure_rule.analyse(_records(_oracle_good, some), CELL)
    row = res["comparisons"][f"force_rmse:{A}_vs_baseline"]["stiffness_extrapolation"]
    assert row["completed_b"] == pytest.approx(1 - 1 / fail_every)
    assert row["interpretable"] is interpretable


def test_h4_uses_only_cases_where_every_m_completed():
    """Error falls 2 N per decade of M; the smallest M also fails half its playbacks with a value
    that would reverse the trend if it were imputed. The slope is read on the complete cases."""
    slope = lambda split, model, r, k, rng: (  # noqa: E731
        20.0 - 2.0 * math.log10(int(model.rsplit("_", 1)[1])) + rng.normal(0, 0.1)
        if model.startswith("pretrained_")
        else 10.0
    )
    half = lambda split, model, r, k: model == "pretrained_10" and k % 2 == 0  # noqa: E731
    res = failure_rule.analyse(_records(slope, half), CELL)
    t = res["h4_trend"]["force_rmse"]
    assert t["mean"] == pytest.approx(-2.0, abs=0.05)
    assert t["failure_rate_by_m"][0] == pytest.approx(0.5, abs=0.05) and t["failure_rate_by_m"][-1] == 0.0
    assert t["failure_slope"]["mean"] < 0


def test_the_positive_control_line_says_not_testable_for_one_replicate_not_failed():
    """`hapticlog demo` runs one replicate: no paired difference exists, so the gate cannot pass; the
    report says that, where it had said the control failed (a new-user trial, issue 23)."""
    from hapticlog.study.registered.report import _gate_line

    one = _gate_line({"passed": False, "splits": []}, 1)
    assert "not testable with 1 replicate" in one and "fails" not in one
    assert "**fails**; the oracle is better in no split" in _gate_line({"passed": False, "splits": []}, 2)
    three = ["stiffness_interp", "stiffness_extrap", "friction_interp"]
    assert "**passes**; the oracle is better in " + ", ".join(three) in _gate_line(
        {"passed": True, "splits": three}, 20
    )

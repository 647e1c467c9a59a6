"""aam_mujoco.analysis.stats against closed forms, scipy and tabulated Student-t quantiles."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
import scipy.stats

from aam_mujoco.analysis.stats import (
    describe,
    mean,
    mean_ci,
    mean_std_ci,
    paired_differences,
    sample_std,
    t_cdf,
    t_ppf,
)

T975 = {3: 3.182446305284263, 4: 2.7764451051977987, 9: 2.2621571627409915, 29: 2.045229642132703,
        1000: 1.9623390808264078}
"""t_{0.975, df}, the 95 % two-sided quantiles of the usual tables."""


def test_t_quantiles_closed_forms_and_table():
    for p in (0.6, 0.9, 0.975, 0.995):
        assert t_ppf(p, 1) == pytest.approx(math.tan(math.pi * (p - 0.5)), rel=1e-10)  # Cauchy
        assert t_ppf(p, 2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)), rel=1e-10)
    for df, t in T975.items():
        assert t_ppf(0.975, df) == pytest.approx(t, rel=1e-9)
    assert t_ppf(0.025, 4) == pytest.approx(-T975[4], rel=1e-9)
    assert t_ppf(0.5, 7) == 0.0
    for df in (1, 3, 7.5, 40):
        for x in (-3.0, -0.4, 0.0, 1.3, 6.0):
            assert t_ppf(t_cdf(x, df), df) == pytest.approx(x, abs=1e-9)
            assert t_cdf(x, df) == pytest.approx(scipy.stats.t.cdf(x, df), rel=1e-14)
    assert t_cdf(1.0, 1) == pytest.approx(0.75, rel=1e-14)  # Cauchy: 1/2 + atan(x)/pi


@pytest.mark.parametrize("call, match", [(lambda: t_ppf(1.0, 3), "p must be in"), (lambda: t_ppf(0.0, 3), "p must"),
                                         (lambda: t_ppf(0.5, 0), "df must be > 0"),
                                         (lambda: t_cdf(0.5, -1), "df must be > 0"),
                                         (lambda: mean_std_ci([1.0, 2.0], 1.0), "confidence must be in")])
def test_bad_arguments_are_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_mean_and_sample_std():
    xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]
    assert mean(xs) == 5.0 and sample_std(xs) == pytest.approx(statistics.stdev(xs), rel=1e-15)
    assert sample_std(xs) == pytest.approx(math.sqrt(32 / 7), rel=1e-15)
    assert math.isnan(mean([])) and math.isnan(sample_std([3.0])) and mean([3.0]) == 3.0
    assert mean([0.1] * 10) == 0.1  # exactly rounded sum


def test_mean_std_ci_by_hand():
    n, m, std, lo, hi = mean_std_ci([1.0, 2.0, 3.0, 4.0])
    half = T975[3] * math.sqrt(5 / 3) / 2
    assert (n, m, std) == (4, 2.5, pytest.approx(math.sqrt(5 / 3)))
    assert (lo, hi) == (pytest.approx(2.5 - half, rel=1e-12), pytest.approx(2.5 + half, rel=1e-12))
    n, m, std, lo, hi = mean_std_ci([1.0, 2.0, 3.0, 4.0], 0.9)
    half = scipy.stats.t.ppf(0.95, 3) * math.sqrt(5 / 3) / 2
    assert (lo, hi) == (pytest.approx(2.5 - half, rel=1e-12), pytest.approx(2.5 + half, rel=1e-12))
    one = mean_std_ci([7.0])
    assert one[:2] == (1, 7.0) and all(math.isnan(x) for x in one[2:])
    empty = mean_std_ci([])
    assert empty[0] == 0 and all(math.isnan(x) for x in empty[1:])


def test_mean_ci_against_scipy():
    xs = list(np.random.default_rng(4).normal(3.0, 2.0, 12))
    lo, hi = scipy.stats.t.interval(0.95, len(xs) - 1, loc=np.mean(xs), scale=scipy.stats.sem(xs))
    got = mean_ci(xs)
    assert set(got) == {"n", "mean", "std", "ci95_low", "ci95_high"} and got["n"] == 12
    assert got["mean"] == pytest.approx(np.mean(xs), rel=1e-14)
    assert got["std"] == pytest.approx(np.std(xs, ddof=1), rel=1e-13)
    assert (got["ci95_low"], got["ci95_high"]) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))
    assert mean_ci([5.0]) == {"n": 1, "mean": 5.0, "std": None, "ci95_low": None, "ci95_high": None}
    assert set(mean_ci(xs, 0.9)) == {"n", "mean", "std", "ci90_low", "ci90_high"}


def test_describe_is_the_twin_comparison_statistic():
    xs = [3.0, 1.0, 4.0, 1.0, 5.0]
    a = np.asarray(xs)
    assert describe(xs) == {"mean": float(a.mean()), "std": float(a.std(ddof=1)), "min": 1.0, "max": 5.0, "n": 5}
    assert describe([2.5]) == {"mean": 2.5, "std": 0.0, "min": 2.5, "max": 2.5, "n": 1}
    assert list(describe(xs)) == ["mean", "std", "min", "max", "n"]
    with pytest.raises(ValueError, match="at least one value"):
        describe([])


def test_paired_differences():
    assert paired_differences([3.0, 5.0, 2.0], [1.0, 5.5, 2.0]) == [2.0, -0.5, 0.0]
    with pytest.raises(ValueError, match="same length"):
        paired_differences([1.0], [1.0, 2.0])
    d = paired_differences([10.0, 12.0, 9.0, 14.0], [8.0, 11.0, 9.5, 10.0])
    res = scipy.stats.ttest_rel([10.0, 12.0, 9.0, 14.0], [8.0, 11.0, 9.5, 10.0])
    t_stat = mean(d) / (sample_std(d) / math.sqrt(len(d)))
    assert t_stat == pytest.approx(res.statistic, rel=1e-12)

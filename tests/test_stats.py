"""Bootstrap intervals, the paired sign-flip test and Holm's correction against independent formulas."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from seqdeepipc.study import stats

Z975 = 1.959963984540054  # standard normal 97.5 % quantile


# ------------------------------------------------------------------------------------------- bootstrap
def test_bootstrap_of_a_normal_sample_matches_the_analytic_interval():
    x = np.random.default_rng(7).normal(5.0, 2.0, size=400)
    ci = stats.bootstrap_ci(x, n_boot=10_000, rng=1)
    analytic = 2 * Z975 * x.std(ddof=1) / math.sqrt(x.size)
    assert ci.low < x.mean() < ci.high  # coverage of the true mean: test_bootstrap_coverage_is_near_nominal
    assert abs((ci.high - ci.low) / analytic - 1) < 0.15
    assert abs((ci.low + ci.high) / 2 - x.mean()) < 0.1 * analytic  # percentile interval is ~ symmetric
    assert ci.mean == pytest.approx(x.mean()) and ci.level == 0.95 and ci.method == "seeds"


def test_bootstrap_coverage_is_near_nominal():
    gen = np.random.default_rng(11)
    covered = [
        (lambda ci: ci.low <= 0.0 <= ci.high)(stats.bootstrap_ci(gen.normal(size=40), n_boot=1000, rng=gen))
        for _ in range(300)
    ]
    assert 0.88 <= np.mean(covered) <= 0.99


def test_bootstrap_level_orders_the_intervals():
    x = np.random.default_rng(3).normal(size=100)
    wide, narrow = stats.bootstrap_ci(x, level=0.99, rng=0), stats.bootstrap_ci(x, level=0.5, rng=0)
    assert wide.low < narrow.low < narrow.high < wide.high


def test_resampling_is_deterministic_given_a_seed():
    x = np.random.default_rng(5).normal(size=50)
    assert stats.bootstrap_ci(x, rng=3) == stats.bootstrap_ci(x, rng=3)
    assert stats.bootstrap_ci(x, rng=3) != stats.bootstrap_ci(x, rng=4)
    assert stats.bootstrap_ci(x) == stats.bootstrap_ci(x, rng=0)  # None means seed 0
    a, b = x, x + np.random.default_rng(6).normal(size=50)
    assert stats.paired_test(a, b, rng=9) == stats.paired_test(a, b, rng=9)


def test_bootstrap_refuses_bad_input():
    with pytest.raises(ValueError, match="at least one value"):
        stats.bootstrap_ci([])
    with pytest.raises(ValueError, match="finite values, got 1 NaN"):
        stats.bootstrap_ci([1.0, math.nan])
    with pytest.raises(ValueError, match="level must lie in"):
        stats.bootstrap_ci([1.0, 2.0], level=1.5)


def test_hierarchical_with_one_fixed_seed_is_the_frame_bootstrap():
    x = np.random.default_rng(8).normal(size=60)
    one = stats.hierarchical_bootstrap_ci([x], n_boot=2000, rng=4)
    plain = stats.bootstrap_ci(x, n_boot=2000, rng=4)
    assert (one.low, one.high, one.method) == (plain.low, plain.high, "frames")


def test_hierarchical_with_two_seeds_resamples_frames_only():
    gen = np.random.default_rng(9)
    a, b = gen.normal(0.0, 1.0, size=300), gen.normal(1.0, 3.0, size=200)
    ci = stats.hierarchical_bootstrap_ci([a, b], rng=2)
    # seeds fixed: the estimate (mean_a + mean_b) / 2 has variance (s_a^2/n_a + s_b^2/n_b) / 4
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size) / 2
    assert ci.method == "frames" and ci.mean == pytest.approx((a.mean() + b.mean()) / 2)
    assert abs((ci.high - ci.low) / (2 * Z975 * se) - 1) < 0.15


def test_hierarchical_with_many_seeds_resamples_seeds_and_frames():
    gen = np.random.default_rng(10)
    seeds = [gen.normal(gen.normal(0.0, 1.0), 2.0, size=50) for _ in range(40)]
    ci = stats.hierarchical_bootstrap_ci(seeds, rng=5)
    seed_means = np.array([s.mean() for s in seeds])
    se = seed_means.std(ddof=1) / math.sqrt(seed_means.size)  # the spread of seed means holds both levels
    assert ci.method == "seeds+frames" and ci.mean == pytest.approx(seed_means.mean())
    assert abs((ci.high - ci.low) / (2 * Z975 * se) - 1) < 0.15
    fixed = stats.hierarchical_bootstrap_ci(seeds, rng=5, resample_seeds=False)
    assert fixed.method == "frames" and fixed.high - fixed.low < 0.5 * (ci.high - ci.low)


def test_hierarchical_switches_to_seeds_at_three():
    gen = np.random.default_rng(12)
    seeds = [gen.normal(size=20) for _ in range(3)]
    assert stats.hierarchical_bootstrap_ci(seeds[:2], n_boot=100).method == "frames"
    assert stats.hierarchical_bootstrap_ci(seeds, n_boot=100).method == "seeds+frames"
    with pytest.raises(ValueError, match="seed 1: expected at least one value"):
        stats.hierarchical_bootstrap_ci([seeds[0], []])


def test_cell_interval_picks_the_resampling_level():
    frames = [np.arange(10.0), np.arange(10.0) + 1]
    assert stats.cell_interval([0.5, 0.6], None, n_boot=100) is None  # two seeds, no frames: no interval
    by_seeds = stats.cell_interval([0.5, 0.6, 0.7], None, n_boot=100, rng=1)
    assert by_seeds == stats.bootstrap_ci([0.5, 0.6, 0.7], n_boot=100, rng=1)
    by_frames = stats.cell_interval([0.5, 0.6], frames, n_boot=100, rng=1)
    assert by_frames == stats.hierarchical_bootstrap_ci(frames, n_boot=100, rng=1)


# ---------------------------------------------------------------------------------------- paired test
def test_identical_arrays_give_p_one():
    a = np.random.default_rng(1).normal(size=30)
    r = stats.paired_test(a, a.copy(), n_perm=2000)
    assert r.p_value == 1.0 and r.mean_diff == 0.0 and r.n_pairs == 30 and r.n_perm == 2000


def test_clearly_shifted_pair_gives_the_smallest_p():
    gen = np.random.default_rng(2)
    b = gen.normal(size=40)
    a = b + 1.0 + 0.1 * gen.random(40)  # every difference positive
    r = stats.paired_test(a, b, n_perm=5000)
    assert r.p_value <= 2 / 5001 and r.p_value >= 1 / 5001  # +1 correction: never 0
    assert r.mean_diff == pytest.approx(np.mean(a - b))


def test_permutation_p_matches_exact_enumeration():
    d = np.array([0.9, -0.4, 1.3, 0.2, -0.7, 1.1, 0.5, -0.1])
    observed = abs(d.sum())
    flips = np.array(list(itertools.product([1.0, -1.0], repeat=d.size)))  # all 2^8 sign vectors
    exact = np.mean(np.abs(flips @ d) >= observed - 1e-12)
    n_perm = 20_000
    r = stats.paired_test(d, np.zeros_like(d), n_perm=n_perm, rng=3)
    assert 0.05 < exact < 0.5  # a case where the test has something to decide
    assert abs(r.p_value - exact) < 4 * math.sqrt(exact * (1 - exact) / n_perm) + 1 / (n_perm + 1)


def test_paired_test_is_antisymmetric_and_drops_nan_pairs():
    gen = np.random.default_rng(4)
    a, b = gen.normal(size=25), gen.normal(size=25)
    a[3], b[7] = math.nan, math.nan
    ab, ba = stats.paired_test(a, b, rng=1), stats.paired_test(b, a, rng=1)
    keep = ~(np.isnan(a) | np.isnan(b))
    assert ab.n_pairs == 23 and ab.p_value == ba.p_value
    assert ab.mean_diff == pytest.approx(-ba.mean_diff) == pytest.approx(np.mean(a[keep] - b[keep]))


def test_paired_test_refuses_bad_input():
    with pytest.raises(ValueError, match=r"same length|one length, got \(3,\) and \(2,\)"):
        stats.paired_test([1, 2, 3], [1, 2])
    with pytest.raises(ValueError, match="no pair with finite values"):
        stats.paired_test([math.nan], [1.0])


# ------------------------------------------------------------------------------------------------ holm
def test_holm_against_a_hand_computed_example():
    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.06
    adjusted, reject = stats.holm([0.01, 0.04, 0.03, 0.005], alpha=0.05)
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    assert reject.tolist() == [True, False, False, True]


def test_holm_caps_at_one_and_leaves_nan_out_of_the_family():
    adjusted, reject = stats.holm([0.5, 0.6])
    np.testing.assert_allclose(adjusted, [1.0, 1.0])
    adjusted, reject = stats.holm([0.01, math.nan, 0.04])  # m = 2, not 3
    np.testing.assert_allclose(adjusted, [0.02, math.nan, 0.04])
    assert reject.tolist() == [True, False, True]
    with pytest.raises(ValueError, match=r"p-values must lie in \[0, 1\]"):
        stats.holm([0.2, 1.2])


def test_holm_lies_between_raw_and_bonferroni():
    p = np.random.default_rng(5).random(12) ** 3
    adjusted, _ = stats.holm(p)
    assert np.all(adjusted >= p) and np.all(adjusted <= np.minimum(1, 12 * p) + 1e-15)
    order = np.argsort(p)
    assert np.all(np.diff(adjusted[order]) >= 0)  # step-down keeps the order of the raw p-values

"""Bootstrap intervals, the paired sign-flip test and Holm's correction against independent formulas."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from seqdeepipc.compare import stats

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
    routes = np.repeat(np.arange(10), 5)
    first, again = (stats.paired_test(a, b, 100, rng=9, routes=routes) for _ in range(2))
    assert first == again


def test_bootstrap_refuses_bad_input():
    with pytest.raises(ValueError, match="at least one value"):
        stats.bootstrap_ci([])
    with pytest.raises(ValueError, match="finite values, got 1 NaN"):
        stats.bootstrap_ci([1.0, math.nan])
    with pytest.raises(ValueError, match="level must lie in"):
        stats.bootstrap_ci([1.0, 2.0], level=1.5)


# -------------------------------------------------------------------------------- route bootstrap
def routed(route_effects, frames_per_route, noise, gen, shift=0.0):
    """Per-frame values: a route effect shared by the route's frames, plus frame noise; and their routes."""
    routes = np.repeat([f"r{i:02d}" for i in range(len(route_effects))], frames_per_route)
    values = np.repeat(route_effects, frames_per_route) + gen.normal(0.0, noise, routes.size) + shift
    return values, routes


def duplicate(values, routes, which):
    """The rows of the routes in ``which`` written twice (the same frames again: no new evidence)."""
    twice = np.isin(routes, list(which))
    return np.concatenate([values, values[twice]]), np.concatenate([routes, routes[twice]])


def width(ci) -> float:
    return ci.high - ci.low


def test_one_frame_per_route_is_the_plain_bootstrap():
    x = np.random.default_rng(8).normal(size=60)
    by_route = stats.route_bootstrap_ci([x], [[f"r{i:02d}" for i in range(60)]], n_boot=2000, rng=4)
    plain = stats.bootstrap_ci(x, n_boot=2000, rng=4)
    assert by_route.method == "routes" and by_route.mean == pytest.approx(plain.mean)
    assert (by_route.low, by_route.high) == pytest.approx((plain.low, plain.high), rel=1e-12)


def test_fixed_seeds_resample_the_seed_averaged_route_means():
    # seeds share the routes: the estimate is the mean over routes of each route's mean over the seeds'
    # route means, and the interval the plain bootstrap of those (the routes are drawn once for all seeds)
    gen = np.random.default_rng(1)
    effects = gen.normal(size=6)
    (a, routes), (b, _) = routed(effects, 10, 0.1, gen), routed(effects, 10, 0.1, gen, shift=0.3)
    ci = stats.route_bootstrap_ci([a, b], [routes, routes], n_boot=3000, rng=2)
    m = np.mean([list(stats.route_means(v, routes).values()) for v in (a, b)], axis=0)
    plain = stats.bootstrap_ci(m, n_boot=3000, rng=2)
    assert ci.method == "routes" and ci.mean == pytest.approx(m.mean())
    assert (ci.low, ci.high) == pytest.approx((plain.low, plain.high), rel=1e-12)
    # the shared route effect is not averaged away by the second seed: as wide as one seed alone
    one = stats.route_bootstrap_ci([a], [routes], n_boot=3000, rng=2)
    assert abs(width(ci) / width(one) - 1) < 0.1


def test_route_bootstrap_matches_the_enumerated_bootstrap_distribution():
    # the ideal bootstrap of the mean of R route means: every multiset of R routes, with its multinomial
    # probability R! / (prod c_i!) / R^R; its quantiles against scipy's Monte Carlo percentile interval
    gen = np.random.default_rng(3)
    counts = [5, 9, 12, 7, 20, 3]  # unequal routes: each still weighs one route
    routes = np.concatenate([[f"r{i}"] * c for i, c in enumerate(counts)])
    values = np.repeat(gen.normal(size=6), counts) + gen.normal(0.0, 0.3, routes.size)
    m = np.array(list(stats.route_means(values, routes).values()))
    R = m.size
    atoms, weights = [], []
    for pick in itertools.combinations_with_replacement(range(R), R):
        c = np.bincount(pick, minlength=R)
        atoms.append(m[list(pick)].mean())
        weights.append(math.factorial(R) / np.prod([math.factorial(k) for k in c]) / R**R)
    order = np.argsort(atoms)
    atoms, cdf = np.asarray(atoms)[order], np.cumsum(np.asarray(weights)[order])
    assert cdf[-1] == pytest.approx(1.0)
    exact_low, exact_high = atoms[np.searchsorted(cdf, 0.025)], atoms[np.searchsorted(cdf, 0.975)]
    ci = stats.route_bootstrap_ci([values], [routes], n_boot=20_000, rng=5)
    spread = math.sqrt(np.sum(np.asarray(weights)[order] * (atoms - m.mean()) ** 2))  # bootstrap sd
    assert ci.mean == pytest.approx(m.mean())
    assert abs(ci.low - exact_low) < 0.1 * spread and abs(ci.high - exact_high) < 0.1 * spread


def test_repeated_frames_of_a_route_do_not_narrow_the_route_interval_but_narrow_the_frame_one():
    """The issue's must-show: duplicated rows are no new evidence. Resampling routes, the interval stays the
    same (not narrower); resampling frames as if independent, it narrows."""
    gen = np.random.default_rng(4)
    values, routes = routed(gen.normal(size=6), 20, 0.2, gen)
    means = stats.route_means(values, routes)
    typical = min(means, key=lambda r: abs(means[r] - values.mean()))  # a route near the overall mean
    for which in ([typical], sorted(means)):  # one route's frames repeated; every route's
        more, more_routes = duplicate(values, routes, which)
        before = stats.route_bootstrap_ci([values], [routes], n_boot=4000, rng=6)
        after = stats.route_bootstrap_ci([more], [more_routes], n_boot=4000, rng=6)
        assert width(after) >= width(before)
        assert (after.low, after.high) == (before.low, before.high)  # the route means are the same
        assert after.mean == pytest.approx(before.mean)
        frames_before = stats.bootstrap_ci(values, n_boot=4000, rng=6, method="frames")
        frames_after = stats.bootstrap_ci(more, n_boot=4000, rng=6, method="frames")
        assert width(frames_after) < width(frames_before)  # the frame bootstrap counts them as new
    assert width(frames_after) / width(frames_before) == pytest.approx(1 / math.sqrt(2), abs=0.05)
    # and the frame interval is far too narrow: the route interval is several times wider
    assert width(before) > 3 * width(frames_before)
    # with seeds resampled too (>= 3 seeds)
    seeds = [routed(gen.normal(size=6), 10, 0.2, gen) for _ in range(3)]
    before = stats.route_bootstrap_ci([v for v, _ in seeds], [r for _, r in seeds], n_boot=2000, rng=7)
    doubled = [duplicate(v, r, [typical]) for v, r in seeds]
    after = stats.route_bootstrap_ci([v for v, _ in doubled], [r for _, r in doubled], n_boot=2000, rng=7)
    assert before.method == "seeds+routes" and (after.low, after.high) == (before.low, before.high)


def test_many_seeds_resample_seeds_and_routes():
    # x[s, r] = seed effect + route effect + noise: the crossed bootstrap's variance is about
    # var(seed means) / S + var(route means) / R (slightly more: it counts the noise twice)
    gen = np.random.default_rng(10)
    route_effects = gen.normal(0.0, 1.0, 12)
    seeds = [routed(route_effects, 8, 0.1, gen, shift=gen.normal(0.0, 2.0)) for _ in range(40)]
    values, routes = [v for v, _ in seeds], [r for _, r in seeds]
    ci = stats.route_bootstrap_ci(values, routes, rng=5)
    x = np.array([list(stats.route_means(v, r).values()) for v, r in seeds])  # (seeds, routes)
    se = math.sqrt(x.mean(1).var() / x.shape[0] + x.mean(0).var() / x.shape[1])
    assert ci.method == "seeds+routes" and ci.mean == pytest.approx(x.mean())
    assert abs(width(ci) / (2 * Z975 * se) - 1) < 0.15
    fixed = stats.route_bootstrap_ci(values, routes, rng=5, resample_seeds=False)
    assert fixed.method == "routes" and width(fixed) < 0.7 * width(ci)


def test_the_levels_resampled_switch_at_three_seeds_and_two_routes():
    gen = np.random.default_rng(12)
    seeds = [routed(gen.normal(size=3), 4, 0.1, gen) for _ in range(3)]
    values, routes = [v for v, _ in seeds], [r for _, r in seeds]
    assert stats.route_bootstrap_ci(values[:2], routes[:2], n_boot=100).method == "routes"
    assert stats.route_bootstrap_ci(values, routes, n_boot=100).method == "seeds+routes"
    one_route = [np.full(v.size, "r00") for v in values]
    assert stats.route_bootstrap_ci(values, one_route, n_boot=100).method == "seeds"
    with pytest.raises(ValueError, match="1 route.* nothing to resample"):
        stats.route_bootstrap_ci(values[:2], one_route[:2], n_boot=100)
    assert stats.cell_interval([0.5, 0.6], values[:2], n_boot=100, per_seed_routes=one_route[:2]) is None
    with pytest.raises(ValueError, match="seed 1: expected at least one value"):
        stats.route_bootstrap_ci([values[0], []], [routes[0], []])


def test_route_ids_missing_or_misaligned_are_named():
    x = [0.1, 0.2, 0.3, 0.4]
    with pytest.raises(ValueError, match="cell_interval: per_seed_routes is required"):
        stats.cell_interval([0.1, 0.2], [x, x])
    with pytest.raises(ValueError, match=r"per_seed_routes must give the route ids of every seed's values "
                                         r"\(2 seeds, got 1\)"):  # fmt: skip
        stats.route_bootstrap_ci([x, x], [["a", "a", "b", "b"]])
    with pytest.raises(ValueError, match=r"seed 1: routes must give one route id per value: got \(3,\)"):
        stats.route_bootstrap_ci([x, x], [["a", "a", "b", "b"], ["a", "b", "b"]])
    with pytest.raises(ValueError, match="paired_test: routes is required"):
        stats.paired_test(x, x, routes=None)
    with pytest.raises(TypeError, match="routes"):
        stats.paired_test(x, x)
    with pytest.raises(ValueError, match=r"paired_test: routes must give one route id per value"):
        stats.paired_test(x, x, routes=["a", "b"])


def test_cell_interval_picks_the_resampling_level():
    gen = np.random.default_rng(13)
    (a, routes), (b, _) = routed(gen.normal(size=4), 5, 0.1, gen), routed(gen.normal(size=4), 5, 0.1, gen)
    assert stats.cell_interval([0.5, 0.6], None, n_boot=100) is None  # two seeds, no frames: no interval
    by_seeds = stats.cell_interval([0.5, 0.6, 0.7], None, n_boot=100, rng=1)
    assert by_seeds == stats.bootstrap_ci([0.5, 0.6, 0.7], n_boot=100, rng=1)
    by_routes = stats.cell_interval([0.5, 0.6], [a, b], n_boot=100, rng=1, per_seed_routes=[routes, routes])
    assert by_routes == stats.route_bootstrap_ci([a, b], [routes, routes], n_boot=100, rng=1)


def test_route_resampling_is_deterministic_given_a_seed():
    gen = np.random.default_rng(14)
    seeds = [routed(gen.normal(size=12), 3, 0.1, gen) for _ in range(3)]  # enough routes for distinct draws
    for n in (2, 3):  # scipy's path (seeds fixed) and the two-level one
        args = ([v for v, _ in seeds[:n]], [r for _, r in seeds[:n]])

        def ci(rng, args=args):
            return stats.route_bootstrap_ci(*args, n_boot=500, rng=rng)

        assert ci(3) == ci(3) and ci(3) != ci(4) and ci(None) == ci(0)


# ---------------------------------------------------------------------------------------- paired test
def flip_p(route_diffs) -> float:
    """The exact two-sided sign-flip p of the mean of ``route_diffs``: all 2^R sign vectors enumerated."""
    d = np.asarray(route_diffs, dtype=float)
    flips = np.array(list(itertools.product([1.0, -1.0], repeat=d.size)))
    return float(np.mean(np.abs(flips @ d) >= abs(d.sum()) * (1 - 1e-12)))


def test_identical_arrays_give_p_one():
    a, routes = routed(np.arange(6.0), 5, 0.1, np.random.default_rng(1))
    r = stats.paired_test(a, a.copy(), n_perm=2000, routes=routes)
    assert r.p_value == 1.0 and r.mean_diff == 0.0 and r.n_pairs == 30 and r.n_routes == 6
    assert r.exact and r.n_perm == 2**6


def test_clearly_shifted_pair_gives_the_smallest_p_routes_allow():
    gen = np.random.default_rng(2)
    b, routes = routed(gen.normal(size=8), 5, 0.1, gen)
    a = b + 1.0 + 0.1 * gen.random(b.size)  # every difference positive
    exact = stats.paired_test(a, b, n_perm=5000, routes=routes)
    assert exact.exact and exact.p_value == pytest.approx(2 / 2**8)  # the observed signs and their mirror
    assert exact.mean_diff == pytest.approx(np.mean(a - b)) and exact.n_routes == 8
    drawn = stats.paired_test(a, b, n_perm=100, routes=routes)  # fewer flips than the 256 patterns
    # two-sided: twice the one-sided (1 + draws as extreme) / 101, so never 0 (here some draws hit the pattern)
    assert not drawn.exact and drawn.n_perm == 100 and 2 / 101 <= drawn.p_value < 0.1
    one = stats.paired_test(a, b, routes=["r"] * a.size)  # one route: its sign and the mirror
    assert one.p_value == 1.0 and one.n_routes == 1


def test_permutation_p_matches_exact_enumeration_over_routes():
    gen = np.random.default_rng(3)
    route_diffs = np.array([0.9, -0.4, 1.3, 0.2, -0.7, 1.1, 0.5, -0.1])
    sizes = [3, 7, 2, 5, 4, 6, 1, 8]
    routes = np.concatenate([[f"r{i}"] * n for i, n in enumerate(sizes)])
    centred = [z - z.mean() for z in (gen.normal(size=n) for n in sizes)]  # frame noise, 0 per route
    frames = np.repeat(route_diffs, sizes) + np.concatenate(centred)
    exact = flip_p(route_diffs)
    assert 0.05 < exact < 0.5  # a case where the test has something to decide
    r = stats.paired_test(frames, np.zeros_like(frames), n_perm=1000, routes=routes)
    assert r.exact and r.p_value == pytest.approx(exact) and r.route_diff == pytest.approx(route_diffs.mean())
    n_perm = 200  # < 2^8: random flips
    drawn = stats.paired_test(frames, np.zeros_like(frames), n_perm=n_perm, rng=3, routes=routes)
    assert not drawn.exact
    assert abs(drawn.p_value - exact) < 4 * math.sqrt(exact * (1 - exact) / n_perm) + 2 / (n_perm + 1)


def test_repeated_frames_of_a_route_do_not_change_the_test_but_shrink_a_frame_level_p():
    from scipy.stats import permutation_test

    gen = np.random.default_rng(4)
    b, routes = routed(gen.normal(size=7), 6, 0.1, gen)
    a = b + np.repeat([0.3, 0.2, -0.1, 0.25, 0.1, -0.05, 0.2], 6) + gen.normal(0.0, 0.05, b.size)
    more_a, more_routes = duplicate(a, routes, ["r00", "r03"])
    more_b, _ = duplicate(b, routes, ["r00", "r03"])
    before = stats.paired_test(a, b, routes=routes)
    after = stats.paired_test(more_a, more_b, routes=more_routes)
    assert (after.p_value, after.n_routes) == (before.p_value, 7)
    assert after.route_diff == pytest.approx(before.route_diff)
    assert after.n_pairs == before.n_pairs + 12
    assert before.p_value == pytest.approx(flip_p(list(stats.route_means(a - b, routes).values())))

    def frame_p(x, y):  # the frame-level sign flip the tables used before: frames as independent
        res = permutation_test((x - y,), lambda z, axis=-1: np.mean(z, axis=axis), vectorized=True,
                               permutation_type="samples", n_resamples=20_000, rng=0)  # fmt: skip
        return res.pvalue

    assert frame_p(a, b) < 0.01 < before.p_value  # frames: "significant"; 7 routes: not resolved
    assert frame_p(more_a, more_b) <= frame_p(a, b)


def test_paired_test_is_antisymmetric_and_drops_nan_pairs():
    gen = np.random.default_rng(4)
    a, routes = routed(gen.normal(size=5), 5, 0.5, gen)
    b = gen.normal(size=25)
    a[3], b[7] = math.nan, math.nan
    ab, ba = stats.paired_test(a, b, rng=1, routes=routes), stats.paired_test(b, a, rng=1, routes=routes)
    keep = ~(np.isnan(a) | np.isnan(b))
    assert ab.n_pairs == 23 and ab.p_value == ba.p_value and ab.n_routes == 5
    assert ab.mean_diff == pytest.approx(-ba.mean_diff) == pytest.approx(np.mean(a[keep] - b[keep]))
    per_route = stats.route_means((a - b)[keep], routes[keep])
    assert ab.route_diff == pytest.approx(np.mean(list(per_route.values())))
    assert stats.paired_test(a, b, n_perm=10, rng=1, routes=routes) == stats.paired_test(
        a, b, n_perm=10, rng=1, routes=routes
    )


def test_paired_test_refuses_bad_input():
    with pytest.raises(ValueError, match=r"same length|one length, got \(3,\) and \(2,\)"):
        stats.paired_test([1, 2, 3], [1, 2], routes=["a", "b", "c"])
    with pytest.raises(ValueError, match="no pair with finite values"):
        stats.paired_test([math.nan], [1.0], routes=["a"])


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

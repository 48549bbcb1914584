"""Statistics for the comparison tables: bootstrap intervals, a paired permutation test, Holm's correction.

The unit of resampling is the **test route**, not the test frame. Consecutive frames of one route share
the route's scene, weather and walk, so they are strongly correlated; a bootstrap or a permutation test
that treats them as independent counts every route many times over and gives intervals and p-values that
are far too small. Every function here that takes per-frame values also takes each frame's route id and
works on the per-route means (each route weighs the same, however many frames it has): repeating a
route's frames changes nothing.

scipy does the resampling where it has it: :func:`scipy.stats.bootstrap` (percentile intervals) and
:func:`scipy.stats.permutation_test` (the sign-flip test, exact when all sign patterns fit in ``n_perm``).
scipy has no two-level (seeds × routes) bootstrap and no Holm correction (``false_discovery_control`` is
Benjamini-Hochberg), so those two are here, short. Every function takes ``rng`` (a
``numpy.random.Generator``, an int seed, or ``None`` for seed 0), so a table computed twice from the same
results is the same table.

- :func:`bootstrap_ci`: percentile bootstrap of a mean of independent values (one metric per seed).
- :func:`route_bootstrap_ci`: a cell's interval from per-frame values: test routes resampled (drawn once
  per replicate, shared by the cell's seeds: every seed is tested on the same routes), and the seeds too
  when there are >= 3 of them.
- :func:`cell_interval`: picks between them the way the tables do.
- :func:`paired_test`: two-sided paired sign-flip permutation test over routes of the per-route mean
  differences.
- :func:`holm`: Holm-Bonferroni step-down adjusted p-values.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RngLike = np.random.Generator | int | None

MIN_SEEDS_TO_RESAMPLE = 3  # with fewer seeds a seed-level bootstrap has too few distinct resamples
MIN_ROUTES_TO_RESAMPLE = 2  # one route cannot be resampled: its interval would be a point
_MAX_BLOCK = 2_000_000  # elements per resampling block of the two-level bootstrap: ~16 MB whatever n_boot


@dataclass(frozen=True)
class Interval:
    """A bootstrap confidence interval for a mean.

    ``method`` says what was resampled: ``"seeds"``, ``"routes"`` or ``"seeds+routes"`` (``"frames"``
    only when a caller labels :func:`bootstrap_ci` of per-frame values so; the tables never do).
    """

    low: float
    high: float
    mean: float
    level: float
    method: str


@dataclass(frozen=True)
class PairedResult:
    """Outcome of :func:`paired_test`.

    ``mean_diff`` is mean(a - b) over the ``n_pairs`` finite pairs (frames); ``route_diff`` the tested
    statistic, the mean over the ``n_routes`` routes of each route's mean difference (the two agree when
    every route has as many pairs). ``n_perm`` is the number of sign patterns the p-value counts: all
    ``2**n_routes`` of them when ``exact``, else the random ones drawn.
    """

    mean_diff: float
    p_value: float
    n_pairs: int
    n_perm: int
    n_routes: int = 0
    route_diff: float = float("nan")
    exact: bool = False


def as_rng(rng: RngLike) -> np.random.Generator:
    """A Generator from a Generator, an int seed, or None (seed 0: deterministic by default)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(0 if rng is None else rng)


def _as_sample(values, what: str) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"{what}: expected a 1-D sequence of numbers, got shape {x.shape}")
    if x.size == 0:
        raise ValueError(f"{what}: expected at least one value, got none")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what}: expected finite values, got {int(np.sum(~np.isfinite(x)))} NaN/inf")
    return x


def _as_routes(routes, n: int, what: str) -> np.ndarray:
    """Route ids as an array of strings, one per value; a clear error when absent or misaligned."""
    if routes is None:
        raise ValueError(
            f"{what}: routes is required (the test route of every value: frames of one route are "
            "correlated, so the route is the unit resampled)"
        )
    r = np.asarray(routes)
    if r.ndim != 1 or r.size != n:
        raise ValueError(f"{what}: routes must give one route id per value: got {r.shape} for {n} values")
    return r.astype(str)


def _check_level(level: float, n_boot: int) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")


def _percentiles(means: np.ndarray, level: float) -> tuple[float, float]:
    low, high = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(low), float(high)


def _scipy_percentile(data: tuple, statistic, n_boot: int, level: float, gen, paired: bool = False):
    from scipy.stats import bootstrap

    ci = bootstrap(
        data, statistic, n_resamples=n_boot, confidence_level=level, method="percentile",
        paired=paired, vectorized=True, rng=gen,
    ).confidence_interval  # fmt: skip
    return float(ci.low), float(ci.high)


def bootstrap_ci(
    values: Sequence[float],
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
    method: str = "seeds",
) -> Interval:
    """Percentile bootstrap interval of the mean of ``values`` (:func:`scipy.stats.bootstrap`).

    ``values`` are independent observations (one metric per seed): they are resampled with replacement
    ``n_boot`` times; the interval is the (1 - level)/2 and (1 + level)/2 quantiles of the resample means.
    ``method`` only labels what the values are. One value gives the point interval [value, value].
    """
    _check_level(level, n_boot)
    x = _as_sample(values, "bootstrap_ci")
    if x.size == 1:
        return Interval(float(x[0]), float(x[0]), float(x[0]), level, method)
    low, high = _scipy_percentile((x,), np.mean, n_boot, level, as_rng(rng))
    return Interval(low, high, float(x.mean()), level, method)


def route_means(values: Sequence[float], routes: Sequence) -> dict[str, float]:
    """``{route: mean of its finite values}``, sorted by route id (a route without one is left out)."""
    x = np.asarray(values, dtype=np.float64)
    r = _as_routes(routes, x.size, "route_means")
    keep = np.isfinite(x)
    names, inverse = np.unique(r[keep], return_inverse=True)
    sums = np.bincount(inverse, weights=x[keep], minlength=names.size)
    counts = np.bincount(inverse, minlength=names.size)
    return {str(name): float(total / count) for name, total, count in zip(names, sums, counts)}


def _route_matrix(per_seed_values, per_seed_routes, what: str) -> np.ndarray:
    """(seeds × routes) route means, NaN where a seed has no frame of a route (routes: union, sorted)."""
    if len(per_seed_values) == 0:
        raise ValueError(f"{what}: expected at least one seed, got none")
    if per_seed_routes is None or len(per_seed_routes) != len(per_seed_values):
        got = "none" if per_seed_routes is None else len(per_seed_routes)
        raise ValueError(
            f"{what}: per_seed_routes must give the route ids of every seed's values "
            f"({len(per_seed_values)} seeds, got {got})"
        )
    means = []
    for s, (values, routes) in enumerate(zip(per_seed_values, per_seed_routes)):
        x = _as_sample(values, f"{what}: seed {s}")
        means.append(route_means(x, _as_routes(routes, x.size, f"{what}: seed {s}")))
    names = sorted(set().union(*means))
    return np.array([[m.get(name, np.nan) for name in names] for m in means])


def _nanmean(x: np.ndarray, axis: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a seed without any drawn route: left out
        return np.nanmean(x, axis=axis)


def route_bootstrap_ci(
    per_seed_values: Sequence[Sequence[float]],
    per_seed_routes: Sequence[Sequence],
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
    resample_seeds: bool | None = None,
) -> Interval:
    """Percentile bootstrap of a cell's mean from per-frame values, resampling test routes.

    ``per_seed_values[s][i]`` is frame i's value for seed s and ``per_seed_routes[s][i]`` its route. Each
    seed's frames are first reduced to route means m[s, r] (every route weighs the same: repeated frames
    of a route add no weight); the estimate is the mean over seeds of each seed's mean over its routes.
    One replicate:

    1. draws R routes with replacement from the R routes, once for all seeds (every seed is tested on the
       same routes, and a hard route is hard for every seed: drawing routes independently per seed would
       average the route effect away and understate it),
    2. with ``resample_seeds``, draws S seeds with replacement from the S seeds (else each seed once),
    3. averages the drawn route means of every drawn seed.

    ``resample_seeds=None`` resamples seeds only when there are at least ``MIN_SEEDS_TO_RESAMPLE`` (3).
    With seeds held fixed this is :func:`scipy.stats.bootstrap` (paired over the routes: each route
    carries its S route means). With seeds resampled too (scipy has no two-level bootstrap) the two
    levels are drawn here, independently; like every such crossed bootstrap it counts the frame noise of a
    (seed, route) pair more than once, so the interval is slightly conservative. Fewer than
    ``MIN_ROUTES_TO_RESAMPLE`` routes: seeds alone are resampled, or ``ValueError`` when they are not.
    """
    _check_level(level, n_boot)
    what = "route_bootstrap_ci"
    m = _route_matrix(per_seed_values, per_seed_routes, what)
    n_seeds, n_routes = m.shape
    if resample_seeds is None:
        resample_seeds = n_seeds >= MIN_SEEDS_TO_RESAMPLE
    resample_routes = n_routes >= MIN_ROUTES_TO_RESAMPLE
    if not resample_routes and not resample_seeds:
        raise ValueError(
            f"{what}: {n_routes} route(s) and seeds held fixed: nothing to resample "
            f"(needs >= {MIN_ROUTES_TO_RESAMPLE} routes or >= {MIN_SEEDS_TO_RESAMPLE} seeds)"
        )
    estimate = float(np.mean(_nanmean(m, axis=1)))
    gen = as_rng(rng)
    if not resample_seeds:

        def statistic(*columns, axis=-1):  # columns: one per seed, its route means along ``axis``
            return _nanmean(np.stack([_nanmean(c, axis=axis) for c in columns]), axis=0)

        low, high = _scipy_percentile(tuple(m), statistic, n_boot, level, gen, paired=True)
        return Interval(low, high, estimate, level, "routes")
    present = np.isfinite(m)
    filled = np.where(present, m, 0.0)
    out = np.empty(n_boot)
    block = max(1, _MAX_BLOCK // (n_routes + n_seeds * 2))
    for start in range(0, n_boot, block):
        rows = min(n_boot, start + block) - start
        if resample_routes:  # how often each route is drawn in each replicate
            drawn = gen.multinomial(n_routes, np.full(n_routes, 1.0 / n_routes), size=rows).astype(float)
        else:
            drawn = np.ones((rows, n_routes))
        with np.errstate(invalid="ignore", divide="ignore"):
            seed_means = (drawn @ filled.T) / (drawn @ present.T)  # (rows, seeds): NaN = no drawn route
        picks = gen.multinomial(n_seeds, np.full(n_seeds, 1.0 / n_seeds), size=rows).astype(float)
        valid = np.isfinite(seed_means)
        picks = np.where(valid, picks, 0.0)
        out[start : start + rows] = (picks * np.where(valid, seed_means, 0.0)).sum(1) / picks.sum(1)
    low, high = _percentiles(out[np.isfinite(out)], level)
    return Interval(low, high, estimate, level, "seeds+routes" if resample_routes else "seeds")


def cell_interval(
    seed_values: Sequence[float],
    per_seed_frame_values: Sequence[Sequence[float]] | None = None,
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
    *,
    per_seed_routes: Sequence[Sequence] | None = None,
) -> Interval | None:
    """The interval a table cell reports.

    With per-frame values for every seed (and ``per_seed_routes``, each frame's route): routes resampled
    (:func:`route_bootstrap_ci`), with the seeds too when there are >= 3 of them. A single test route
    cannot be resampled: then the seed values are, when there are >= 3, else there is no interval.
    Without per-frame values: :func:`bootstrap_ci` over the seed values when there are >= 3 seeds, else
    ``None`` (two values cannot carry an interval).
    """
    if per_seed_frame_values:
        if per_seed_routes is None:
            raise ValueError(
                "cell_interval: per_seed_routes is required with per_seed_frame_values "
                "(the route of every frame: the route is the unit resampled)"
            )
        m = _route_matrix(per_seed_frame_values, per_seed_routes, "cell_interval")
        if m.shape[1] >= MIN_ROUTES_TO_RESAMPLE or len(per_seed_frame_values) >= MIN_SEEDS_TO_RESAMPLE:
            return route_bootstrap_ci(per_seed_frame_values, per_seed_routes, n_boot, level, rng)
        return None
    if len(seed_values) >= MIN_SEEDS_TO_RESAMPLE:
        return bootstrap_ci(seed_values, n_boot, level, rng, method="seeds")
    return None


def paired_test(
    a: Sequence[float],
    b: Sequence[float],
    n_perm: int = 10_000,
    rng: RngLike = None,
    *,
    routes: Sequence,
) -> PairedResult:
    """Two-sided paired sign-flip permutation test over test routes (:func:`scipy.stats.permutation_test`).

    ``a[i]`` and ``b[i]`` are the same test frame under two models and ``routes[i]`` its route; pairs
    where either is NaN are left out. The differences a - b are averaged per route; under the null (the
    two models are exchangeable on every route) the sign of each route's mean difference is, so the test
    flips whole routes, not frames. The statistic is the mean over routes of the route differences. With
    ``2**n_routes <= n_perm`` every sign pattern is counted once (exact); else ``n_perm`` random ones,
    and the observed one counts too, so p is never 0. The two-sided p doubles the smaller one-sided one
    (the sign-flip null is symmetric: p = P(|null| >= |observed|)). The smallest p R routes can give is
    2 / 2**R: 0.0625 with 5 routes. Route differences within rounding error of 0 (1e-12 of the mean
    |difference|) count as 0, so two equal rows give p = 1. For a cell with several seeds, pass per-frame
    values already averaged over its seeds.
    """
    if n_perm < 1:
        raise ValueError(f"n_perm must be at least 1, got {n_perm}")
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(
            f"paired_test: expected two 1-D arrays of the same length, got {x.shape} and {y.shape}"
        )
    r = _as_routes(routes, x.size, "paired_test")
    keep = np.isfinite(x) & np.isfinite(y)
    d = (x - y)[keep]
    n = d.size
    if n == 0:
        raise ValueError("paired_test: no pair with finite values in both arrays")
    per_route = np.array(list(route_means(d, r[keep]).values()))
    per_route[np.abs(per_route) <= 1e-12 * np.abs(d).mean()] = 0.0
    n_routes = per_route.size
    route_diff = float(per_route.mean())
    if n_routes == 1:  # two sign patterns, the observed one and its mirror: both as extreme
        return PairedResult(float(d.mean()), 1.0, n, 2, 1, route_diff, True)
    from scipy.stats import permutation_test

    exact = 2**n_routes <= n_perm
    res = permutation_test(
        (per_route,), lambda z, axis=-1: np.mean(z, axis=axis), permutation_type="samples",
        vectorized=True, n_resamples=n_perm, alternative="two-sided", rng=as_rng(rng),
    )  # fmt: skip
    count = len(res.null_distribution)
    return PairedResult(float(d.mean()), float(res.pvalue), n, count, n_routes, route_diff, exact)


def holm(pvalues: Sequence[float], alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Holm-Bonferroni step-down: (adjusted p-values, reject flags), in the input order.

    With the m finite p-values sorted ascending, p_(i) is adjusted to max over j <= i of
    min(1, (m - j + 1) p_(j)); a hypothesis is rejected when its adjusted p <= alpha. This controls the
    family-wise error rate at alpha. NaN p-values (comparisons that could not be made) are not part of
    the family: they stay NaN and are never rejected. (scipy has Benjamini-Hochberg,
    ``scipy.stats.false_discovery_control``, but not Holm.)
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    p = np.asarray(pvalues, dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"holm: expected a 1-D sequence of p-values, got shape {p.shape}")
    finite = np.isfinite(p)
    if np.any((p[finite] < 0) | (p[finite] > 1)):
        raise ValueError(f"holm: p-values must lie in [0, 1], got {p[finite].tolist()}")
    adjusted = np.full(p.shape, np.nan)
    idx = np.flatnonzero(finite)
    m = idx.size
    if m:
        order = idx[np.argsort(p[idx], kind="stable")]
        scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
        adjusted[order] = np.maximum.accumulate(scaled)
    reject = np.zeros(p.shape, dtype=bool)
    reject[finite] = adjusted[finite] <= alpha
    return adjusted, reject

"""Statistics for the comparison tables: bootstrap intervals, a paired permutation test, Holm's correction.

numpy only. Every function takes ``rng`` (a ``numpy.random.Generator``, an int seed, or ``None`` for
seed 0), so a table computed twice from the same results is the same table.

- :func:`bootstrap_ci`: percentile bootstrap of a mean (over seeds, or over test frames).
- :func:`hierarchical_bootstrap_ci`: two-level bootstrap for a cell with several seeds, each with its
  own per-frame values: seeds are resampled, then frames within each drawn seed.
- :func:`cell_interval`: picks between them the way the tables do (seeds when there are >= 3 of them,
  frames when there are fewer, both when both exist).
- :func:`paired_test`: two-sided paired sign-flip permutation test on per-frame differences.
- :func:`holm`: Holm-Bonferroni step-down adjusted p-values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

RngLike = Union[np.random.Generator, int, None]

MIN_SEEDS_TO_RESAMPLE = 3  # with fewer seeds a seed-level bootstrap has too few distinct resamples
_MAX_BLOCK = 2_000_000  # elements per resampling block: bounds memory at ~16 MB whatever n_boot is


@dataclass(frozen=True)
class Interval:
    """A bootstrap confidence interval for a mean.

    ``method`` says what was resampled: ``"seeds"``, ``"frames"`` or ``"seeds+frames"``.
    """

    low: float
    high: float
    mean: float
    level: float
    method: str


@dataclass(frozen=True)
class PairedResult:
    """Outcome of :func:`paired_test`: ``mean_diff`` is mean(a - b) over the ``n_pairs`` finite pairs."""

    mean_diff: float
    p_value: float
    n_pairs: int
    n_perm: int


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


def _check_level(level: float, n_boot: int) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")


def resample_means(x: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` means of resamples of ``x`` with replacement (each of size len(x)), in blocks."""
    n = x.size
    out = np.empty(count)
    block = max(1, _MAX_BLOCK // n)
    for start in range(0, count, block):
        stop = min(count, start + block)
        idx = rng.integers(0, n, size=(stop - start, n), dtype=np.int32)
        out[start:stop] = x[idx].mean(axis=1)
    return out


def _percentiles(means: np.ndarray, level: float) -> tuple[float, float]:
    low, high = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(low), float(high)


def bootstrap_ci(
    values: Sequence[float],
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
    method: str = "seeds",
) -> Interval:
    """Percentile bootstrap interval of the mean of ``values``.

    ``values`` are resampled with replacement ``n_boot`` times; the interval is the (1 - level)/2 and
    (1 + level)/2 quantiles of the resample means. ``method`` only labels what the values are
    (``"seeds"``: one metric per seed; ``"frames"``: one value per test frame).
    """
    _check_level(level, n_boot)
    x = _as_sample(values, "bootstrap_ci")
    low, high = _percentiles(resample_means(x, n_boot, as_rng(rng)), level)
    return Interval(low, high, float(x.mean()), level, method)


def hierarchical_bootstrap_ci(
    per_seed_frame_values: Sequence[Sequence[float]],
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
    resample_seeds: bool | None = None,
) -> Interval:
    """Two-level percentile bootstrap of a cell's mean over seeds of per-frame means.

    The estimate is the mean over seeds of each seed's mean over its test frames (every seed weighs the
    same). One bootstrap replicate:

    1. draws S seeds with replacement from the S seeds (``resample_seeds``; otherwise each seed once),
    2. for every drawn seed, draws that seed's n_s frames with replacement from its own frames
       (independently each time a seed is drawn), and takes their mean,
    3. averages the S resampled seed means.

    ``resample_seeds=None`` resamples seeds only when there are at least ``MIN_SEEDS_TO_RESAMPLE`` (3):
    with one or two seeds the interval is over test frames alone (seeds held fixed). Resampling both
    levels counts the frame noise slightly twice (it is already in the spread of the seed means), so the
    interval is conservative by about frame variance / (n_frames x S): negligible with many frames.
    With a single seed and seeds held fixed this is exactly :func:`bootstrap_ci` over its frames.
    """
    _check_level(level, n_boot)
    if len(per_seed_frame_values) == 0:
        raise ValueError("hierarchical_bootstrap_ci: expected at least one seed, got none")
    seeds = [
        _as_sample(v, f"hierarchical_bootstrap_ci: seed {i}") for i, v in enumerate(per_seed_frame_values)
    ]
    n_seeds = len(seeds)
    if resample_seeds is None:
        resample_seeds = n_seeds >= MIN_SEEDS_TO_RESAMPLE
    gen = as_rng(rng)
    estimate = float(np.mean([x.mean() for x in seeds]))
    if not resample_seeds:
        total = np.zeros(n_boot)
        for x in seeds:
            total += resample_means(x, n_boot, gen)
        low, high = _percentiles(total / n_seeds, level)
        return Interval(low, high, estimate, level, "frames")
    picks = gen.integers(0, n_seeds, size=(n_boot, n_seeds))  # which seed fills each slot of a replicate
    slot_means = np.empty((n_boot, n_seeds))
    for s, x in enumerate(seeds):
        where = picks == s
        slot_means[where] = resample_means(x, int(where.sum()), gen)
    low, high = _percentiles(slot_means.mean(axis=1), level)
    return Interval(low, high, estimate, level, "seeds+frames")


def cell_interval(
    seed_values: Sequence[float],
    per_seed_frame_values: Sequence[Sequence[float]] | None = None,
    n_boot: int = 10_000,
    level: float = 0.95,
    rng: RngLike = None,
) -> Interval | None:
    """The interval a table cell reports.

    With per-frame values for every seed: :func:`hierarchical_bootstrap_ci` (seeds and frames when there
    are >= 3 seeds, frames alone when fewer). Without them: :func:`bootstrap_ci` over the seed values
    when there are >= 3 seeds, else ``None`` (two values cannot carry an interval).
    """
    if per_seed_frame_values:
        return hierarchical_bootstrap_ci(per_seed_frame_values, n_boot, level, rng)
    if len(seed_values) >= MIN_SEEDS_TO_RESAMPLE:
        return bootstrap_ci(seed_values, n_boot, level, rng, method="seeds")
    return None


def paired_test(
    a: Sequence[float], b: Sequence[float], n_perm: int = 10_000, rng: RngLike = None
) -> PairedResult:
    """Two-sided paired sign-flip permutation test of mean(a - b) = 0.

    ``a[i]`` and ``b[i]`` are the same test frame under two models; pairs where either is NaN are left
    out. Under the null the sign of each difference is exchangeable, so each of ``n_perm`` random
    sign-flip vectors gives a null value of |sum(d)|; the p-value is (1 + #{null >= observed}) /
    (n_perm + 1), never 0 (the observed flip counts as one of the permutations). For a cell with several
    seeds, pass per-frame values already averaged over its seeds.
    """
    if n_perm < 1:
        raise ValueError(f"n_perm must be at least 1, got {n_perm}")
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(
            f"paired_test: expected two 1-D arrays of the same length, got {x.shape} and {y.shape}"
        )
    keep = np.isfinite(x) & np.isfinite(y)
    d = (x - y)[keep]
    n = d.size
    if n == 0:
        raise ValueError("paired_test: no pair with finite values in both arrays")
    gen = as_rng(rng)
    observed = abs(d.sum())
    tolerance = 1e-10 * np.abs(d).sum()  # equal sums reached in another order must count as ties
    hits = 0
    n_bytes = (n + 7) // 8
    block = max(1, _MAX_BLOCK // (8 * n_bytes))
    for start in range(0, n_perm, block):
        rows = min(n_perm, start + block) - start
        # 8 fair coin flips per random byte; flipped = 1 means the difference's sign is negated
        flipped = np.unpackbits(gen.integers(0, 256, size=(rows, n_bytes), dtype=np.uint8), axis=1)[:, :n]
        null = np.abs(d.sum() - 2.0 * (flipped.astype(np.float64) @ d))
        hits += int(np.count_nonzero(null >= observed - tolerance))
    return PairedResult(float(d.mean()), (hits + 1) / (n_perm + 1), n, n_perm)


def holm(pvalues: Sequence[float], alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Holm-Bonferroni step-down: (adjusted p-values, reject flags), in the input order.

    With the m finite p-values sorted ascending, p_(i) is adjusted to max over j <= i of
    min(1, (m - j + 1) p_(j)); a hypothesis is rejected when its adjusted p <= alpha. This controls the
    family-wise error rate at alpha. NaN p-values (comparisons that could not be made) are not part of
    the family: they stay NaN and are never rejected.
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

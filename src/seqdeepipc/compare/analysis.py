"""The statistics of a comparison (:mod:`seqdeepipc.compare.stats`): mean ± std per (model, K) over seeds,
bootstrap intervals per cell, and paired sign-flip tests of every row against the reference row, Holm-
corrected per metric. The unit resampled is the test route (each frame's route is the ``route`` column of
``test_frames.csv``, the first part of :attr:`FrameTable.keys`): frames of one route are correlated."""

from __future__ import annotations

import math
import statistics
import zlib
from dataclasses import dataclass, field

import numpy as np

from seqdeepipc.compare import stats
from seqdeepipc.compare.cells import parse_reference
from seqdeepipc.compare.collect import FRAME_CSV, FrameTable
from seqdeepipc.compare.columns import EXTRA, FRAME_MEAN_METRICS, TABLE3
from seqdeepipc.nets.registry import display_name, table_order

SIGNIFICANT = "†"


def summarize(results: list[dict], columns=TABLE3 + EXTRA) -> list[dict]:
    """Rows (model, K) with mean, std (sample, over seeds) and n for each column; None where absent."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in results:
        groups.setdefault((r["model"], int(r["seq"])), []).append(r)
    rows = []
    for (model, k), runs in sorted(groups.items(), key=lambda item: (table_order(item[0][0]), item[0][1])):
        row = {"model": model, "seq": k, "seeds": sorted(int(r["seed"]) for r in runs)}
        for col in columns:
            values = [r["metrics"][f"test/{col.key}"] for r in runs if f"test/{col.key}" in r["metrics"]]
            values = [v for v in values if not math.isnan(v)]
            row[col.key] = (
                None
                if not values
                else {
                    "mean": statistics.fmean(values),
                    "std": statistics.stdev(values) if len(values) > 1 else 0.0,
                    "n": len(values),
                }
            )
        rows.append(row)
    return rows


@dataclass
class Comparison:
    """One row against the reference in one metric (difference = row - reference, over paired frames;
    the test is over the ``n_routes`` routes those frames come from)."""

    n_pairs: int = 0
    n_routes: int = 0
    mean_diff: float = math.nan
    p_value: float = math.nan
    p_adjusted: float = math.nan
    significant: bool = False
    family_size: int = 0
    note: str = ""


@dataclass
class Analysis:
    """Intervals and reference comparisons of every (model, K, metric) cell, with notes for the reader."""

    reference: tuple[str, int]
    level: float
    alpha: float
    n_boot: int
    n_perm: int
    intervals: dict[tuple[str, int, str], stats.Interval] = field(default_factory=dict)
    comparisons: dict[tuple[str, int, str], Comparison] = field(default_factory=dict)
    untested: dict[tuple[str, int, str], str] = field(default_factory=dict)  # cell -> why it has no test
    notes: list[str] = field(default_factory=list)
    tested: bool = False  # some comparison was made: the markers mean something

    def marker(self, model: str, k: int, metric: str) -> str:
        c = self.comparisons.get((model, k, metric))
        return f" {SIGNIFICANT}" if c is not None and c.significant else ""

    def is_reference(self, model: str, k: int) -> bool:
        return self.tested and (model, k) == self.reference


def _cell_rng(seed: int, *parts) -> np.random.Generator:
    """A generator per cell: a cell's numbers do not change when rows are added or removed."""
    return np.random.default_rng([int(seed), zlib.crc32("|".join(map(str, parts)).encode())])


def _seed_frames(frames, model: str, k: int, seeds: list[int], metric: str) -> list[FrameTable] | str:
    """The frame tables of a cell's seeds, or why they cannot be used."""
    absent = [s for s in seeds if (model, k, s) not in frames]
    if absent:
        return f"no {FRAME_CSV} for seed(s) {', '.join(map(str, absent))}"
    tables = [frames[(model, k, s)] for s in seeds]
    lacking = [s for s, t in zip(seeds, tables) if metric not in t.values]
    if lacking:
        return f"{FRAME_CSV} of seed(s) {', '.join(map(str, lacking))} has no column {metric}"
    return tables


def frame_routes(table: FrameTable) -> np.ndarray:
    """The route of every frame of a table (the ``route`` column of its ``test_frames.csv``)."""
    return np.array([route for route, _ in table.keys], dtype=str)


def seed_averaged(tables: list[FrameTable], metric: str) -> dict[tuple[str, str], float]:
    """Per-frame value averaged over seeds, on the frames every seed has (NaN if any seed's is NaN)."""
    maps = [dict(zip(t.keys, t.values[metric])) for t in tables]
    common = set(maps[0]).intersection(*maps[1:])
    return {key: float(np.mean([m[key] for m in maps])) for key in tables[0].keys if key in common}


def analyse(
    results: list[dict],
    frames: dict[tuple[str, int, int], FrameTable] | None,
    reference: str | tuple[str, int] | None = None,
    columns=TABLE3 + EXTRA,
    n_boot: int = 10_000,
    n_perm: int = 10_000,
    level: float = 0.95,
    alpha: float = 0.05,
    seed: int = 0,
) -> Analysis:
    """Bootstrap intervals per cell and Holm-corrected paired tests against ``reference`` per metric.

    With per-frame values both resample test routes (the intervals the seeds too, for cells with >= 3):
    see :func:`stats.route_bootstrap_ci` and :func:`stats.paired_test`. ``frames=None`` means the results
    carry no per-frame values (MLflow): intervals over seeds only, no tests. The Holm family is one
    metric: every row with a test against the reference in that column.
    """
    ref = parse_reference(reference)
    out = Analysis(ref, level, alpha, n_boot, n_perm)
    cells: dict[tuple[str, int], dict[int, dict]] = {}
    for r in results:
        cells.setdefault((r["model"], int(r["seq"])), {})[int(r["seed"])] = r["metrics"]
    if frames is None:
        out.notes.append(
            f"No significance markers: the results carry no per-frame test values (no {FRAME_CSV} "
            "with the results). Intervals in comparison.csv are over seeds, for cells with >= 3 seeds."
        )
    elif ref not in cells:
        out.notes.append(
            f"No significance markers: the reference {ref[0]} K={ref[1]} is not among the results "
            "(choose another with reference=model:K)."
        )
    unusable: dict[tuple[str, int], str] = {}
    for col in columns:
        metric = col.key
        averaged: dict[tuple[str, int], dict[tuple[str, str], float]] = {}
        for (model, k), by_seed in cells.items():
            seeds = sorted(by_seed)
            values = [by_seed[s][f"test/{metric}"] for s in seeds if f"test/{metric}" in by_seed[s]]
            values = [v for v in values if not math.isnan(v)]
            if not values:
                continue
            per_seed = routes = None
            if frames is None:
                out.untested[(model, k, metric)] = f"no per-frame values ({FRAME_CSV})"
            elif metric not in FRAME_MEAN_METRICS:
                out.untested[(model, k, metric)] = f"{metric} is not a mean of per-frame values"
            else:
                tables = _seed_frames(frames, model, k, seeds, metric)
                if isinstance(tables, str):
                    unusable.setdefault((model, k), tables)
                    out.untested[(model, k, metric)] = tables
                else:
                    finite = [np.isfinite(t.values[metric]) for t in tables]
                    per_seed = [t.values[metric][f] for t, f in zip(tables, finite)]
                    routes = [frame_routes(t)[f] for t, f in zip(tables, finite)]
                    per_seed = per_seed if all(v.size for v in per_seed) else None
                    averaged[(model, k)] = seed_averaged(tables, metric)
            interval = stats.cell_interval(
                values, per_seed, n_boot, level, _cell_rng(seed, "ci", metric, model, k),
                per_seed_routes=routes if per_seed else None,
            )  # fmt: skip
            if interval is not None:
                out.intervals[(model, k, metric)] = interval
        if ref in averaged:
            _compare_to_reference(out, averaged, metric, seed)
        elif frames is not None and metric in FRAME_MEAN_METRICS:
            if ref not in cells:
                why = "reference not among the results"
            elif (ref[0], ref[1], metric) in out.untested:
                why = f"reference has {out.untested[(ref[0], ref[1], metric)]}"
            else:
                why = f"reference has no {metric}"
            for model, k in averaged:
                out.untested[(model, k, metric)] = why
    if frames is not None and ref in cells:
        if not out.tested and ref in unusable:
            out.notes.append(
                f"No significance markers: the reference {ref[0]} K={ref[1]} has {unusable[ref]}."
            )
        rest = {cell: why for cell, why in unusable.items() if cell != ref}
        if rest:
            listed = "; ".join(f"{display_name(m)} K={k}: {why}" for (m, k), why in rest.items())
            out.notes.append(f"Not tested (no markers): {listed}.")
    few = sorted({c.n_routes for c in out.comparisons.values() if c.n_routes and 2 / 2**c.n_routes > alpha})
    if few:
        out.notes.append(
            f"Too few test routes for a marker: a paired test over {' or '.join(map(str, few))} route(s) "
            f"cannot reach p <= {alpha:g} (the smallest p over R routes is 2 / 2^R: "
            f"{2 / 2 ** few[-1]:.3g} with {few[-1]})."
        )
    return out


def _compare_to_reference(out: Analysis, averaged: dict, metric: str, seed: int) -> None:
    """Paired tests of every row against the reference in one metric, then Holm over that family."""
    ref_values = averaged[out.reference]
    tested = []
    for (model, k), values in averaged.items():
        if (model, k) == out.reference:
            continue
        common = [key for key in ref_values if key in values]
        a = np.array([values[key] for key in common])
        b = np.array([ref_values[key] for key in common])
        finite = np.isfinite(a) & np.isfinite(b)
        c = Comparison(n_pairs=int(finite.sum()))
        if c.n_pairs == 0:
            c.note = "no test frame in common with the reference"
        else:
            result = stats.paired_test(
                a, b, out.n_perm, _cell_rng(seed, "test", metric, model, k), routes=[r for r, _ in common]
            )
            c.mean_diff, c.p_value, c.n_routes = result.mean_diff, result.p_value, result.n_routes
            tested.append((model, k))
        out.comparisons[(model, k, metric)] = c
    if tested:
        adjusted, reject = stats.holm([out.comparisons[(m, k, metric)].p_value for m, k in tested], out.alpha)
        for (m, k), p_adj, rej in zip(tested, adjusted, reject):
            c = out.comparisons[(m, k, metric)]
            c.p_adjusted, c.significant, c.family_size = float(p_adj), bool(rej), len(tested)
        out.tested = True

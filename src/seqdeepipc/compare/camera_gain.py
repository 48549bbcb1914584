"""What the camera is worth: per (model, K), the blind policy's error minus the model's, with an interval.

The blind reference is the registry's model without a camera input (``ModelSpec.camera`` False, e.g.
``blind``) at the same K. The gain of a cell is the mean over the test frames both have of
``blind - model`` (each side averaged over its seeds first), so a positive gain is error the camera
removes. Its interval resamples test routes, not frames (consecutive frames of a route are not
independent): the percentile bootstrap of the mean of the per-route mean differences (``compare.stats``). Without
per-frame values (results from MLflow only) the gain is the difference of the seed means, with no
interval.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seqdeepipc.compare import stats
from seqdeepipc.compare.analysis import seed_averaged
from seqdeepipc.compare.collect import FrameTable
from seqdeepipc.nets.registry import display_name, get_spec, list_models, table_order

GAIN_METRICS = ("wp_mae", "ctrl_mae")  # the driving errors the camera should lower


@dataclass(frozen=True)
class Gain:
    """``blind - model`` in one metric; ``low``/``high`` the route-bootstrap interval (NaN: none)."""

    mean: float
    low: float = math.nan
    high: float = math.nan
    n_routes: int = 0
    n_frames: int = 0


def no_camera_models(models) -> list[str]:
    """The models among ``models`` that read no camera (registered models only)."""
    known = set(list_models())
    return [m for m in models if m in known and not get_spec(m).camera]


def _tables(frames, model: str, k: int, seeds, metric: str) -> list[FrameTable]:
    """The frame tables of a cell's seeds that have ``metric`` (none without per-frame values)."""
    found = [frames.get((model, k, s)) for s in seeds] if frames else []
    return [t for t in found if t is not None and metric in t.values]


def route_interval(diffs: dict[tuple[str, str], float], level: float, n_boot: int, seed: int) -> Gain:
    """Mean of the paired frame differences and the route bootstrap of the route means (``compare.stats``)."""
    routes = [route for route, _ in diffs]
    values = list(diffs.values())
    gain = float(np.mean(values))
    n_routes = len(set(routes))
    if n_routes < stats.MIN_ROUTES_TO_RESAMPLE:
        return Gain(gain, n_routes=n_routes, n_frames=len(diffs))
    ci = stats.route_bootstrap_ci([values], [routes], n_boot=n_boot, level=level, rng=seed)
    return Gain(gain, ci.low, ci.high, n_routes, len(diffs))


def frame_gain(
    model: list[FrameTable], reference: list[FrameTable], metric: str, level: float, n_boot: int, seed: int
) -> Gain | None:
    """``reference - model`` per shared frame (each side averaged over its tables, i.e. seeds, first) with
    the route bootstrap; None when no frame has a finite difference."""
    a, b = seed_averaged(model, metric), seed_averaged(reference, metric)
    diffs = {key: b[key] - a[key] for key in a if key in b and np.isfinite(b[key] - a[key])}
    return route_interval(diffs, level, n_boot, seed) if diffs else None


def camera_gains(
    results: list[dict],
    frames: dict[tuple[str, int, int], FrameTable] | None,
    metrics=GAIN_METRICS,
    level: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> dict[tuple[str, int, str], Gain]:
    """``{(model, K, metric): Gain}`` for every camera model with a blind run at the same K."""
    cells: dict[tuple[str, int], dict[int, dict]] = {}
    for r in results:
        cells.setdefault((r["model"], int(r["seq"])), {})[int(r["seed"])] = r["metrics"]
    no_camera = no_camera_models({m for m, _ in cells})
    out: dict[tuple[str, int, str], Gain] = {}
    for ref in no_camera:
        for (model, k), by_seed in cells.items():
            if model in no_camera or (ref, k) not in cells:
                continue
            for metric in metrics:
                ours = [v[f"test/{metric}"] for v in by_seed.values() if f"test/{metric}" in v]
                theirs = [v[f"test/{metric}"] for v in cells[(ref, k)].values() if f"test/{metric}" in v]
                if not ours or not theirs:
                    continue
                mine = _tables(frames, model, k, by_seed, metric)
                base = _tables(frames, ref, k, cells[(ref, k)], metric)
                gain = frame_gain(mine, base, metric, level, n_boot, seed) if mine and base else None
                out[(model, k, metric)] = gain or Gain(float(np.mean(theirs) - np.mean(ours)))
    return out


def markdown_gains(
    gains: dict[tuple[str, int, str], Gain],
    metrics=GAIN_METRICS,
    level: float = 0.95,
    reference: str = "no-camera error",
) -> str:
    """The camera-gain table (empty text when there is no blind run to compare with); ``reference`` names
    what the model's error is taken from."""
    if not gains:
        return ""
    rows = sorted({(m, k) for m, k, _ in gains}, key=lambda c: (table_order(c[0]), c[1]))
    lines = [
        f"\n## Camera gain ({reference} − model error; {level:.0%} interval over test routes)\n",
        "| Model | K | " + " | ".join(metrics) + " |",
        "|---|---:|" + "---:|" * len(metrics),
    ]
    for model, k in rows:
        cells = []
        for metric in metrics:
            g = gains.get((model, k, metric))
            if g is None:
                cells.append("–")
            elif math.isnan(g.low):
                cells.append(f"{g.mean:+.3f}")
            else:
                mark = " ✓" if g.low > 0 else (" ✗" if g.high < 0 else "")
                cells.append(f"{g.mean:+.3f} [{g.low:+.3f}, {g.high:+.3f}]{mark}")
        lines.append(f"| {display_name(model)} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + (
        "\n\n✓ the interval is above 0 (the camera helps), ✗ below 0; no mark: not resolved by these routes.\n"
    )


def write_gains_csv(gains: dict[tuple[str, int, str], Gain], path: Path) -> Path:
    """One row per (model, K, metric): gain, interval, routes and frames it rests on."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["model", "seq", "metric", "gain", "low", "high", "routes", "frames"])
        for (model, k, metric), g in sorted(gains.items(), key=lambda i: (table_order(i[0][0]), i[0][1:])):
            w.writerow([model, k, metric, g.mean, g.low, g.high, g.n_routes, g.n_frames])
    return path

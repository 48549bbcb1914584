"""Closed-loop metrics: one row per episode, their aggregate, and the closed-loop score.

The score of an episode is its route completion (percent) times its infraction penalty, the product
of one factor per infraction (``infractions.DEFAULT_PENALTIES``: a person hit costs x0.50, a vehicle
x0.60, a static obstacle x0.65, leaving the walkable area or the route x0.70), as CARLA's driving
score. A clean walk to the goal scores 100; a walk that stops half way scores 50; one that hits a
person half way scores 25. The aggregate score is the mean over episodes.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from seqdeepipc.closed_loop.episode import OUTCOMES, EpisodeResult
from seqdeepipc.closed_loop.infractions import KINDS, penalty_factor

EPISODE_COLUMNS = (
    "episode", "split", "route", "index", "repeat", "seed", "policy", "outcome", "success", "completion_pct",
    "score", "infraction_penalty", "route_length_m", "distance_m", "time_s", "steps", "mean_speed_mps",
    "mean_route_deviation_m", "max_route_deviation_m", "handover_s", "handover_m", "not_engaged_steps",
    *KINDS, "first_infraction",
)  # fmt: skip


def episode_score(completion_pct: float, penalty: float) -> float:
    """Route completion (0..100) x infraction penalty (0..1]."""
    return float(completion_pct) * float(penalty)


def episode_row(result: EpisodeResult, penalties: Mapping[str, float], episode: int = 0) -> dict[str, Any]:
    """The per-episode CSV row of ``result``."""
    counts = result.counts()
    penalty = penalty_factor(counts, dict(penalties))
    distance = result.distance_m
    trace = result.trace
    not_engaged = int((~trace["engaged"] & ~trace["handover"]).sum()) if result.steps else 0
    first = result.infractions[0] if result.infractions else None
    return {
        "episode": int(episode),
        "split": result.split,
        "route": result.scenario,
        "index": result.index,
        "repeat": result.repeat,
        "seed": result.seed,
        "policy": result.policy,
        "outcome": result.outcome,
        "success": int(result.success),
        "completion_pct": round(result.completion_pct, 4),
        "score": round(episode_score(result.completion_pct, penalty), 4),
        "infraction_penalty": round(penalty, 6),
        "route_length_m": round(result.route_length_m, 3),
        "distance_m": round(distance, 3),
        "time_s": round(result.time_s, 3),
        "steps": result.steps,
        "mean_speed_mps": round(distance / result.time_s, 4) if result.time_s > 0 else 0.0,
        "mean_route_deviation_m": round(float(result.deviation.mean()), 4),
        "max_route_deviation_m": round(float(result.deviation.max()), 4),
        "handover_s": round(result.handover_s, 3),
        "handover_m": round(result.handover_m, 3),
        "not_engaged_steps": not_engaged,
        **counts,
        "first_infraction": "" if first is None else f"{first.kind}@{first.time_s:.2f}s:{first.detail}",
    }


def per_100m(count: int, distance_m: float) -> float | None:
    """Infractions per 100 m walked; None when some happened over no distance at all."""
    if distance_m > 0:
        return 100.0 * count / distance_m
    return 0.0 if count == 0 else None


def aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The aggregate metrics of episode rows (see the module docstring for the score)."""
    if not rows:
        raise ValueError("aggregate: no episodes")
    n = len(rows)

    def mean(key: str) -> float:
        return float(np.mean([float(r[key]) for r in rows]))

    distance = float(sum(float(r["distance_m"]) for r in rows))
    time_s = float(sum(float(r["time_s"]) for r in rows))
    out: dict[str, Any] = {
        "episodes": n,
        "routes": len({(r["split"], r["route"]) for r in rows}),
        "score": mean("score"),
        "score_std": float(np.std([float(r["score"]) for r in rows])),
        "route_completion_pct": mean("completion_pct"),
        "success_rate_pct": 100.0 * mean("success"),
        "infraction_penalty": mean("infraction_penalty"),
        "distance_m": distance,
        "time_s": mean("time_s"),
        "mean_speed_mps": distance / time_s if time_s > 0 else 0.0,
        "mean_route_deviation_m": mean("mean_route_deviation_m"),
        "max_route_deviation_m": float(max(float(r["max_route_deviation_m"]) for r in rows)),
        "handover_s": mean("handover_s"),
        "infractions_per_100m": per_100m(sum(int(r[k]) for r in rows for k in KINDS), distance),
    }
    for kind in KINDS:
        out[f"{kind}_per_100m"] = per_100m(sum(int(r[kind]) for r in rows), distance)
    for outcome in OUTCOMES:
        out[f"outcome_{outcome}"] = sum(r["outcome"] == outcome for r in rows)
    return out


def write_csv(rows: Iterable[Mapping[str, Any]], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(EPISODE_COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in EPISODE_COLUMNS})
    return path


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return _json_safe(value.item())
    return value


def write_json(data: Mapping[str, Any], path: str | Path) -> Path:
    """Strict JSON (non-finite numbers become null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_safe(data), indent=2, allow_nan=False) + "\n")
    return path


def mlflow_metrics(summary: Mapping[str, Any], prefix: str = "closed_loop/") -> dict[str, float]:
    """The aggregate as MLflow metrics ``closed_loop/<metric>`` (undefined values left out)."""
    numbers = {k: float(v) for k, v in summary.items() if isinstance(v, (int, float))}
    return {f"{prefix}{k}": v for k, v in numbers.items() if math.isfinite(v)}

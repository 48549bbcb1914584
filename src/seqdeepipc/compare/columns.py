"""The columns of the comparison tables: Table 3's test metrics, the extra metrics, the closed-loop
scores (from :data:`seqdeepipc.training.metrics.METRICS`), and which metrics are means of per-frame values."""

from __future__ import annotations

from dataclasses import dataclass

from seqdeepipc.training.metrics import METRICS


@dataclass(frozen=True)
class Column:
    key: str  # metric name after "test/"
    title: str
    higher_is_better: bool


TABLE3 = tuple(Column(m.name, m.title, m.higher_is_better) for m in METRICS if m.table3)
# the other titled metrics, then the run's onboard latency (train.py measures it; not a test metric)
EXTRA = tuple(Column(m.name, m.title, m.higher_is_better) for m in METRICS if m.title and not m.table3) + (
    Column("latency_ms", "Latency ms ↓", False),
)
# Written by train.py when the sweep runs with closed_loop=true (docs/closed_loop.md).
CLOSED_LOOP = (
    Column("cl_score", "CL score ↑", True),
    Column("cl_completion", "Route completion % ↑", True),
    Column("cl_success", "Success % ↑", True),
    Column("cl_infractions_per_100m", "Infractions /100 m ↓", False),
)
# Test metrics that are the mean of the per-frame values in test_frames.csv (see metrics.py): only these
# get per-frame intervals and paired tests.
FRAME_MEAN_METRICS = tuple(m.name for m in METRICS if m.frame_mean)

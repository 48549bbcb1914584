"""The learning check's figure: each model's test metrics as ratios to the trivial baselines'.

The figures of a window and a network's predictions (the paper's Fig. 5) are :mod:`seqdeepipc.data.figures`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_baseline_ratios(
    results: list[dict],
    baseline: dict[str, float],
    metrics: tuple[str, ...],
    higher_better: set[str],
    margin: float,
    path: str | Path,
) -> Path:
    """Learning check bars: each model's test metric as a ratio to the trivial baseline's, error-like
    (baseline / value for IoUs), so every bar below the dashed line at 1 - margin is clearly better."""
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(metrics), 3.4))
    width = 0.8 / max(len(results), 1)
    x = np.arange(len(metrics))
    for i, r in enumerate(results):
        ratios = []
        for m in metrics:
            v, b = r["metrics"].get(f"test/{m}"), baseline.get(f"test/{m}")
            ok = v is not None and b is not None and v > 0 and b > 0
            ratios.append((b / v if m in higher_better else v / b) if ok else np.nan)
        ax.bar(x + (i - (len(results) - 1) / 2) * width, ratios, width, label=r["model"])
    ax.axhline(1.0, color="k", lw=1)
    ax.axhline(1.0 - margin, color="k", lw=1, ls="--")
    ax.set_xticks(x, [m + (" (1/ratio)" if m in higher_better else "") for m in metrics], fontsize=8)
    ax.set_ylabel("error / trivial baseline's")
    ax.set_title(
        "learning check: below the dashed line = clearly better than the trivial baseline", fontsize=9
    )
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

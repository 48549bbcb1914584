"""Trivial baselines for the learning check: what a model must beat to have learnt anything.

mean waypoints and mean control (over the training windows), the majority class everywhere, the mean
depth everywhere; scored on the test routes with the same metric classes as the networks.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .data.layout import N_CLASSES
from .metrics import metric_collection

TASKS = ("seg", "depth", "waypoints", "control")


@torch.no_grad()
def fit_trivial(train_loader) -> dict[str, Tensor]:
    """Training-set statistics: mean waypoints (N×2), mean control (C), majority class, mean valid depth."""
    wp_sum = ctrl_sum = None
    n = 0
    class_counts = torch.zeros(N_CLASSES, dtype=torch.float64)
    depth_sum, depth_n = 0.0, 0
    for batch in train_loader:
        wp, ctrl = batch["waypoints"].double(), batch["control"].double()
        wp_sum = wp.sum(0) if wp_sum is None else wp_sum + wp.sum(0)
        ctrl_sum = ctrl.sum(0) if ctrl_sum is None else ctrl_sum + ctrl.sum(0)
        n += wp.shape[0]
        class_counts += torch.bincount(batch["seg"][:, -1].reshape(-1), minlength=N_CLASSES).double()
        depth = batch["depth"][:, -1]
        valid = torch.isfinite(depth)
        depth_sum += float(depth[valid].double().sum())
        depth_n += int(valid.sum())
    if n == 0:
        raise ValueError("trivial baselines: the training split has no windows")
    return {
        "waypoints": (wp_sum / n).float(),
        "control": (ctrl_sum / n).float(),
        "majority_class": class_counts.argmax(),
        "depth": torch.tensor(depth_sum / max(depth_n, 1), dtype=torch.float32),
    }


def trivial_outputs(stats: dict[str, Tensor], batch: dict) -> dict[str, Tensor]:
    """The constant predictions, shaped like a network's outputs for this batch."""
    b, k, _, h, w = batch["rgb"].shape
    seg = torch.zeros(b, k, N_CLASSES, h, w)
    seg[:, :, int(stats["majority_class"])] = 1.0
    return {
        "seg": seg,
        "depth": stats["depth"].expand(b, k, 1, h, w).clone(),
        "waypoints": stats["waypoints"].expand(b, *stats["waypoints"].shape).clone(),
        "control": stats["control"].expand(b, *stats["control"].shape).clone(),
    }


@torch.no_grad()
def score_trivial(stats: dict[str, Tensor], test_loader) -> dict[str, float]:
    metrics = metric_collection(TASKS)
    for batch in test_loader:
        metrics.update(trivial_outputs(stats, batch), batch)
    return {f"test/{k}": float(v) for k, v in metrics.compute().items()}


def trivial_baselines(datamodule) -> dict[str, float]:
    """Fit on the training routes, score on the test routes."""
    datamodule.setup("fit")
    stats = fit_trivial(datamodule.train_dataloader())
    datamodule.setup("test")
    return score_trivial(stats, datamodule.test_dataloader())

"""Random inputs in the batch schema of docs/batch.md, so a benchmark needs no dataset.

Values are plausible rather than meaningful: uint8 images, points spread over the paper's BEV grid
(forward 0..16 m, lateral -16..16 m) with a tenth invalid (NaN) as a real cloud has, so the BEV
projection writes as many cells as it would on real data.
"""

from __future__ import annotations

import torch
from torch import Tensor

from seqdeepipc.labels import N_CLASSES

FORWARD_M, LATERAL_M = 16.0, 16.0
INVALID_SHARE = 0.1


def random_points(shape: tuple[int, ...], generator: torch.Generator) -> Tensor:
    """``... x 2 x H x W`` points (lateral, forward) in metres, about a tenth NaN."""
    pts = torch.rand(shape, generator=generator)
    pts[..., 0, :, :] = (pts[..., 0, :, :] * 2.0 - 1.0) * LATERAL_M
    pts[..., 1, :, :] = pts[..., 1, :, :] * FORWARD_M
    invalid = torch.rand(shape[:-3] + shape[-2:], generator=generator) < INVALID_SHARE
    pts.masked_fill_(invalid.unsqueeze(-3).expand_as(pts), float("nan"))
    return pts


def random_batch(
    b: int, k: int, size: tuple[int, int], *, targets: bool = False, control_dim: int = 3, seed: int = 0
) -> dict[str, Tensor]:
    """A B x K batch at ``size`` = (H, W) with every input key; ``targets=True`` adds the training targets."""
    g = torch.Generator().manual_seed(seed)
    h, w = size
    batch = {
        "rgb": torch.randint(0, 256, (b, k, 3, h, w), generator=g, dtype=torch.uint8),
        "points": random_points((b, k, 2, h, w), g),
        "depth": torch.rand(b, k, 1, h, w, generator=g),
        "route_points": torch.randn(b, 2, 2, generator=g) * 10.0,
        "speed": torch.rand(b, 1, generator=g),
        "command": torch.randint(0, 3, (b,), generator=g),
    }
    if targets:
        batch["seg"] = torch.randint(0, N_CLASSES, (b, k, h, w), generator=g)
        batch["waypoints"] = torch.randn(b, 5, 2, generator=g)
        batch["control"] = torch.rand(b, control_dim, generator=g)
    return batch


def to_device(batch: dict[str, Tensor], device: str) -> dict[str, Tensor]:
    return {key: value.to(device) for key, value in batch.items()}


def frame_inputs(
    batch: dict[str, Tensor], k: int, reads_points: bool, reads_depth: bool
) -> tuple[Tensor, ...]:
    """Frame ``k`` of a batch as ``encode_frame``'s (rgb, points, depth); unread inputs are empty tensors."""
    empty = torch.zeros(0, device=batch["rgb"].device)
    rgb = batch["rgb"][:, k]
    points = batch["points"][:, k] if reads_points else empty
    depth = batch["depth"][:, k] if reads_depth else empty
    return rgb, points, depth

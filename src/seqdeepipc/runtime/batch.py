"""A realistic non-zero input batch for an artifact, from its manifest alone (torch only).

The export checks every file it writes on this batch against the eager network
(:mod:`seqdeepipc.export.parity`), and :mod:`.portability` runs the artifact on it in other torch
releases; it lives on the runtime side so that both read it from here, and the runtime imports no export.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor


def parity_batch(manifest: Mapping[str, Any], batch_size: int = 3, seed: int = 0) -> dict[str, Tensor]:
    """A realistic non-zero batch: random uint8 images, a ground plane of points with sky (NaN) rows,
    depth from those points, route points ahead, walking speeds and every command."""
    g = torch.Generator().manual_seed(seed)
    k = int(manifest["seq_len"])
    h, w = manifest["input"]["size"]
    b = int(batch_size)
    rgb = torch.randint(0, 256, (b, k, 3, h, w), dtype=torch.uint8, generator=g)
    lateral = torch.rand(b, k, h, w, generator=g) * 16.0 - 8.0
    forward = torch.rand(b, k, h, w, generator=g) * 15.0 + 0.5
    height = torch.rand(b, k, h, w, generator=g) * 2.0 - 0.5
    points = torch.stack([lateral, forward], dim=2)
    depth = torch.sqrt(lateral**2 + forward**2 + height**2) / float(
        manifest["input"]["depth"]["depth_range_m"]
    )
    depth = depth.clamp(0.0, 1.0).unsqueeze(2)
    sky = max(1, h // 8)
    if manifest["input"]["points"]["invalid_points"] == "nan":
        points[..., :sky, :] = float("nan")
        depth[..., :sky, :] = float("nan")
    else:  # the authors' loader: NaN -> 0 m
        points[..., :sky, :] = 0.0
        depth[..., :sky, :] = 0.0
    rp = torch.stack([torch.rand(b, generator=g) * 6.0 - 3.0, torch.rand(b, generator=g) * 8.0 + 2.0], dim=1)
    route_points = torch.stack([rp, rp * 2.0], dim=1)
    speed_dim = int(manifest["input"]["speed"]["dim"])
    return {
        "rgb": rgb,
        "points": points,
        "depth": depth,
        "route_points": route_points,
        "speed": torch.rand(b, speed_dim, generator=g) * 1.2 + 0.2,
        "command": torch.arange(b, dtype=torch.int64) % 3,
    }

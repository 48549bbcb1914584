"""The parity check of an export: a realistic non-zero batch, and the exported graph's outputs against the
eager network's (max abs diff <= tolerance) before any file is written."""

from __future__ import annotations

import math
from typing import Any, Dict, Mapping

import torch
from torch import Tensor

TOLERANCE = 1e-5


class ParityError(RuntimeError):
    """An exported graph does not reproduce the eager network: nothing was written."""


def parity_batch(manifest: Mapping[str, Any], batch_size: int = 3, seed: int = 0) -> Dict[str, Tensor]:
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


def compare_outputs(expected: Mapping[str, Tensor], got: Mapping[str, Tensor]) -> Dict[str, float]:
    """Max abs difference per output; inf where keys, shapes or NaN positions differ."""
    diffs: Dict[str, float] = {}
    for key in sorted(set(expected) | set(got)):
        if key not in expected or key not in got:
            diffs[key] = math.inf
            continue
        a = torch.as_tensor(expected[key]).detach().to(torch.float64)
        b = torch.as_tensor(got[key]).detach().to(torch.float64)
        if a.shape != b.shape or not torch.equal(torch.isnan(a), torch.isnan(b)):
            diffs[key] = math.inf
            continue
        mask = ~torch.isnan(a)
        diffs[key] = float((a[mask] - b[mask]).abs().max()) if bool(mask.any()) else 0.0
    return diffs


def check_parity(
    what: str, expected: Mapping[str, Tensor], got: Mapping[str, Tensor], tolerance: float
) -> Dict:
    diffs = compare_outputs(expected, got)
    worst = max(diffs.values()) if diffs else math.inf
    if not worst <= tolerance:
        bad = {k: v for k, v in diffs.items() if not v <= tolerance}
        raise ParityError(
            f"{what} does not match the eager network: max abs diff per output {bad} "
            f"> tolerance {tolerance}; "
            "nothing was written"
        )
    return {"max_abs_diff": worst, "per_output": diffs, "tolerance": tolerance}

"""The parity check of an export: the exported graph's outputs against the eager network's (max abs diff
<= tolerance) on a realistic non-zero batch (:func:`seqdeepipc.runtime.batch.parity_batch`) before any
file is written."""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import Tensor

TOLERANCE = 1e-5


class ParityError(RuntimeError):
    """An exported graph does not reproduce the eager network: nothing was written."""


def compare_outputs(expected: Mapping[str, Tensor], got: Mapping[str, Tensor]) -> dict[str, float]:
    """Max abs difference per output; inf where keys, shapes or NaN positions differ."""
    diffs: dict[str, float] = {}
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
) -> dict:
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

"""Checks for the synthetic world's options: a refusal names the option and what it expects."""

from __future__ import annotations

import math


def require(ok: bool, option: str, expected: str, value) -> None:
    if not ok:
        raise ValueError(f"realism option {option} must be {expected}, got {value!r}")


def require_range(option: str, pair, lo: float, hi: float = math.inf, unit: str = "") -> None:
    """``pair`` must be (low, high) with lo <= low <= high <= hi."""
    ok = isinstance(pair, (tuple, list)) and len(pair) == 2 and lo <= pair[0] <= pair[1] <= hi
    require(ok, option, f"a pair (low, high) with {lo} <= low <= high <= {hi}{unit}", pair)

"""Checks for the synthetic world's options: a refusal names the option and what it expects."""

from __future__ import annotations

import math


def require(ok: bool, option: str, expected: str, value) -> None:
    if not ok:
        kind = "realism option" if option.startswith("realism.") else "world option"  # --realism / --set
        raise ValueError(f"{kind} {option} must be {expected}, got {value!r}")


def require_range(option: str, pair, lo: float, hi: float = math.inf, unit: str = "") -> None:
    """``pair`` must be (low, high) with lo <= low <= high <= hi."""
    ok = isinstance(pair, (tuple, list)) and len(pair) == 2 and lo <= pair[0] <= pair[1] <= hi
    require(ok, option, f"a pair (low, high) with {lo} <= low <= high <= {hi}{unit}", pair)


def read_value(option: str, text: str, like, kind: str = "realism option"):
    """``text`` read as a value of the type of ``like`` (bool on/off, int, float, tuples, strings)."""
    text = text.strip()
    try:
        if isinstance(like, bool):
            if text.lower() in ("on", "true", "1", "yes"):
                return True
            if text.lower() in ("off", "false", "0", "no"):
                return False
            raise ValueError
        if isinstance(like, tuple):
            parts = [p.strip() for p in text.strip("()[]").split(",") if p.strip()]
            if like and all(isinstance(v, str) for v in like):
                return tuple(parts)
            if len(like) != len(parts) and len({type(v) for v in like}) == 1:
                return tuple(type(like[0])(float(p)) for p in parts)  # a list of any length
            return tuple(
                type(v)(float(p)) if isinstance(v, int) else float(p)
                for v, p in zip(like, parts, strict=True)
            )
        if isinstance(like, str):
            return text
        return type(like)(float(text)) if isinstance(like, int) else float(text)
    except ValueError:
        raise ValueError(
            f"{kind} {option}: cannot read {text!r} as {type(like).__name__} like {like!r}"
        ) from None

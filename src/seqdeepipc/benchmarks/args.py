"""The benchmark's ``key=value`` arguments (no Hydra: the benchmark must start fast and stand alone)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

# every benchmark name, in the order they run by default (``bench.BENCHMARKS`` implements each)
WHATS = (
    "cost",
    "eager",
    "torchscript",
    "streaming",
    "train",
    "matmul",
    "bev",
    "data",
    "synthetic",
    "closed_loop",
)
DEVICES = ("cpu", "cuda")
VARIANTS = (
    "fp32",
    "bf16",
    "fp32_cl",
    "bf16_cl",
)  # precision (autocast) x memory format (_cl = channels_last)
FUSIONS = ("ema", "sum")
CACHES = ("none", "packed")
DEFAULT_OUT = Path("logs") / "bench"
DEFAULT_SIZE = (128, 256)
# quick=true: the same measurements with the fewest repeats (explicit arguments still win)
QUICK = {"repeats": 1, "warmup": 1, "train_repeats": 1, "batches": 5, "frames": 30, "min_time": 0.0}


def registered_models(study_only: bool = False) -> list[str]:
    """The registry's models (imported here, not at the top: the registry imports torch)."""
    from seqdeepipc.nets.registry import list_models

    return list_models(study_only=study_only)


def default_devices() -> list[str]:
    """CPU always, CUDA too when torch sees a GPU."""
    import torch

    return ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]


@dataclass
class BenchArgs:
    """Parsed arguments; see ``seqdeepipc.bench`` for their meaning."""

    what: list[str] = field(default_factory=lambda: list(WHATS))
    models: list[str] = field(default_factory=lambda: registered_models(study_only=True))
    seq: list[int] = field(default_factory=lambda: [1, 3])
    device: list[str] = field(default_factory=default_devices)
    out: Path = DEFAULT_OUT
    root: Path | None = None
    size: tuple[int, int] = DEFAULT_SIZE
    repeats: int = 3
    min_time: float = 1.0  # latency: keep repeating (up to 30) until each measurement has this many seconds
    warmup: int = 1
    train_repeats: int = 2
    batches: int = 20
    workers: list[int] = field(default_factory=lambda: [0, 2])
    cache: list[str] = field(default_factory=lambda: list(CACHES))  # data: raw files and the packed cache
    batch_size: int = 5
    frames: int = 60  # frames per route of generated datasets
    threads: int = 0  # 0 = torch's default
    variants: list[str] | None = None  # None = fp32 on CPU, all four on CUDA
    fusions: list[str] = field(default_factory=lambda: list(FUSIONS))
    quick: bool = False
    profile: bool = False

    def variants_for(self, device: str) -> list[str]:
        """The precision / memory-format variants to run on ``device``."""
        if self.variants is not None:
            return list(self.variants)
        return list(VARIANTS) if device == "cuda" else ["fp32"]


def _list(value: str) -> list[str]:
    return [v for v in value.split(",") if v]


def _ints(value: str) -> list[int]:
    return [int(v) for v in _list(value)]


def _bool(value: str) -> bool:
    low = value.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ValueError(value)


def _size(value: str) -> tuple[int, int]:
    h, w = value.lower().split("x")
    return int(h), int(w)


PARSERS: dict[str, Any] = {
    "what": _list,
    "models": _list,
    "seq": _ints,
    "device": _list,
    "out": Path,
    "root": Path,
    "size": _size,
    "workers": _ints,
    "variants": _list,
    "fusions": _list,
    "cache": _list,
    "quick": _bool,
    "profile": _bool,
    "min_time": float,
}
CHOICES = {
    "what": WHATS,
    "models": registered_models,
    "device": DEVICES,
    "variants": VARIANTS,
    "fusions": FUSIONS,
    "cache": CACHES,
}


def parse_args(argv: list[str]) -> BenchArgs:
    """``key=value`` pairs; lists are comma-separated; ``quick=true`` lowers the repeats first.

    Raises:
        SystemExit: with a message naming the key and what was expected.
    """
    known = [f.name for f in fields(BenchArgs)]
    given: dict[str, Any] = {}
    for item in argv:
        if "=" not in item:
            raise SystemExit(
                f"bench: expected key=value arguments, got {item!r} (keys: {', '.join(sorted(known))})"
            )
        key, value = item.split("=", 1)
        if key not in known:
            raise SystemExit(f"bench: unknown key {key!r}; expected one of {', '.join(sorted(known))}")
        try:
            given[key] = PARSERS.get(key, int)(value)
        except ValueError:
            expected = (
                "HxW, e.g. 128x256" if key == "size" else "true/false" if key in ("quick", "profile") else ""
            )
            raise SystemExit(
                f"bench: {key}={value!r} is not valid" + (f" (expected {expected})" if expected else "")
            ) from None
    args = BenchArgs()
    if given.get("quick"):
        for key, value in QUICK.items():
            setattr(args, key, value)
    for key, value in given.items():
        setattr(args, key, value)
    _check(args)
    return args


def _check(args: BenchArgs) -> None:
    for key, choices in CHOICES.items():
        choices = choices() if callable(choices) else choices
        values = getattr(args, key)
        if values is None:
            continue
        unknown = [v for v in values if v not in choices]
        if unknown:
            raise SystemExit(
                f"bench: unknown {key}={','.join(unknown)}; expected some of {', '.join(choices)}"
            )
        if not values:
            raise SystemExit(f"bench: {key}= is empty; expected some of {', '.join(choices)}")
    h, w = args.size
    if h <= 0 or w <= 0 or h % 32 or w % 32:
        raise SystemExit(f"bench: size={h}x{w}: H and W must be positive multiples of 32 (e.g. 128x256)")
    if not args.seq or any(k < 1 for k in args.seq):
        raise SystemExit(f"bench: seq={args.seq}: every K must be >= 1")
    if args.min_time < 0:
        raise SystemExit(f"bench: min_time={args.min_time} must be >= 0 (seconds)")
    for key in ("repeats", "warmup", "train_repeats", "batches", "batch_size", "frames", "threads"):
        low = 0 if key in ("warmup", "threads") else 1
        if getattr(args, key) < low:
            raise SystemExit(f"bench: {key}={getattr(args, key)} must be >= {low}")
    if "cuda" in args.device:
        import torch

        if not torch.cuda.is_available():
            raise SystemExit(
                "bench: device=cuda but torch.cuda.is_available() is False (no GPU or CPU-only torch)"
            )

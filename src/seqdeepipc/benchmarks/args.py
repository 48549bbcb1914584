"""The benchmark's arguments: conf/bench.yaml (every key, its default and meaning) with the command line's
``key=value`` overrides, composed by Hydra; :func:`from_config` turns the config into :class:`BenchArgs`
and refuses a bad value by its key. Lists are YAML lists or comma-separated strings (``models=a,b``).
Only Hydra/OmegaConf are imported here: the benchmark starts without the training stack."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from seqdeepipc.config import compose_app, config_keys, split_list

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
    "fit",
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
# conf/bench.yaml's null: this default, or with quick=true (the fewest repeats) the second value
DEFAULTS = {
    "repeats": (3, 1),
    "min_time": (1.0, 0.0),
    "warmup": (1, 1),
    "train_repeats": (2, 1),
    "batches": (20, 5),
    "frames": (60, 30),
}
QUICK = {key: quick for key, (_, quick) in DEFAULTS.items()}
LISTS = ("what", "models", "seq", "device", "workers", "cache", "variants", "fusions", "heads")
# the exported head sets (seqdeepipc.export.drive.HEADS); a ``heads`` entry may add optimisations with "+"
HEADS = ("full", "drive")


def registered_models(study_only: bool = False) -> list[str]:
    """The registry's models (imported here, not at the top: the registry imports torch)."""
    from seqdeepipc.nets.registry import list_models

    return list_models(study_only=study_only)


def speed_paths() -> list[str]:
    """The training paths of conf/speed/ (``reference``, ``fast``)."""
    from seqdeepipc.config import CONF_DIR

    return sorted(p.stem for p in (CONF_DIR / "speed").glob("*.yaml"))


def default_devices() -> list[str]:
    """CPU always, CUDA too when torch sees a GPU."""
    import torch

    return ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]


@dataclass
class BenchArgs:
    """The checked arguments; conf/bench.yaml says what each means."""

    what: list[str] = field(default_factory=lambda: list(WHATS))
    models: list[str] = field(default_factory=lambda: registered_models(study_only=True))
    seq: list[int] = field(default_factory=lambda: [1, 3])
    device: list[str] = field(default_factory=default_devices)
    out: Path = DEFAULT_OUT
    root: Path | None = None
    size: tuple[int, int] = DEFAULT_SIZE
    repeats: int = DEFAULTS["repeats"][0]
    min_time: float = DEFAULTS["min_time"][0]  # latency: repeat (up to 30) until a figure has this many s
    warmup: int = DEFAULTS["warmup"][0]
    train_repeats: int = DEFAULTS["train_repeats"][0]
    batches: int = DEFAULTS["batches"][0]
    workers: list[int] = field(default_factory=lambda: [0, 2])
    cache: list[str] = field(default_factory=lambda: list(CACHES))  # data: raw files and the packed cache
    batch_size: int = 5
    frames: int = DEFAULTS["frames"][0]  # frames per route of generated datasets
    threads: int = 0  # 0 = torch's default
    matmul_n: int | None = None  # None = 2048 on CPU, 8192 on CUDA (benchmarks.training.MATMUL_N)
    variants: list[str] | None = None  # None = fp32 on CPU, all four on CUDA
    fusions: list[str] = field(default_factory=lambda: list(FUSIONS))
    # the artifacts the scripted latencies time, interleaved: full, drive, drive+freeze, full+fold+channels_last, ...
    heads: list[str] = field(default_factory=lambda: ["full"])
    quick: bool = False
    profile: bool = False
    fit_paths: list[str] = field(default_factory=lambda: ["reference", "fast"])  # conf/speed/ choices
    fit_steps: int = 6  # timed training batches per fit (after `warmup` untimed ones)

    def variants_for(self, device: str) -> list[str]:
        """The precision / memory-format variants to run on ``device``."""
        if self.variants is not None:
            return list(self.variants)
        return list(VARIANTS) if device == "cuda" else ["fp32"]


def _bool(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    low = str(value).lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ValueError(value)


def _size(value: Any) -> tuple[int, int]:
    if isinstance(value, str):
        h, w = value.lower().split("x")
    else:
        h, w = split_list(value)
    return int(h), int(w)


def _path(value: Any) -> Path | None:
    return None if value is None or str(value) == "" else Path(str(value))


def _strs(value: Any) -> list[str] | None:
    values = split_list(value)
    return None if values is None else [str(v) for v in values]


def _ints(value: Any) -> list[int] | None:
    values = split_list(value)
    return None if values is None else [int(v) for v in values]


PARSERS: dict[str, Any] = {
    "what": _strs,
    "models": _strs,
    "seq": _ints,
    "device": _strs,
    "out": _path,
    "root": _path,
    "size": _size,
    "workers": _ints,
    "variants": _strs,
    "fusions": _strs,
    "heads": _strs,
    "cache": _strs,
    "fit_paths": _strs,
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
    "fit_paths": speed_paths,
}


def _shown(value: Any) -> str:
    """A value as the user wrote it: a list comma-separated, a string as itself."""
    if OmegaConf.is_list(value) or isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    return str(value)


def parse_args(argv: list[str]) -> BenchArgs:
    """The command line's ``key=value`` overrides on conf/bench.yaml (what ``python -m seqdeepipc.bench``
    receives), checked: :func:`from_config`.

    Raises:
        SystemExit: with a message naming the key and what was expected.
    """
    known = config_keys("bench")
    for item in argv:
        if "=" not in item:
            raise SystemExit(
                f"bench: expected key=value arguments, got {item!r} (keys: {', '.join(sorted(known))})"
            )
        key = item.split("=", 1)[0]
        if key not in known:
            raise SystemExit(f"bench: unknown key {key!r}; expected one of {', '.join(sorted(known))}")
    return from_config(compose_app("bench", argv, LISTS))


def from_config(cfg: Any) -> BenchArgs:
    """conf/bench.yaml's values (with overrides) as checked :class:`BenchArgs`; ``null`` = the default
    (:data:`DEFAULTS`, the quick one with ``quick=true``; for the lists see the config's comments).

    Raises:
        SystemExit: with a message naming the key and what was expected.
    """
    given: dict[str, Any] = {}
    for f in fields(BenchArgs):
        value = cfg[f.name]
        if value is None:
            continue
        try:
            given[f.name] = PARSERS.get(f.name, int)(value)
        except (ValueError, TypeError):
            key = f.name
            expected = (
                "HxW, e.g. 128x256" if key == "size" else "true/false" if key in ("quick", "profile") else ""
            )
            raise SystemExit(
                f"bench: {key}={_shown(value)!r} is not valid"
                + (f" (expected {expected})" if expected else "")
            ) from None
    args = BenchArgs(**given)
    quick = args.quick
    for key, (default, fast) in DEFAULTS.items():
        if key not in given:
            setattr(args, key, fast if quick else default)
    _check(args)
    return args


def split_heads(label: str) -> tuple[str, list[str]]:
    """``"drive+freeze+channels_last"`` -> ("drive", ["freeze", "channels_last"])."""
    heads, *optimize = label.split("+")
    return heads, optimize


def _check_heads(labels: list[str]) -> None:
    if not labels:
        raise SystemExit(f"bench: heads= is empty; expected some of {', '.join(HEADS)} (+ optimisations)")
    for label in labels:
        heads, optimize = split_heads(label)
        if heads not in HEADS:
            raise SystemExit(
                f"bench: unknown heads={label}; expected {' or '.join(HEADS)}, optionally +freeze, +fold, "
                "+channels_last (e.g. drive+freeze)"
            )
        if optimize:
            from seqdeepipc.export.drive import check_optimize  # torch: only when asked for

            try:
                check_optimize(optimize)
            except ValueError as e:
                raise SystemExit(f"bench: heads={label}: {e}") from None
    if len(set(labels)) != len(labels):
        raise SystemExit(f"bench: heads={','.join(labels)} names an artifact twice")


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
    _check_heads(args.heads)
    h, w = args.size
    if h <= 0 or w <= 0 or h % 32 or w % 32:
        raise SystemExit(f"bench: size={h}x{w}: H and W must be positive multiples of 32 (e.g. 128x256)")
    if not args.seq or any(k < 1 for k in args.seq):
        raise SystemExit(f"bench: seq={args.seq}: every K must be >= 1")
    if args.min_time < 0:
        raise SystemExit(f"bench: min_time={args.min_time} must be >= 0 (seconds)")
    for key in (
        "repeats",
        "warmup",
        "train_repeats",
        "batches",
        "batch_size",
        "frames",
        "threads",
        "fit_steps",
    ):
        low = 0 if key in ("warmup", "threads") else 1
        if getattr(args, key) < low:
            raise SystemExit(f"bench: {key}={getattr(args, key)} must be >= {low}")
    if args.matmul_n is not None and args.matmul_n < 1:
        raise SystemExit(f"bench: matmul_n={args.matmul_n} must be >= 1 (or null for the device's default)")
    if "cuda" in args.device:
        import torch

        if not torch.cuda.is_available():
            raise SystemExit(
                "bench: device=cuda but torch.cuda.is_available() is False (no GPU or CPU-only torch)"
            )

"""The benchmark's arguments: :class:`BenchArgs`, the typed config of ``python -m seqdeepipc.bench`` (every
key, its type, default and meaning; conf/tools/bench.yaml holds the help), with the command line's
``key=value`` overrides composed by Hydra; :func:`settled` fills the nulls and refuses a bad value by its
key. Lists are ``models=a,b`` or ``[a,b]``. Only Hydra/OmegaConf are imported here: the benchmark starts
without the training stack."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from seqdeepipc.config import parse_size, typed_config
from seqdeepipc.errors import InputError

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
DEFAULT_SIZE = "128x256"
# a null repeat count's value: this default, or with quick=true (the fewest repeats) the second value
DEFAULTS = {
    "repeats": (3, 1),
    "min_time": (1.0, 0.0),
    "warmup": (1, 1),
    "train_repeats": (2, 1),
    "batches": (20, 5),
    "frames": (60, 30),
}
QUICK = {key: quick for key, (_, quick) in DEFAULTS.items()}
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
    """The typed config of ``python -m seqdeepipc.bench``; :func:`settled` fills its nulls."""

    what: list[str] = field(default_factory=lambda: list(WHATS))  # the benchmarks, run in this order
    models: list[str] | None = None  # null = the registry's study models (python -m seqdeepipc.nets)
    seq: list[int] = field(default_factory=lambda: [1, 3])  # the K (input frames) to measure
    device: list[str] | None = None  # cpu and/or cuda; null = cpu, plus cuda when torch sees a GPU
    out: str = "logs/bench"  # results.json, results.md (and profiles/ with profile=true) go here
    root: str | None = None  # a dataset for `data` and `fit`; null = a generated one
    size: str = DEFAULT_SIZE  # the input H x W (multiples of 32)
    # the repeat counts; null = DEFAULTS' first value, with quick=true its second
    repeats: int | None = None  # timed runs per figure at least
    min_time: float | None = None  # seconds of timed latency runs per figure at least (up to 30 runs)
    warmup: int | None = None  # untimed runs before the timed ones
    train_repeats: int | None = None  # timed training steps
    batches: int | None = None  # batches per `bev` / `data` figure
    workers: list[int] = field(default_factory=lambda: [0, 2])  # loader workers measured by `data`
    cache: list[str] = field(default_factory=lambda: list(CACHES))  # `data`: raw files and/or packed cache
    batch_size: int = 5  # the training / BEV / loader batch
    frames: int | None = None  # frames per route of generated datasets (a repeat count's null)
    threads: int = 0  # torch intra-op threads; 0 = torch's default (on a shared CPU 1 is often faster)
    # the n of the n x n matmuls of the peak (`matmul`, `train`'s share); null = 2048 on CPU, 8192 on CUDA
    # (benchmarks.training.MATMUL_N); a CPU without native bf16 (no AVX512-BF16 / AMX) emulates it: minutes
    matmul_n: int | None = None
    variants: list[str] | None = None  # fp32, bf16, fp32_cl, bf16_cl; null = fp32 on CPU, all four on CUDA
    fusions: list[str] = field(default_factory=lambda: list(FUSIONS))  # temporal fusions `streaming` times
    # the artifacts `torchscript` and `streaming` time, interleaved: full (every output) and/or drive (no
    # training-only decoders), each optionally +freeze, +fold, +channels_last (export optimize=)
    heads: list[str] = field(default_factory=lambda: ["full"])
    fit_paths: list[str] = field(default_factory=lambda: ["reference", "fast"])  # `fit`: conf/speed/ paths
    fit_steps: int = 6  # `fit`: timed training batches per fit, after `warmup` untimed ones
    quick: bool = False  # the same measurements with the fewest repeats (explicit values still win)
    profile: bool = False  # torch.profiler top-ops tables per measured step into <out>/profiles/

    @property
    def hw(self) -> tuple[int, int]:
        """The input (H, W)."""
        return parse_size(self.size)

    @property
    def out_dir(self) -> Path:
        return Path(self.out)

    @property
    def root_dir(self) -> Path | None:
        return Path(self.root) if self.root else None

    def variants_for(self, device: str) -> list[str]:
        """The precision / memory-format variants to run on ``device``."""
        if self.variants is not None:
            return list(self.variants)
        return list(VARIANTS) if device == "cuda" else ["fp32"]


CHOICES = {
    "what": WHATS,
    "models": registered_models,
    "device": DEVICES,
    "variants": VARIANTS,
    "fusions": FUSIONS,
    "cache": CACHES,
    "fit_paths": speed_paths,
}


def parse_args(argv: list[str]) -> BenchArgs:
    """The command line's ``key=value`` arguments (what ``python -m seqdeepipc.bench`` receives) as the
    settings the benchmarks run with: :func:`settled`. A bad one is an InputError naming its key."""
    return settled(typed_config("bench", BenchArgs, argv))


def settled(args: BenchArgs) -> BenchArgs:
    """``args`` with its nulls filled (the study's models, the devices torch sees, :data:`DEFAULTS` or
    their quick values) and checked."""
    filled = {
        key: (fast if args.quick else default)
        for key, (default, fast) in DEFAULTS.items()
        if getattr(args, key) is None
    }
    args = replace(
        args,
        models=registered_models(study_only=True) if args.models is None else list(args.models),
        device=default_devices() if args.device is None else list(args.device),
        **filled,
    )
    _check(args)
    return args


def split_heads(label: str) -> tuple[str, list[str]]:
    """``"drive+freeze+channels_last"`` -> ("drive", ["freeze", "channels_last"])."""
    heads, *optimize = label.split("+")
    return heads, optimize


def _check_heads(labels: list[str]) -> None:
    if not labels:
        raise InputError(f"bench: heads= is empty; expected some of {', '.join(HEADS)} (+ optimisations)")
    for label in labels:
        heads, optimize = split_heads(label)
        if heads not in HEADS:
            raise InputError(
                f"bench: unknown heads={label}; expected {' or '.join(HEADS)}, optionally +freeze, +fold, "
                "+channels_last (e.g. drive+freeze)"
            )
        if optimize:
            from seqdeepipc.export.drive import check_optimize  # torch: only when asked for

            try:
                check_optimize(optimize)
            except ValueError as e:
                raise InputError(f"bench: heads={label}: {e}") from None
    if len(set(labels)) != len(labels):
        raise InputError(f"bench: heads={','.join(labels)} names an artifact twice")


def _check(args: BenchArgs) -> None:
    for key, choices in CHOICES.items():
        choices = choices() if callable(choices) else choices
        values = getattr(args, key)
        if values is None:
            continue
        unknown = [v for v in values if v not in choices]
        if unknown:
            raise InputError(
                f"bench: unknown {key}={','.join(unknown)}; expected some of {', '.join(choices)}"
            )
        if not values:
            raise InputError(f"bench: {key}= is empty; expected some of {', '.join(choices)}")
    _check_heads(args.heads)
    h, w = args.hw
    if h % 32 or w % 32:
        raise InputError(f"bench: size={h}x{w}: H and W must be positive multiples of 32 (e.g. 128x256)")
    if not args.seq or any(k < 1 for k in args.seq):
        raise InputError(f"bench: seq={args.seq}: every K must be >= 1")
    if args.min_time < 0:
        raise InputError(f"bench: min_time={args.min_time} must be >= 0 (seconds)")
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
            raise InputError(f"bench: {key}={getattr(args, key)} must be >= {low}")
    if args.matmul_n is not None and args.matmul_n < 1:
        raise InputError(f"bench: matmul_n={args.matmul_n} must be >= 1 (or null for the device's default)")
    if "cuda" in args.device:
        import torch

        if not torch.cuda.is_available():
            raise InputError(
                "bench: device=cuda but torch.cuda.is_available() is False (no GPU or CPU-only torch)"
            )

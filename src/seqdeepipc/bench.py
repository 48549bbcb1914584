"""Speed benchmarks: what each model and K costs to train and to run onboard.

``python -m seqdeepipc.bench [models=seq_deepipc,aim_mt] [seq=1,3]
[what=cost,eager,torchscript,streaming,train,matmul,bev,data,synthetic,closed_loop,fit] [device=cpu,cuda] [out=DIR]``

Every argument is a ``key=value`` of the typed config :class:`~seqdeepipc.benchmarks.args.BenchArgs` (every
key, its type, default and meaning; ``--help`` prints them); lists are comma-separated (``models=a,b``,
read as a list, not a sweep) or ``[a,b]``; all by default (models: the registry's study models; seq: 1,3;
device: cpu, plus cuda when torch sees a GPU). Results go to
``DIR/results.json`` (a list of records ``{model, seq, what, device, median, min, max, unit, ...}``,
latencies in ms) and ``DIR/results.md`` (summary per model x K, the targets met / missed, details).
Each figure is the median of ``repeats`` timed runs after ``warmup`` untimed ones, with min and max.

Benchmarks (``what=``; modules in ``seqdeepipc.benchmarks``):

- ``cost``: parameters; GFLOPs of the full forward and of one streaming step (FLOP counter);
  inference peak memory (MiB; CPU: peak RSS increase, CUDA: ``max_memory_allocated`` increase);
- ``eager`` / ``torchscript``: full K-frame forward at batch 1, ms per control step;
- ``streaming``: one control step with a cache of the last K encoded frames (only the new frame is
  encoded), eager and scripted, both temporal fusions of the BEV nets (``fusions=ema,sum``);
- ``train``: training samples/s at ``batch_size`` (5), share of the matmul peak, GFLOPs and peak
  memory of a step; ``matmul``: the measured matmul peak (GFLOP/s);
- ``fit``: training windows/s through a Lightning fit on a packed dataset (``root=`` or a generated
  one), each training path of ``fit_paths=reference,fast`` (conf/speed/) interleaved, ``fit_steps``
  timed batches each; with the fit step / bare step overhead and the warm-up (compile) time;
- ``bev``: BEV projection ms per training batch; ``data``: loader samples/s with ``workers=0,2``
  from the raw files and the packed cache (``cache=none,packed``), and the cache's MB per frame;
  ``synthetic``: generator frames/s.

Other keys (``--help`` lists them with their defaults): ``size=HxW`` (multiples of 32), the repeat
counts (``repeats``, ``min_time``, ``warmup``, ``train_repeats``, ``batches``, ``frames``; ``quick=true``
takes the fewest), ``threads=`` (on a CPU shared with other work ``threads=1`` is often much faster),
``matmul_n=``, ``variants=`` (fp32, bf16, fp32_cl, bf16_cl), ``profile=true`` (torch.profiler tables into
``DIR/profiles/``), ``root=`` (a dataset for ``data`` and ``fit``). ``make bench`` runs everything into ``bench/``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

from hydra.core.hydra_config import HydraConfig

from seqdeepipc.benchmarks import models
from seqdeepipc.benchmarks.args import WHATS, BenchArgs, parse_args, settled
from seqdeepipc.benchmarks.common import CPU_MEMORY_MEASURE, CUDA_MEMORY_MEASURE, record, torch_threads
from seqdeepipc.benchmarks.cost import bench_cost
from seqdeepipc.benchmarks.fit import bench_fit
from seqdeepipc.benchmarks.latency import bench_eager, bench_streaming, bench_torchscript
from seqdeepipc.benchmarks.pipeline import bench_bev, bench_closed_loop, bench_data, bench_synthetic
from seqdeepipc.benchmarks.report import evaluate_targets, render, to_markdown
from seqdeepipc.benchmarks.training import bench_matmul, bench_train
from seqdeepipc.config import hydra_main

__all__ = [
    "BENCHMARKS",
    "BenchArgs",
    "evaluate_targets",
    "main",
    "parse_args",
    "record",
    "to_markdown",
]

BENCHMARKS: dict[str, Callable[[BenchArgs], list[dict[str, Any]]]] = {
    "cost": bench_cost,
    "eager": bench_eager,
    "torchscript": bench_torchscript,
    "streaming": bench_streaming,
    "train": bench_train,
    "matmul": bench_matmul,
    "bev": bench_bev,
    "data": bench_data,
    "synthetic": bench_synthetic,
    "closed_loop": bench_closed_loop,
    "fit": bench_fit,
}
assert tuple(BENCHMARKS) == WHATS, "args.WHATS and BENCHMARKS must list the same benchmarks"


def _header(
    args: BenchArgs, argv: list[str], threads: int, seconds: float, load: tuple[float, float]
) -> list[str]:
    import torch

    lines = [
        "Command: `python -m seqdeepipc.bench" + "".join(" " + a for a in argv) + "`",
        "",
        f"- host {platform.node()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"python {platform.python_version()}, torch {torch.__version__}; torch threads {threads}",
        f"- load average (1 min) {load[0]:.2f} at the start, {load[1]:.2f} at the end; "
        f"{seconds / 60:.1f} min in all",
        f"- memory: CPU {CPU_MEMORY_MEASURE}; CUDA {CUDA_MEMORY_MEASURE}",
        f"- latency: >= {args.repeats} runs and >= {args.min_time:g} s per figure (up to 30 runs), the K and "
        "modes of a net timed in interleaved rounds; training: "
        f"{args.train_repeats} steps; after warm-up {args.warmup}; input "
        f"{args.size}; latency batch 1, training batch {args.batch_size}",
    ]
    if "cuda" in args.device:
        lines.append(f"- CUDA device {torch.cuda.get_device_name()}")
    return lines


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def main(argv: list[str] | None = None) -> list[dict[str, Any]] | None:
    """Run the benchmarks ``argv`` (``key=value`` arguments of :class:`BenchArgs`) asks for, write
    ``results.json`` and ``results.md``, return the records. ``None``: the command line, through Hydra."""
    if argv is None:
        return cli()
    return run(parse_args(list(argv)), list(argv))


@hydra_main("bench", schema=BenchArgs)
def cli(cfg: BenchArgs) -> None:
    """``python -m seqdeepipc.bench``: the typed config with the command line's arguments."""
    run(settled(cfg), list(HydraConfig.get().overrides.task))


def run(args: BenchArgs, argv: list[str]) -> list[dict[str, Any]]:
    """The benchmarks of checked ``args``; ``argv`` is shown as the command in the report."""
    records: list[dict[str, Any]] = []
    t0, load0 = time.perf_counter(), _load()
    with torch_threads(args.threads) as threads:
        try:
            for name in args.what:
                print(f"bench: {name} ...", file=sys.stderr, flush=True)
                t = time.perf_counter()
                records += BENCHMARKS[name](args)
                print(f"bench: {name} took {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        finally:
            models.clear()
    header = _header(args, argv, threads, time.perf_counter() - t0, (load0, _load()))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "results.json").write_text(json.dumps(records, indent=2))
    report = render(records, header)
    (args.out_dir / "results.md").write_text(report)
    print(report)
    print(f"bench: wrote {args.out_dir / 'results.json'} and {args.out_dir / 'results.md'}", file=sys.stderr)
    return records


if __name__ == "__main__":
    main()

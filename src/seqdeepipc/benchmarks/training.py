"""Training throughput and how much of the machine it uses.

A training step here is the per-batch path of ``seqdeepipc.training.lit.NavModule.training_step`` without the
Lightning Trainer around it: ``net(batch)`` -> ``task_losses`` (the paper's losses) -> the paper's
task weighting (``MGNAsCoded`` with ``PAPER_GROUPS``; its extra gradient-norm pass runs only on an
epoch's last batch and is left out) -> ``backward`` -> ``AdamW.step`` (lr 1e-4, weight decay 1e-4,
variant=paper). The nets train from random initial weights on random batches (speed does not depend
on the values).

The machine's matmul peak is the best GFLOP/s of 10 large square matmuls (``matmul_n=``; by default
2048 on CPU, 8192 on CUDA) in the step's precision; the share is achieved FLOP/s (forward + backward
FLOPs from the FLOP counter over the step time) over that peak.
"""

from __future__ import annotations

import statistics
from functools import cache
from typing import Any

import torch

from seqdeepipc.benchmarks import models
from seqdeepipc.benchmarks.args import BenchArgs
from seqdeepipc.benchmarks.common import PeakMemory, Variant, profile_table, record, synchronize, time_ms
from seqdeepipc.benchmarks.cost import count_flops
from seqdeepipc.benchmarks.inputs import random_batch, to_device
from seqdeepipc.training.losses import LOSS_TASKS, task_losses
from seqdeepipc.training.weighting import PAPER_GROUPS, MGNAsCoded

MATMUL_N = {"cpu": 2048, "cuda": 8192}
MATMUL_REPEATS = 10
LR = WEIGHT_DECAY = 1e-4  # variant=paper's protocol


@cache
def matmul_rates(device: str, precision: str, n: int, repeats: int, threads: int) -> tuple[float, ...]:
    """GFLOP/s of ``repeats`` n x n matmuls, float32 or bfloat16, after a warm-up.

    The peak is the best of them (other processes only ever slow a run down). ``threads`` is only
    part of the cache key: the peak depends on the thread count in use.
    """
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    g = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=g).to(device=device, dtype=dtype)
    b = torch.randn(n, n, generator=g).to(device=device, dtype=dtype)
    times = time_ms(lambda: a @ b, device, warmup=1, repeats=repeats)
    return tuple(2.0 * n**3 / (t / 1000.0) / 1e9 for t in times)


def matmul_n(args: BenchArgs, device: str) -> int:
    """The matmul size of the peak: ``matmul_n=``, else the device's default (:data:`MATMUL_N`)."""
    return args.matmul_n or MATMUL_N[device]


def bench_matmul(args: BenchArgs) -> list[dict[str, Any]]:
    """The matmul rate (GFLOP/s) per device and precision of the requested variants; the training
    share divides by its max."""
    records = []
    for device in args.device:
        for precision in sorted({"bf16" if Variant(v).bf16 else "fp32" for v in args.variants_for(device)}):
            n = matmul_n(args, device)
            rates = list(matmul_rates(device, precision, n, MATMUL_REPEATS, torch.get_num_threads()))
            records.append(
                record("matmul_peak", None, rates, "GFLOP/s", device=device, precision=precision, n=n)
            )
    return records


def make_train_step(net: torch.nn.Module, batch: dict[str, torch.Tensor], variant: Variant, device: str):
    """One optimisation step on ``batch`` (see the module docstring); returns (step, optimizer)."""
    loss_tasks = [t for t in LOSS_TASKS if t in net.tasks]
    weighting = MGNAsCoded(loss_tasks, groups=PAPER_GROUPS).to(device)
    optimizer = torch.optim.AdamW(net.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        with variant.autocast(device):
            outputs = net(batch)
            total = weighting.total(task_losses(outputs, batch, loss_tasks))
        total.backward()
        optimizer.step()

    return step, optimizer


def bench_train(args: BenchArgs) -> list[dict[str, Any]]:
    """Training samples/s at ``batch_size`` (default 5), share of the matmul peak, training GFLOPs and
    peak memory, per model x K x variant."""
    records = []
    size = "x".join(map(str, args.hw))
    b = args.batch_size
    for device in args.device:
        for model in args.models:
            fusion = "ema" if models.has_bev(model) else None
            for variant in (Variant(v) for v in args.variants_for(device)):
                precision = "bf16" if variant.bf16 else "fp32"
                n = matmul_n(args, device)
                peak_gflops = max(matmul_rates(device, precision, n, MATMUL_REPEATS, torch.get_num_threads()))
                net = models.get_net(model, args.hw, device, fusion, variant.layout).train()
                for k in args.seq:
                    batch = to_device(random_batch(b, k, args.hw, targets=True, seed=2), device)
                    with PeakMemory(device) as mem:
                        step, optimizer = make_train_step(net, batch, variant, device)
                        flops = count_flops(step)  # also the first warm-up step
                        times = time_ms(step, device, max(args.warmup - 1, 0), args.train_repeats)
                        synchronize(device)
                    if args.profile:
                        path = args.out_dir / "profiles" / f"train_{model}_K{k}_{device}_{variant.name}.txt"
                        profile_table(step, device, path, f"train step {model} K={k} {device} {variant.name}")
                    net.zero_grad(set_to_none=True)
                    del optimizer, step
                    common = {
                        "model": model,
                        "device": device,
                        "batch": b,
                        "size": size,
                        "variant": variant.name,
                    }
                    if fusion is not None:
                        common["fusion"] = fusion
                    rates = [b / (t / 1000.0) for t in times]
                    step_ms = statistics.median(times)
                    records.append(
                        record(
                            "train",
                            k,
                            rates,
                            "samples/s",
                            step_ms=step_ms,
                            threads=torch.get_num_threads(),
                            **common,
                        )
                    )
                    shares = [100.0 * flops / (t / 1000.0) / 1e9 / peak_gflops for t in times]
                    records.append(record("train_share", k, shares, "%", peak_gflops=peak_gflops, **common))
                    records.append(record("gflops", k, [flops / 1e9], "GFLOP", step="train", **common))
                    if mem.mib is not None:
                        records.append(
                            record(
                                "memory", k, [mem.mib], "MiB", phase="train", measure=mem.measure, **common
                            )
                        )
    return records

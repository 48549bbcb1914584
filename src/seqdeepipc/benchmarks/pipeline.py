"""Everything around the nets: BEV projection, the training data loader, the synthetic generator.

- ``bev``: ms to project one training batch (``batch_size`` samples x K frames, one
  ``BevProjector`` call per frame as ``encode_frame`` does) at the input size, paper grid.
- ``data``: training-loader samples/s for each K with 0 and 2 workers, batch 5, median / min / max
  over repeated timed passes after a warm-up pass. Uses ``root=`` or a small generated dataset.
- ``synthetic``: frames/s of the synthetic generator (a few short routes into a temporary folder) at
  its default image size, or at ``size`` when one other than the default is given.
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import torch

from seqdeepipc.benchmarks.args import DEFAULT_SIZE, BenchArgs
from seqdeepipc.benchmarks.common import record, time_ms
from seqdeepipc.benchmarks.inputs import N_CLASSES, random_points
from seqdeepipc.nets.bev import BevProjector

GENERATOR_SIZE = (256, 144)  # the generator's default (width, height)


def bench_bev(args: BenchArgs) -> list[dict[str, Any]]:
    """ms per training batch of BEV projection (paper grid, input size), per K and device."""
    records = []
    h, w = args.size
    b = args.batch_size
    for device in args.device:
        projector = BevProjector(grid="paper", n_classes=N_CLASSES, rows=h, cols=w).to(device)
        g = torch.Generator().manual_seed(3)
        for k in args.seq:
            seg = torch.rand(k, b, N_CLASSES, h, w, generator=g).to(device)
            points = random_points((k, b, 2, h, w), g).to(device)

            def project(seg=seg, points=points, k=k, projector=projector) -> None:
                for i in range(k):
                    projector(seg[i], points[i])

            times = time_ms(project, device, max(args.warmup, 1), args.repeats)
            records.append(
                record(
                    "bev", k, times, "ms", device=device, batch=b, frames=b * k, size=f"{h}x{w}", grid="paper"
                )
            )
    return records


def _generate(out: Path, routes: tuple[int, int, int], frames: int, size: tuple[int, int]) -> dict:
    from seqdeepipc.data.synthetic import generate

    return generate(out, routes=routes, frames=frames, size=size, seed=0, workers=1, progress=False)


def _generator_size(args: BenchArgs) -> tuple[int, int]:
    """(width, height) for generated data: the generator's default, or ``size`` when one is given."""
    if tuple(args.size) == DEFAULT_SIZE:
        return GENERATOR_SIZE
    return args.size[1], args.size[0]


def bench_synthetic(args: BenchArgs) -> list[dict[str, Any]]:
    """Frames written per second by the generator, over up to 3 small datasets."""
    rates = []
    n_routes = (2, 0, 0)
    width, height = _generator_size(args)
    for r in range(max(1, min(args.repeats, 3))):
        with tempfile.TemporaryDirectory(prefix="seqdeepipc-bench-") as tmp:
            t0 = time.perf_counter()
            _generate(Path(tmp) / f"run{r}", n_routes, args.frames, (width, height))
            elapsed = time.perf_counter() - t0
        rates.append(sum(n_routes) * args.frames / elapsed)
    return [
        record(
            "synthetic",
            None,
            rates,
            "frames/s",
            routes=sum(n_routes),
            frames_per_route=args.frames,
            image=f"{width}x{height}",
        )
    ]


def _time_loader(loader, batches: int, repeats: int) -> list[float]:
    """Samples/s of ``repeats`` timed passes over up to ``batches`` batches, after one warm-up pass."""

    def one_pass() -> tuple[int, float]:
        t0 = time.perf_counter()
        n = 0
        for b, batch in enumerate(loader):
            n += batch["rgb"].shape[0]
            if b + 1 >= batches:
                break
        return n, time.perf_counter() - t0

    one_pass()  # warm-up: worker start, page cache, lazy imports
    rates = []
    for _ in range(repeats):
        n, dt = one_pass()
        rates.append(n / dt)
    return rates


def bench_data(args: BenchArgs) -> list[dict[str, Any]]:
    """Training-loader samples/s for each K, worker count and cache (docs/batch.md schema, input ``size``)."""
    from seqdeepipc.data.datamodule import Go2DataModule

    records = []
    with tempfile.TemporaryDirectory(prefix="seqdeepipc-bench-") as tmp:
        root = args.root
        if root is None:
            root = Path(tmp) / "data"
            _generate(root, (2, 1, 1), args.frames, _generator_size(args))
        for k in args.seq:
            for w in args.workers:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    dm = Go2DataModule(
                        root,
                        seq_len=k,
                        batch_size=args.batch_size,
                        num_workers=w,
                        input_size=tuple(args.size),
                    )
                    loader = dm.train_dataloader()
                if len(loader) == 0:
                    print(f"bench data: no K={k} training windows in {root}; skipped", file=sys.stderr)
                    continue
                rates = _time_loader(loader, args.batches, args.repeats)
                records.append(
                    record(
                        "data",
                        k,
                        rates,
                        "samples/s",
                        workers=w,
                        batch_size=args.batch_size,
                        size="x".join(map(str, args.size)),
                        root=str(root),
                    )
                )
                del loader, dm
    return records


def bench_closed_loop(args: BenchArgs) -> list[dict[str, Any]]:
    """Closed-loop control steps per second (world rendering + sensors + oracle policy + kinematics)."""
    from seqdeepipc.closed_loop.run import closed_loop_steps_per_second

    width, height = _generator_size(args)
    rates = []
    for r in range(max(1, min(args.repeats, 3))):
        out = closed_loop_steps_per_second("oracle", steps=20, size=(width, height), seed=r, frames=60)
        rates.append(out["steps_per_s"])
    return [record("closed_loop", None, rates, "steps/s", policy="oracle", image=f"{width}x{height}")]

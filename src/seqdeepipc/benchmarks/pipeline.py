"""Everything around the nets: BEV projection, the training data loader, the synthetic generator.

- ``bev``: ms to project one training batch (``batch_size`` samples x K frames, one
  ``BevProjector`` call per frame as ``encode_frame`` does) at the input size, paper grid.
- ``data``: training-loader samples/s for each K with 0 and 2 workers, batch 5, from the raw files
  (``cache=none``) and from the packed cache (``cache=packed``, packed before timing), the two timed in
  alternating passes after a warm-up pass (median / min / max), plus the packed cache's MB per frame
  (``data_cache``). Uses ``root=`` (its cache folder) or a small generated dataset.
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
    h, w = args.hw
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
    from seqdeepipc.synthetic import generate

    return generate(out, routes=routes, frames=frames, size=size, seed=0, workers=1, progress=False)


def _generator_size(args: BenchArgs) -> tuple[int, int]:
    """(width, height) for generated data: the generator's default, or ``size`` when one is given."""
    if args.size == DEFAULT_SIZE:
        return GENERATOR_SIZE
    return args.hw[1], args.hw[0]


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


def _one_pass(loader, batches: int) -> tuple[int, float]:
    """(samples, seconds) of ``batches`` batches, starting new epochs of the loader as needed."""
    t0 = time.perf_counter()
    n = b = 0
    while b < batches:
        for batch in loader:
            n += batch["rgb"].shape[0]
            b += 1
            if b >= batches:
                break
    return n, time.perf_counter() - t0


def _time_loaders(loaders: dict[str, Any], batches: int, repeats: int) -> dict[str, list[float]]:
    """Samples/s of each loader over ``repeats`` passes, in rounds (A, B, A, B, ...) after one
    warm-up pass each, so drifting load from other processes hits them alike."""
    for loader in loaders.values():
        _one_pass(loader, batches)  # warm-up: worker start, page cache, lazy imports
    rates: dict[str, list[float]] = {key: [] for key in loaders}
    for _ in range(repeats):
        for key, loader in loaders.items():
            n, dt = _one_pass(loader, batches)
            rates[key].append(n / dt)
    return rates


def _cache_mb_per_frame(dm) -> tuple[float, int]:
    """(MB a frame, frames) of the packed cache's files for the data module's routes."""
    status = dm.cache_status()
    entries = [e for e in (status.manifest or {}).get("routes", {}).values()]
    frames = sum(e["frames"] for e in entries)
    size = sum((status.folder / s["file"]).stat().st_size for e in entries for s in e["shards"].values())
    return size / max(frames, 1) / 1e6, frames


def bench_data(args: BenchArgs) -> list[dict[str, Any]]:
    """Training-loader samples/s for each K, worker count and cache (docs/batch.md schema, input ``size``)."""
    from seqdeepipc.data.datamodule import Go2DataModule

    records = []
    size = "x".join(map(str, args.hw))
    with tempfile.TemporaryDirectory(prefix="seqdeepipc-bench-") as tmp:
        root = args.root_dir
        if root is None:
            root = Path(tmp) / "data"
            _generate(root, (2, 1, 1), args.frames, _generator_size(args))
        sized = None
        for k in args.seq:
            for w in args.workers:
                loaders, modules = {}, {}
                for cache in args.cache:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        modules[cache] = Go2DataModule(
                            root,
                            seq_len=k,
                            batch_size=args.batch_size,
                            num_workers=w,
                            input_size=tuple(args.hw),
                            cache=cache,
                        )
                        loaders[cache] = modules[cache].train_dataloader()  # packs first, untimed
                if any(len(loader) == 0 for loader in loaders.values()):
                    print(f"bench data: no K={k} training windows in {root}; skipped", file=sys.stderr)
                    continue
                rates = _time_loaders(loaders, args.batches, args.repeats)
                for cache, values in rates.items():
                    records.append(
                        record(
                            "data",
                            k,
                            values,
                            "samples/s",
                            cache=cache,
                            workers=w,
                            batch_size=args.batch_size,
                            size=size,
                            root=str(root),
                        )
                    )
                if "packed" in modules and sized is None:
                    sized = _cache_mb_per_frame(modules["packed"])
                del loaders, modules
        if sized is not None:
            mb, frames = sized
            records.append(
                record("data_cache", None, [mb], "MB/frame", size=size, frames=frames, root=str(root))
            )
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

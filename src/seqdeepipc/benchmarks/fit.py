"""``what=fit``: training windows a second through the real path, a Lightning fit on a packed dataset.

For each device, model and K, every path of ``fit_paths`` (a ``conf/speed/`` choice: ``reference`` =
single windows, eager, the defaults before the fast path; ``fast`` = what the quick and demo profiles
use) runs a fit of ``warmup + fit_steps`` training batches of the quick profile (no validation, no
test, no logger), the paths interleaved over ``train_repeats`` rounds. A callback times the last
``fit_steps`` batches end to end (loading, step, Lightning's loop): ``windows_per_s``.

Beside it, ``fit_overhead``: what the Lightning loop adds to the step. Right after each timed batch's
loop iteration (batch end to batch end: loading, Lightning's hooks, logging and the step) the callback
runs one bare step on the same batch, already loaded: the module's losses, weighted total, backward and
AdamW step, outside the Trainer. The two alternate a second apart, so a slow spell of a shared machine
hits both; the overhead is the median of the pairs' ratios (loop / bare). The loader's workers keep
prefetching during a bare step, which the loop's next iteration does not get charged for: the ratio
covers Lightning's loop and the loading left in it, not the workers' share of the cores. The warm-up
batches (compilation with ``compile=true``, the first touch of the data) are timed on their own
(``fit_warmup``). Before each fit the packed cache at the benchmark's size is read once
(``warm_page_cache``), as a training's later epochs find it: a few timed batches would otherwise read
their random windows from disk, which the bare step never sees.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.callbacks import Callback

from seqdeepipc.benchmarks.args import BenchArgs
from seqdeepipc.benchmarks.common import record, synchronize


class PairedClock(Callback):
    """Lightning callback: each training batch's loop iteration (from the previous batch's end, or the
    fit's start), and after each batch past the warm-up one bare step on that batch, timed apart."""

    def __init__(self, device: str, warmup: int) -> None:
        super().__init__()
        self.device = device
        self.warmup = warmup
        self.resume = time.perf_counter()  # reset when the fit starts
        self.loops: list[float] = []
        self.bare: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        synchronize(self.device)
        self.loops.append(time.perf_counter() - self.resume)
        if batch_idx >= self.warmup:
            self.bare.append(_bare_step(pl_module, batch, self.device))
        self.resume = time.perf_counter()


def _bare_step(module, batch: dict, device: str) -> float:
    """Seconds of one optimisation step outside the Trainer: the training step's own path (losses,
    weighted total, backward, AdamW) on a batch already on the device."""
    optimizer = module.optimizers(use_pl_optimizer=False)
    synchronize(device)
    start = time.perf_counter()
    _, losses = module._losses(batch)
    optimizer.zero_grad()
    module.weighting.total(losses).backward()
    optimizer.step()
    synchronize(device)
    return time.perf_counter() - start


def _train_config(args: BenchArgs, root: Path, out: Path, model: str, k: int, path: str, device: str):
    from seqdeepipc.config import compose_train

    steps = args.warmup + args.fit_steps
    overrides = [
        f"model={model}",
        f"seq={k}",
        "profile=quick",
        f"speed={path}",
        f"data.root={root}",
        f"data.input_size=[{args.hw[0]},{args.hw[1]}]",
        "logger=none",
        "callbacks=none",
        "test=false",
        f"paths.log_dir={out}",
        f"paths.output_dir={out}",
        "trainer.max_epochs=1",
        f"trainer.limit_train_batches={steps}",
        "trainer.limit_val_batches=0",
        "+trainer.enable_progress_bar=false",
        "+trainer.enable_checkpointing=false",
        f"trainer.accelerator={'gpu' if device == 'cuda' else 'cpu'}",
    ]
    return compose_train(overrides)


def warm_page_cache(root: Path, hw: tuple[int, int], chunk: int = 1 << 24) -> int:
    """Read the training split of ``root``'s packed caches at ``hw`` once (the OS keeps it in its page
    cache; the benchmark's fits read nothing else); the bytes read. A cache not packed yet is packed by
    the fit itself, cold."""
    from seqdeepipc.data.packed import cache_root

    read = 0
    for folder in sorted((cache_root(root) / "packed").glob(f"{hw[0]}x{hw[1]}-*")):
        for path in sorted(f for f in (folder / "train").rglob("*") if f.is_file()):
            with path.open("rb") as f:
                while block := f.read(chunk):
                    read += len(block)
    return read


def _fit_once(cfg, device: str, warmup: int) -> tuple[list[float], list[float]]:
    """One fit: (each batch's loop iteration in seconds, the first from the fit's start; the bare step
    after each batch past the warm-up)."""
    import lightning as L
    from hydra.utils import instantiate

    from seqdeepipc.training.build import apply_backend_switches, build_module

    L.seed_everything(0, workers=True)
    apply_backend_switches(cfg)  # the path's process-wide switches, as the train command sets them
    datamodule = instantiate(cfg.data)
    module = build_module(cfg, instantiate(cfg.model.net), Path(cfg.paths.output_dir))
    clock = PairedClock(device, warmup)
    trainer = instantiate(cfg.trainer, callbacks=[clock], logger=False)
    clock.resume = time.perf_counter()
    trainer.fit(module, datamodule=datamodule)
    return clock.loops, clock.bare


def bench_fit(args: BenchArgs) -> list[dict[str, Any]]:
    """``windows_per_s`` per device x model x K x path, interleaved; the warm-up, the overhead and the
    speed-up over ``reference``."""
    from seqdeepipc.benchmarks.pipeline import _generate

    records: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="seqdeepipc-fit-") as tmp:
        root = args.root_dir
        if root is None:
            root = Path(tmp) / "data"
            width, height = args.hw[1] * 2, args.hw[0] * 2
            _generate(root, (2, 1, 1), max(args.frames, 60), (width, height))
        for device in args.device:
            for model in args.models:
                for k in args.seq:
                    records.extend(_bench_cell(args, Path(root), Path(tmp), device, model, k))
    return records


def _bench_cell(args: BenchArgs, root: Path, tmp: Path, device: str, model: str, k: int) -> list[dict]:
    rates: dict[str, list[float]] = {p: [] for p in args.fit_paths}
    warmups: dict[str, list[float]] = {p: [] for p in args.fit_paths}
    overhead: dict[str, list[float]] = {p: [] for p in args.fit_paths}
    batch_windows: dict[str, int] = {}
    for round_ in range(args.train_repeats):
        for path in args.fit_paths:  # interleaved: a slow spell of a shared machine hits both paths
            cfg = _train_config(args, root, tmp / f"{path}-{round_}", model, k, path, device)
            warm_page_cache(root, args.hw)
            loops, bare = _fit_once(cfg, device, args.warmup)
            timed = loops[args.warmup :]
            if not timed:
                raise RuntimeError(
                    f"bench fit: {model} K={k} {path}: the training split gave {len(loops)} batches, fewer "
                    f"than warmup + fit_steps = {args.warmup + args.fit_steps}: generate more frames (frames=)"
                )
            windows = int(cfg.data.batch_size)
            batch_windows[path] = windows
            rates[path].append(windows * len(timed) / sum(timed))
            warmups[path].append(sum(loops[: args.warmup]))
            overhead[path].append(statistics.median([a / b for a, b in zip(timed, bare)]))
    common = {
        "model": model,
        "device": device,
        "size": "x".join(map(str, args.hw)),
        "threads": torch.get_num_threads(),
        "steps": args.fit_steps,
    }
    records = []
    for path in args.fit_paths:
        extra = {**common, "path": path, "batch": batch_windows[path]}
        rate = record("fit", k, rates[path], "windows/s", **extra)
        records.append({**rate, "windows_per_s": rate["median"]})
        records.append(record("fit_warmup", k, warmups[path], "s", **extra))
        records.append(record("fit_overhead", k, overhead[path], "x", **extra))
    if "reference" in rates and len(rates) > 1:
        for path in args.fit_paths:
            if path != "reference":
                ratio = [a / b for a, b in zip(rates[path], rates["reference"])]
                records.append(record("fit_speedup", k, ratio, "x", path=path, **common))
    return records

"""Control-step latency at batch 1: the full K-frame forward (eager, TorchScript) and streaming.

Streaming is what a robot runs: each control step encodes only the newest frame
(``encode_frame``), appends it to a cache of the last K encoded frames and calls ``decide`` on the
cache. With ``temporal_fusion="ema"`` ``decide`` runs the BEV encoder once on the EMA of the K cached
BEV maps; with ``"sum"`` each cached frame already holds its BEV features, so ``decide`` only sums.
The full forward instead re-encodes all K frames every step (the paper's 44 -> 16 frames/s).

``heads=`` picks the scripted artifacts: ``full`` (the net as exported by default) and/or ``drive``
(export ``heads=drive``: without the training-only decoders), each optionally with the export's
optimisations (``drive+freeze``, ``drive+fold+channels_last``). They are timed in the same interleaved
rounds, and each one's latency over the full artifact's in the same round gives a ``ratio_to_full``
record (per-round ratios: median / min / max).
"""

from __future__ import annotations

import statistics
from collections import deque
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from seqdeepipc.benchmarks import models
from seqdeepipc.benchmarks.args import BenchArgs, split_heads
from seqdeepipc.benchmarks.common import Variant, profile_table, record, time_interleaved
from seqdeepipc.benchmarks.inputs import frame_inputs, random_batch, to_device
from seqdeepipc.export.drive import export_net, script_for_export

SCRIPTED_EXTRA_WARMUP = 2  # the profiling executor specialises the graph on its first calls
STREAM_POOL = 4  # distinct frames cycled through, so each step sees a new frame


class StreamingStep:
    """One control step with a cache of the last ``k`` encoded frames (oldest first).

    Args:
        net: an eager or scripted net (anything with ``encode_frame`` and ``decide``).
        k: frames per decision. Until ``k`` frames have arrived, the oldest one stands in for the
            missing ones (a runtime's start-up rule; the benchmark times only full caches).
    """

    def __init__(self, net: Any, k: int) -> None:
        if k < 1:
            raise ValueError(f"StreamingStep: k must be >= 1, got {k}")
        self.net = net
        self.k = k
        self.cache: deque[dict[str, Tensor]] = deque(maxlen=k)

    def __call__(
        self, rgb: Tensor, points: Tensor, depth: Tensor, route_points: Tensor, speed: Tensor, command: Tensor
    ) -> dict[str, Tensor]:
        self.cache.append(self.net.encode_frame(rgb, points, depth))
        frames = list(self.cache)
        frames = [frames[0]] * (self.k - len(frames)) + frames
        return self.net.decide(frames, route_points, speed, command)


def _decide_inputs(net: Any, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    empty = torch.zeros(0, device=batch["rgb"].device)
    route_points = batch["route_points"] if net.reads_route_points else empty
    speed = batch["speed"] if net.reads_speed else empty
    command = (
        batch["command"] if net.reads_command else torch.zeros(0, dtype=torch.int64, device=empty.device)
    )
    return route_points, speed, command


def streaming_runner(net: Any, flags: Any, k: int, device: str, size: tuple[int, int], variant: Variant):
    """A no-argument callable doing one streaming step on a new frame each call (cache pre-filled)."""
    pool = to_device(random_batch(1, STREAM_POOL, size, seed=1), device)
    frames = [frame_inputs(pool, i, flags.reads_points, flags.reads_depth) for i in range(STREAM_POOL)]
    frames = [(variant.frame(rgb), points, depth) for rgb, points, depth in frames]
    rest = _decide_inputs(flags, pool)
    step = StreamingStep(net, k)
    counter = iter(range(10**9))

    def run() -> dict[str, Tensor]:
        rgb, points, depth = frames[next(counter) % STREAM_POOL]
        with torch.no_grad(), variant.autocast(device):
            return step(rgb, points, depth, *rest)

    for _ in range(k):  # fill the cache
        run()
    return run


def _full_runner(net: Any, k: int, device: str, size: tuple[int, int], variant: Variant):
    batch = to_device(random_batch(1, k, size, seed=1), device)

    def run() -> dict[str, Tensor]:
        with torch.no_grad(), variant.autocast(device):
            return net(batch)

    return run


def _extras(args: BenchArgs, model: str, device: str, variant: Variant, fusion: str | None) -> dict[str, Any]:
    extra: dict[str, Any] = {
        "model": model,
        "device": device,
        "batch": 1,
        "size": "x".join(map(str, args.hw)),
    }
    extra["variant"] = variant.name
    if fusion is not None:
        extra["fusion"] = fusion
    extra["threads"] = torch.get_num_threads()
    return extra


def _profile_path(args: BenchArgs, *parts: Any) -> Path:
    return args.out_dir / "profiles" / ("_".join(str(p) for p in parts if p is not None) + ".txt")


def _artifact(model: str, size: tuple[int, int], device: str, fusion: str | None, layout: str, label: str):
    """The scripted net an export of ``label`` writes: ``full`` is the shared scripted net; ``drive`` and
    the optimised ones are built by the export's own functions (:mod:`seqdeepipc.export.drive`)."""
    if label == "full":
        return models.get_scripted(model, size, device, fusion, layout).eval()
    heads, optimize = split_heads(label)
    net = models.get_net(model, size, device, fusion, layout).eval()
    return script_for_export(export_net(net, heads), optimize).eval()


def _heads_fields(label: str) -> dict[str, str]:
    heads, optimize = split_heads(label)
    return {"heads": heads, "optimize": "+".join(optimize) or "none"}


def _ratio_records(
    of: str, times: dict[tuple, list[float]], extras: dict[tuple, dict]
) -> list[dict[str, Any]]:
    """Each artifact's latency over the full artifact's in the same round (keys (mode, k, label))."""
    records = []
    for key, values in times.items():
        mode, k, label = key
        full = times.get((mode, k, "full"))
        if label == "full" or full is None:
            continue
        ratios = [v / f for v, f in zip(values, full)]
        extra = dict(extras[key])
        extra.update(of=of, mode=mode, ms=statistics.median(values), full_ms=statistics.median(full))
        records.append(record("ratio_to_full", k, ratios, "x", **extra))
    return records


def _time(args: BenchArgs, device: str, runners: dict[tuple, Any]) -> dict[tuple, list[float]]:
    """Interleaved timing of runners keyed (mode, k, ...); scripted ones get extra warm-up calls first."""
    for key, run in runners.items():
        if key[0] == "torchscript":
            for _ in range(SCRIPTED_EXTRA_WARMUP):
                run()
    return time_interleaved(runners, device, args.warmup, args.repeats, args.min_time)


def _nets(args: BenchArgs, model: str, device: str, fusion: str | None, variant: Variant, modes, eager):
    """``(mode, heads label, net)`` of every net the ``modes`` time: the ``eager`` net once, the scripted
    artifact of each ``heads=`` label (built from the same shared eager net)."""
    for mode in modes:
        for label in args.heads if mode == "torchscript" else ["full"]:
            if mode == "torchscript":
                yield mode, label, _artifact(model, args.hw, device, fusion, variant.layout, label)
            else:
                yield mode, label, eager


def _timed_records(
    args: BenchArgs,
    device: str,
    runners: dict[tuple, Any],
    model: str,
    variant: Variant,
    fusion: str | None,
    streaming: bool,
) -> list[dict[str, Any]]:
    """Time ``runners`` (keys ``(mode, k, heads label)``) interleaved: a record each, its profile table
    when ``profile=true``, and each artifact's ratio to the full one. ``streaming``: the records are
    ``streaming`` steps of a ``mode``; otherwise full forwards, named by their mode."""
    times = _time(args, device, runners)
    extra = _extras(args, model, device, variant, fusion)
    records, extras = [], {}
    for key, run in runners.items():
        mode, k, label = key
        extras[key] = {**extra, **_heads_fields(label)}
        if streaming:
            what, fields = "streaming", {"mode": mode}
            parts = ("streaming", model, f"K{k}", fusion, mode, device, variant.name)
            title = f"streaming {mode} {model} K={k} fusion={fusion} {device} {variant.name}"
        else:
            what, fields = mode, {}
            parts = (mode, model, f"K{k}", device, variant.name)
            title = f"{mode} {model} K={k} {device} {variant.name}"
        records.append(record(what, k, times[key], "ms", **fields, **extras[key]))
        if args.profile:
            tag = None if label == "full" else label
            profile_table(run, device, _profile_path(args, *parts, tag), title + (f" {tag}" if tag else ""))
    return records + _ratio_records("streaming" if streaming else "torchscript", times, extras)


def _full_forward(args: BenchArgs, modes: list[str]) -> list[dict[str, Any]]:
    records = []
    for device in args.device:
        for model in args.models:
            fusion = "ema" if models.has_bev(model) else None
            for variant in (Variant(v) for v in args.variants_for(device)):
                # autocast inside TorchScript is experimental: the scripted runs stay float32
                run_modes = [m for m in modes if not (variant.bf16 and m == "torchscript")]
                if not run_modes:
                    continue
                eager = models.get_net(model, args.hw, device, fusion, variant.layout).eval()
                runners = {
                    (mode, k, label): _full_runner(net, k, device, args.hw, variant)
                    for mode, label, net in _nets(args, model, device, fusion, variant, run_modes, eager)
                    for k in args.seq
                }
                records += _timed_records(args, device, runners, model, variant, fusion, streaming=False)
    return records


def bench_eager(args: BenchArgs) -> list[dict[str, Any]]:
    """Full forward over K frames at batch 1, eager (ms per control step). When ``torchscript`` is
    asked for too, both are timed here, interleaved, so the comparison sees the same load."""
    return _full_forward(args, ["eager"] + (["torchscript"] if "torchscript" in args.what else []))


def bench_torchscript(args: BenchArgs) -> list[dict[str, Any]]:
    """Full forward over K frames at batch 1, ``torch.jit.script`` (ms per control step); nothing
    when ``eager`` is asked for too (``bench_eager`` times both)."""
    return [] if "eager" in args.what else _full_forward(args, ["torchscript"])


def bench_streaming(args: BenchArgs) -> list[dict[str, Any]]:
    """One streaming step (encode the new frame, decide on the K cached ones), eager and scripted,
    every K and mode of a net timed interleaved."""
    records = []
    for device in args.device:
        for model in args.models:
            for fusion in models.fusions_of(model, args.fusions):
                for variant in (Variant(v) for v in args.variants_for(device)):
                    flags = models.get_net(model, args.hw, device, fusion, variant.layout).eval()
                    modes = ["eager"] + ([] if variant.bf16 else ["torchscript"])
                    runners = {
                        (mode, k, label): streaming_runner(net, flags, k, device, args.hw, variant)
                        for mode, label, net in _nets(args, model, device, fusion, variant, modes, flags)
                        for k in args.seq
                    }
                    records += _timed_records(args, device, runners, model, variant, fusion, streaming=True)
    return records

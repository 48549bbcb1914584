"""What a model costs regardless of timing noise: parameters, GFLOPs per control step, peak memory.

GFLOPs come from ``torch.utils.flop_counter.FlopCounterMode`` (2 FLOPs per multiply-add; convolutions,
matmuls, linear layers and the GRU's matmuls; element-wise ops are not counted). ``step="forward"`` is
the full K-frame forward at batch 1, ``step="streaming"`` one streaming step (one new frame encoded,
``decide`` on K cached frames). Memory is the peak a control step (full forward, batch 1, after a
warm-up call) adds on top of what the process held before it (``PeakMemory``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode, conv_flop_count

from seqdeepipc.benchmarks import models
from seqdeepipc.benchmarks.args import BenchArgs
from seqdeepipc.benchmarks.common import PeakMemory, Variant, record
from seqdeepipc.benchmarks.inputs import random_batch, to_device
from seqdeepipc.benchmarks.latency import streaming_runner
from seqdeepipc.nets import count_parameters


def conv_backward_flops(
    grad_out_shape: list[int],
    x_shape: list[int],
    w_shape: list[int],
    _bias: Any,
    _stride: Any,
    _padding: Any,
    _dilation: Any,
    transposed: bool,
    _output_padding: Any,
    _groups: int,
    output_mask: list[bool],
    out_shape: Any = None,
    **kwargs: Any,
) -> int:
    """FLOPs of ``aten.convolution_backward``: each gradient asked for (input, weight) costs as many
    multiply-adds as the forward convolution.

    torch 2.14's own formula counts the weight gradient of a grouped convolution ``groups`` times too
    often (it drops the group division when it recasts the gradient as a convolution; fixed upstream
    in pytorch/pytorch#183405), which inflates the training FLOPs of the EfficientNet nets'
    depthwise convolutions about tenfold.
    """
    forward = conv_flop_count(x_shape, w_shape, grad_out_shape, transposed=transposed)
    return forward * (int(bool(output_mask[0])) + int(bool(output_mask[1])))


FLOP_FORMULAS = {torch.ops.aten.convolution_backward: conv_backward_flops}


def count_flops(fn: Callable[[], Any]) -> int:
    """FLOPs of one call of ``fn`` (forward and, if ``fn`` calls it, backward), by torch's FLOP counter
    with :func:`conv_backward_flops` in place of its convolution-backward formula."""
    counter = FlopCounterMode(display=False, custom_mapping=FLOP_FORMULAS)
    with counter:
        fn()
    return int(counter.get_total_flops())


def bench_cost(args: BenchArgs) -> list[dict[str, Any]]:
    """Parameters, forward and streaming GFLOPs per control step, and inference peak memory (MiB)."""
    records = []
    fp32 = Variant("fp32")
    size = "x".join(map(str, args.hw))
    for device in args.device:
        for model in args.models:
            net = models.get_net(model, args.hw, device, "ema" if models.has_bev(model) else None).eval()
            n = count_parameters(net)
            records.append(record("params", None, [n], "params", model=model, device=device))
            for k in args.seq:
                batch = to_device(random_batch(1, k, args.hw, seed=1), device)

                def forward(net=net, batch=batch):
                    with torch.no_grad():
                        return net(batch)

                # the counted call is also the warm-up: one-time allocations are not part of a step's peak
                gflop = count_flops(forward) / 1e9
                with PeakMemory(device) as peak:
                    forward()
                common = {"model": model, "device": device, "batch": 1, "size": size}
                records.append(record("gflops", k, [gflop], "GFLOP", step="forward", **common))
                if peak.mib is not None:
                    records.append(
                        record(
                            "memory", k, [peak.mib], "MiB", phase="inference", measure=peak.measure, **common
                        )
                    )
                for fusion in models.fusions_of(model, args.fusions):
                    stream_net = models.get_net(model, args.hw, device, fusion).eval()
                    run = streaming_runner(stream_net, stream_net, k, device, args.hw, fp32)
                    gflop = count_flops(run) / 1e9
                    extra = {"fusion": fusion} if fusion is not None else {}
                    records.append(record("gflops", k, [gflop], "GFLOP", step="streaming", **extra, **common))
    return records

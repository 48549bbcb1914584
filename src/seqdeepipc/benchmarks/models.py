"""The nets under test, built once per (model, fusion, size, device, layout) and reused across K and
benchmarks (K changes the inputs, not the net). ``clear()`` frees them at the end of a run."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from seqdeepipc.nets import build_net, get_spec

_NETS: dict[tuple, nn.Module] = {}
_SCRIPTED: dict[tuple, Any] = {}


def has_bev(model: str) -> bool:
    """The net has a BEV branch with a temporal_fusion switch (and a BEV grid that must match the input)."""
    return get_spec(model).has_bev


def fusions_of(model: str, fusions: list[str]) -> list[str | None]:
    """The temporal fusions to run for ``model``: the given ones for BEV nets, [None] for the others."""
    return list(fusions) if has_bev(model) else [None]


def net_options(model: str, size: tuple[int, int], fusion: str | None) -> dict[str, Any]:
    """Builder options: untrained (nothing downloads), BEV grid = input size, the requested fusion."""
    if not has_bev(model):
        return {}
    return {"bev_rows": size[0], "bev_cols": size[1], "temporal_fusion": fusion or "ema"}


def get_net(model: str, size: tuple[int, int], device: str, fusion: str | None = None, layout: str = "nchw"):
    """The eager net (shared: callers set train/eval mode themselves)."""
    key = (model, fusion if has_bev(model) else None, tuple(size), device, layout)
    if key not in _NETS:
        torch.manual_seed(0)
        net = build_net(model, **net_options(model, size, fusion)).to(device)
        if layout == "channels_last":
            net = net.to(memory_format=torch.channels_last)
        _NETS[key] = net
    return _NETS[key]


def get_scripted(
    model: str, size: tuple[int, int], device: str, fusion: str | None = None, layout: str = "nchw"
):
    """``torch.jit.script`` of the eager net (shares its parameters), in eval mode."""
    key = (model, fusion if has_bev(model) else None, tuple(size), device, layout)
    if key not in _SCRIPTED:
        import warnings

        net = get_net(model, size, device, fusion, layout).eval()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch.jit.script's deprecation notice
            _SCRIPTED[key] = torch.jit.script(net)
    return _SCRIPTED[key]


def clear() -> None:
    """Drop every cached net."""
    _NETS.clear()
    _SCRIPTED.clear()

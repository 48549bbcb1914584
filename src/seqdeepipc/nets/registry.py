"""Name -> builder registry, and the "paper" / "authors" values of each net's variant switches."""

from __future__ import annotations

import inspect
from typing import Any, Callable, Dict

from seqdeepipc.nets.aim_mt import aim_mt
from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.deepipc import deepipc
from seqdeepipc.nets.huang import huang
from seqdeepipc.nets.seq_deepipc import seq_deepipc

NETS: Dict[str, Callable[..., DrivingNet]] = {
    "seq_deepipc": seq_deepipc,
    "deepipc": deepipc,
    "aim_mt": aim_mt,
    "huang": huang,
}

# Every switch where the paper and the authors' code differ, per net (name -> (paper, authors)).
VARIANT_SWITCHES: Dict[str, Dict[str, tuple]] = {
    "seq_deepipc": {
        "rgb_order": ("rgb", "bgr"),
        "rgb_scale": ("imagenet", "imagenet_255"),
        "bev_grid": ("paper", "authors"),
        "temporal_fusion": ("ema", "sum"),
        "mgn_bottleneck": ("conv", "as_coded"),
    },
    "deepipc": {
        "rgb_order": ("rgb", "bgr"),
        "rgb_scale": ("imagenet", "imagenet_255"),
        "bev_grid": ("paper", "authors"),
        "temporal_fusion": ("ema", "sum"),
    },
    "aim_mt": {
        "rgb_order": ("rgb", "bgr"),
        "rgb_scale": ("imagenet", "imagenet_255"),
    },
    "huang": {
        "rgb_order": ("rgb", "bgr"),
        "rgb_scale": ("unit", "unit"),
    },
}
VARIANTS = ("paper", "authors")


def variant_options(name: str, variant: str) -> Dict[str, Any]:
    """The switch values of ``variant`` ("paper" or "authors") for net ``name``, as builder options."""
    if name not in NETS:
        raise ValueError(f"unknown net {name!r}; expected one of {sorted(NETS)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {list(VARIANTS)}")
    column = VARIANTS.index(variant)
    return {switch: values[column] for switch, values in VARIANT_SWITCHES[name].items()}


def build_net(name: str, **options: Any) -> DrivingNet:
    """Build net ``name`` ("seq_deepipc", "deepipc", "aim_mt", "huang") from flat builder options.

    ``build_net(net.name, **net.config)`` rebuilds an equal architecture.
    """
    if name not in NETS:
        raise ValueError(f"unknown net {name!r}; expected one of {sorted(NETS)}")
    builder = NETS[name]
    known = list(inspect.signature(builder).parameters)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"build_net({name!r}): unknown options {unknown}; the options are {known}")
    return builder(**options)

"""Self-describing checkpoints: rebuild a trained network from its file alone (no Hydra, no configs).

A training checkpoint (``best.ckpt``, ``last.ckpt``) carries a ``seqdeepipc`` section written by
``NavModule.on_save_checkpoint``: the model name and its full build options, the input spec (K, frame
gaps, input size, channel order), the training protocol, the dataset fingerprint and the MLflow run.
Everything is read with ``torch.load(weights_only=True)``: no pickle.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

BUNDLE_KEY = "seqdeepipc"
BUNDLE_VERSION = 1
NET_PREFIX = "net."


def read_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    info = ckpt.get(BUNDLE_KEY) if isinstance(ckpt, dict) else None
    if info is None:
        raise ValueError(f"{path}: not a seqdeepipc checkpoint (no '{BUNDLE_KEY}' section)")
    version = info.get("version", 1)
    if version > BUNDLE_VERSION:
        raise ValueError(
            f"{path}: checkpoint bundle version {version} is newer than this seqdeepipc reads ({BUNDLE_VERSION}); "
            "upgrade seqdeepipc"
        )
    return ckpt


def read_bundle(path: str | Path) -> dict:
    """The ``seqdeepipc`` section of a checkpoint."""
    return read_checkpoint(path)[BUNDLE_KEY]


def net_state_dict(ckpt: dict) -> dict[str, torch.Tensor]:
    """The network's weights inside a Lightning checkpoint (the module holds the net as ``net``)."""
    return {k[len(NET_PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(NET_PREFIX)}


def load(path: str | Path) -> nn.Module:
    """The trained network of a checkpoint, in eval mode, loaded strictly.

    A missing, unexpected or mis-shaped tensor is refused with the key named.
    """
    from .nets import build_net

    ckpt = read_checkpoint(path)
    info = ckpt[BUNDLE_KEY]
    net = build_net(info["net_name"], **info["net_config"])
    load_strict(net, net_state_dict(ckpt), source=str(path))
    net.input_spec = dict(info.get("input_spec", {}))
    return net.eval()


def load_strict(net: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """``load_state_dict(strict=True)`` with one error that names every offending key."""
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing keys: {', '.join(missing[:10])}" + (" …" if len(missing) > 10 else ""))
        if unexpected:
            parts.append(
                f"unexpected keys: {', '.join(unexpected[:10])}" + (" …" if len(unexpected) > 10 else "")
            )
        for k in shapes[:10]:
            parts.append(
                f"{k}: checkpoint shape {tuple(state[k].shape)}, network expects {tuple(own[k].shape)}"
            )
        raise ValueError(
            f"{source}: refusing a partial load of {getattr(net, 'name', type(net).__name__)}: "
            + "; ".join(parts)
        )
    net.load_state_dict(state, strict=True)

"""Self-describing checkpoints: rebuild a trained network from its file alone (no Hydra, no configs).

A training checkpoint (``best.ckpt``, ``last.ckpt``) carries a ``seqdeepipc`` section written by
``NavModule.on_save_checkpoint``: the model name and its full build options, the input spec (K, frame
gaps, input size, channel order), the training protocol, the dataset fingerprint and the MLflow run.
Everything is read with ``torch.load(weights_only=True)`` (through :mod:`seqdeepipc.nets.checkpoint_io`, whose
errors name the file and what is wrong with it): no pickle.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from seqdeepipc.nets.checkpoint_io import check_keys, load_checkpoint

BUNDLE_KEY = "seqdeepipc"  # the section NavModule.on_save_checkpoint (lit.py) writes with these two
BUNDLE_VERSION = 1
NET_PREFIX = "net."
CHECKPOINT = "a seqdeepipc training checkpoint (.ckpt, written by seqdeepipc.train)"
RETRAIN = "re-copy it, or re-run training"
NET_FIELDS = ("net_name", "net_config")  # what rebuilding the network reads from the section


def read_checkpoint(path: str | Path, require: tuple[str, ...] = (), purpose: str = "") -> dict:
    """The whole checkpoint; ``require``: top-level keys the caller needs (``purpose`` says what for)."""
    path = Path(path)
    ckpt = load_checkpoint(path, what=CHECKPOINT, remedy=RETRAIN)
    info = ckpt.get(BUNDLE_KEY)
    if not isinstance(info, dict):
        raise ValueError(
            f"{path}: not a seqdeepipc checkpoint (no '{BUNDLE_KEY}' section; {_what_it_is(ckpt)})"
        )
    version = info.get("version", 1)
    if not isinstance(version, int):
        raise ValueError(f"{path}: field '{BUNDLE_KEY}.version' is {version!r}, expected an integer")
    if version > BUNDLE_VERSION:
        raise ValueError(
            f"{path}: checkpoint bundle version {version} is newer than this seqdeepipc reads ({BUNDLE_VERSION}); "
            "upgrade seqdeepipc"
        )
    check_keys(path, ckpt, require, purpose, CHECKPOINT)
    require_fields(path, info, NET_FIELDS)
    return ckpt


def read_bundle(path: str | Path, require: tuple[str, ...] = (), purpose: str = "") -> dict:
    """The ``seqdeepipc`` section of a checkpoint."""
    return read_checkpoint(path, require, purpose)[BUNDLE_KEY]


def require_fields(path: str | Path, info: dict, fields: tuple[str, ...]) -> None:
    """ValueError naming the file and every field of the ``seqdeepipc`` section it lacks."""
    missing = [f for f in fields if f not in info]
    if missing:
        raise ValueError(
            f"{path}: the '{BUNDLE_KEY}' section lacks {', '.join(repr(f) for f in missing)}; it has "
            f"{', '.join(repr(k) for k in info) or 'nothing'}"
        )


def _what_it_is(ckpt: dict) -> str:
    """A hint for a readable dict that is not a training checkpoint."""
    if ckpt.get("format") == "seqdeepipc-net":
        return "it is a seqdeepipc net file: read it with seqdeepipc.nets.load_net"
    if ckpt and all(isinstance(v, torch.Tensor) for v in ckpt.values()):
        return (
            "it is a bare state dict (an authors' .pth?): convert it with python -m seqdeepipc.nets.convert"
        )
    keys = ", ".join(repr(k) for k in list(ckpt)[:8])
    return f"its keys: {keys}" if keys else "it is an empty dict"


def net_state_dict(ckpt: dict) -> dict[str, torch.Tensor]:
    """The network's weights inside a Lightning checkpoint (the module holds the net as ``net``)."""
    return {k[len(NET_PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(NET_PREFIX)}


def load(path: str | Path) -> nn.Module:
    """The trained network of a checkpoint, in eval mode, loaded strictly.

    A missing, unexpected or mis-shaped tensor is refused with the key named.
    """
    from seqdeepipc.nets import build_net

    ckpt = read_checkpoint(path, require=("state_dict",), purpose="for the network's weights")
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

"""The drive artifact (``heads=drive``): only what drives the robot, for the onboard runtime.

A network computes more than the runtime reads: the runtime drives from ``waypoints`` (PID) and
``control`` (the MLP head), while some decoders exist only to give a training loss its target
(multi-task learning). ``heads=drive`` exports the network with those decoders left out: each one is
replaced by :class:`LeftOut` (no weights, an empty tensor instead of its map) and :class:`DriveNet`
drops the outputs they made. Whatever still drives is computed by the same modules in the same order,
so every output the drive artifact keeps equals the full artifact's bit for bit (``tests/test_export_drive.py``).

What each registered network needs to drive, from its ``encode_frame`` / ``decide`` (each net class
declares the training-only modules in ``TRAINING_ONLY_HEADS``, :func:`training_only`; the same-input
variants build the same classes):

- Seq-DeepIPC: RGB encoder -> segmentation decoder -> BEV projection of the points with the
  predicted classes -> BEV encoder, fusion, GRU waypoints, command heads. The **depth decoder** feeds
  only the depth loss: left out (its ``depth`` output too). The segmentation stays: the BEV needs it.
- DeepIPC: the same without a depth decoder: nothing is training-only, the drive artifact equals the full one.
- AIM-MT (and ``aim_mt_si``): ResNet-34 -> layer4 summed over K -> neck -> GRU waypoints. The
  **segmentation and depth decoders** feed only their losses: both left out (``seg``, ``depth``).
- Huang et al. (and ``huang_si``): ResNet-50 on RGB-D -> layer4 summed -> command heads. The
  **segmentation decoder** feeds only its loss: left out (``seg``).
- Blind: reads no frame and has no decoder: nothing to leave out.

``optimize`` (both head sets; default none): ``freeze`` = :func:`torch.jit.freeze` without the
numerics-changing folds (weights become constants, calls are inlined, dead code such as an unused
decoder input goes; outputs unchanged), ``fold`` = freeze with its conv-BN / conv-add folds (changes
rounding), ``channels_last`` = the convolution weights (and so the activations) in NHWC (other kernels:
changes rounding). Whatever rounding changes is checked against the eager network like any export
(max abs diff <= the tolerance, 1e-5) and the manifest names the optimisations.
"""

# no "from __future__ import annotations": TorchScript reads DriveNet's class annotation as a type
import copy
from typing import Any, Dict, List, Mapping, Sequence

import torch
from torch import Tensor, nn

from seqdeepipc.errors import InputError

HEADS = ("full", "drive")
OPTIMIZATIONS = ("freeze", "fold", "channels_last")
# the outputs the onboard runtime reads (seqdeepipc.runtime.navigator): what a drive artifact must keep
DRIVING_OUTPUTS = ("waypoints", "control")
# the methods the runtime calls besides forward (kept by freezing)
EXPORTED_METHODS = ["encode_frame", "decide"]


def training_only(net: nn.Module) -> Dict[str, str]:
    """The modules of ``net`` that feed only a training loss -> the output each makes: its class's
    ``TRAINING_ONLY_HEADS`` (declared in the net file; none declared = nothing is training-only), less
    the modules this net does not have (DeepIPC's depth decoder is None)."""
    declared = dict(getattr(type(net), "TRAINING_ONLY_HEADS", {}) or {})
    present = {m: o for m, o in declared.items() if isinstance(getattr(net, m, None), nn.Module)}
    unknown = [o for o in present.values() if o not in net.tasks]
    if unknown:
        raise ValueError(f"{net.name}: TRAINING_ONLY_HEADS names outputs {unknown} the net does not have")
    return present


class LeftOut(nn.Module):
    """Stands in for a training-only decoder: no weights, an empty tensor instead of its map.

    The signature is the decoders' (``UNetDecoder.forward(neck, skips)``), so the network's own
    ``encode_frame`` runs unchanged around it."""

    def forward(self, neck: Tensor, skips: List[Tensor]) -> Tensor:
        # reads neither input, so a frozen graph drops what only fed the decoder (dead code); the
        # empty map is dropped from the outputs, its device does not matter
        return torch.zeros(0)


class DriveNet(nn.Module):
    """A network with its training-only decoders replaced by :class:`LeftOut`, and its ``forward`` /
    ``decide`` without their outputs. ``encode_frame`` is the network's own (the left-out maps are
    empty tensors in the per-frame cache; ``decide`` stacks them before they are dropped).

    Args:
        net: the network whose decoders are already replaced (see :func:`drive_net`).
        left_out: the output keys to drop.
    """

    left_out: List[str]  # typed for TorchScript (an empty list has no element type to infer)

    def __init__(self, net: nn.Module, left_out: Sequence[str]) -> None:
        super().__init__()
        self.net = net
        self.left_out = [str(k) for k in left_out]
        # what the exporters read from a network (not used by the scripted methods)
        self.name = str(net.name)
        self.input_keys = tuple(net.input_keys)

    def keep(self, out: Dict[str, Tensor]) -> Dict[str, Tensor]:
        kept: Dict[str, Tensor] = {}
        for key, value in out.items():
            if key not in self.left_out:
                kept[key] = value
        return kept

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """The network's ``encode_frame`` (the left-out decoders give empty tensors)."""
        return self.net.encode_frame(rgb, points, depth)

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """The network's ``decide`` without the left-out outputs."""
        return self.keep(self.net.decide(frames, route_points, speed, command))

    def forward(self, batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        """The network's ``forward`` without the left-out outputs."""
        return self.keep(self.net(batch))


def drive_net(net: nn.Module) -> DriveNet:
    """A copy of ``net`` (eval mode) that computes only what drives; ``net`` itself is not changed."""
    left_out = training_only(net)
    copied = copy.deepcopy(net).eval()
    for module in left_out:
        setattr(copied, module, LeftOut())
    kept = [t for t in net.tasks if t not in left_out.values()]
    if not any(t in kept for t in DRIVING_OUTPUTS):
        raise InputError(f"heads=drive: {net.name} would keep none of {DRIVING_OUTPUTS}")
    return DriveNet(copied, list(left_out.values())).eval()


def export_net(net: nn.Module, heads: str) -> nn.Module:
    """The eager network an export of ``heads`` scripts: ``net`` itself (full) or :func:`drive_net`."""
    if heads not in HEADS:
        raise InputError(f"heads must be one of {HEADS}, got {heads!r}")
    return net if heads == "full" else drive_net(net)


def check_optimize(optimize: Sequence[str]) -> List[str]:
    """The optimisations, checked: known names, no duplicates, ``freeze`` and ``fold`` not both."""
    names = [str(o) for o in optimize]
    unknown = [o for o in names if o not in OPTIMIZATIONS]
    if unknown or len(set(names)) != len(names) or {"freeze", "fold"} <= set(names):
        raise InputError(
            f"optimize must list some of {OPTIMIZATIONS} once each (freeze or fold, not both); got {names}"
        )
    return [o for o in OPTIMIZATIONS if o in names]  # a canonical order


def script_for_export(net: nn.Module, optimize: Sequence[str] = ()) -> torch.jit.ScriptModule:
    """``torch.jit.script`` of ``net`` (``forward``, ``encode_frame``, ``decide``) with the optimisations:
    ``channels_last`` converts a copy's 4-D weights first, ``freeze`` / ``fold`` freeze the scripted
    module keeping the exported methods (``fold`` also folds conv-BN, changing rounding)."""
    import warnings

    optimize = check_optimize(optimize)
    if "channels_last" in optimize:
        net = copy.deepcopy(net).to(memory_format=torch.channels_last)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        scripted = torch.jit.script(net)
        if "freeze" in optimize or "fold" in optimize:
            scripted = torch.jit.freeze(
                scripted.eval(), preserved_attrs=EXPORTED_METHODS, optimize_numerics="fold" in optimize
            )
    return scripted


def outputs_of(net: nn.Module) -> List[str]:
    """The outputs of a network (its tasks), minus what a :class:`DriveNet` leaves out, in schema order."""
    if isinstance(net, DriveNet):
        return [t for t in net.net.tasks if t not in net.left_out]
    return list(net.tasks)


def heads_section(source_net: nn.Module, heads: str, optimize: Sequence[str]) -> Dict[str, Any]:
    """The manifest's ``heads``: which head set the artifact holds, its outputs and what was left out."""
    from seqdeepipc.nets import count_parameters

    left_out = training_only(source_net) if heads == "drive" else {}
    params = sum(count_parameters(getattr(source_net, m), trainable_only=False) for m in left_out)
    return {
        "kind": heads,
        "outputs": [t for t in source_net.tasks if t not in left_out.values()],
        "left_out": {"modules": list(left_out), "outputs": list(left_out.values()), "parameters": params},
        "optimize": list(check_optimize(optimize)),
    }


def restrict(outputs: Mapping[str, Tensor], keys: Sequence[str]) -> Dict[str, Tensor]:
    """The entries of ``outputs`` named in ``keys``."""
    return {k: v for k, v in outputs.items() if k in keys}

"""The training step of a clip batch (``data.clips``): each distinct frame encoded and decoded once.

Every registry network splits into ``encode_frame`` (one frame) and ``decide`` (the K encoded frames
of a window: fusion, planning, control), the split the onboard runtime caches by. Here the N distinct
frames of a batch go through ``encode_frame`` as one batch, each window's K slots gather their
frames' features, and ``decide`` runs per window. In eval mode the outputs equal ``net(batch)``'s
(tested); in train mode batch normalisation sees the N distinct frames at once instead of B per slot.

Perception losses (``perception_frames``):

- ``"distinct"`` (the fast path): segmentation and depth are scored once per distinct frame, all N
  frames as one slot of :func:`training.losses.seg_loss` / ``depth_loss``;
- ``"per_window"`` (the authors' counting): scored on each window's K slots, as ``net(batch)`` would,
  so a frame shared by several windows counts once per window that shows it, up to K times.

Waypoint and control losses are per window either way.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

PERCEPTION_FRAMES = ("distinct", "per_window")
# the outputs encode_frame gives per frame that a loss scores
PER_FRAME_TARGETS = ("seg", "depth")
CLIP_KEYS = ("frame_first", "frame_inverse")


def check_perception_frames(value: str) -> str:
    if value not in PERCEPTION_FRAMES:
        raise ValueError(f"perception_frames must be one of {PERCEPTION_FRAMES}, got {value!r}")
    return value


def is_clip_batch(batch: dict) -> bool:
    return all(key in batch for key in CLIP_KEYS)


def distinct(x: Tensor, first: Tensor) -> Tensor:
    """The N distinct frames of a B x K x ... field."""
    return x.flatten(0, 1).index_select(0, first)


def clip_forward(
    net: nn.Module, inputs: dict[str, Tensor], channels_last: bool = False, encode=None, decide=None
):
    """(outputs as ``net(inputs)`` gives them, the per-frame outputs of the N distinct frames).

    ``encode`` / ``decide``: what runs ``net.encode_frame`` / ``net.decide`` (e.g. their compiled
    versions); a net that reads no camera frame (``blind``) decides from its measurements alone, with no
    per-frame outputs.
    """
    encode, decide = encode or net.encode_frame, decide or net.decide
    if "rgb" not in net.input_keys:
        return decide([], *decision_inputs(net, inputs)), {}
    first, inverse = inputs["frame_first"], inputs["frame_inverse"]
    rgb = inputs["rgb"]
    if rgb.dim() != 5 or tuple(inverse.shape) != tuple(rgb.shape[:2]):
        raise ValueError(
            f"clip batch: frame_inverse {list(inverse.shape)} must be the B x K of rgb {list(rgb.shape)}"
        )
    empty = torch.zeros(0, device=rgb.device)
    frames = {
        key: distinct(inputs[key], first) for key in ("rgb", "points", "depth") if key in net.input_keys
    }
    if channels_last:  # the distinct frames are a fresh copy: lay it out NHWC once
        frames = {key: x.contiguous(memory_format=torch.channels_last) for key, x in frames.items()}
    encoded = encode(frames["rgb"], frames.get("points", empty), frames.get("depth", empty))
    slots = [
        {name: t.index_select(0, inverse[:, j]) for name, t in encoded.items()}
        for j in range(inverse.shape[1])
    ]
    outputs = decide(slots, *decision_inputs(net, inputs))
    return outputs, encoded


def decision_inputs(net: nn.Module, inputs: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    """``route_points``, ``speed``, ``command`` for ``decide`` (empty where the net reads none)."""
    empty = torch.zeros(0, device=inputs["rgb"].device)
    route_points = inputs["route_points"] if net.reads_route_points else empty
    speed = inputs["speed"] if net.reads_speed else empty
    command = inputs["command"] if net.reads_command else empty.long()
    return route_points, speed, command


def clip_targets(outputs: dict[str, Tensor], encoded: dict[str, Tensor], batch: dict, perception_frames: str):
    """(outputs, batch) to score: with ``"distinct"`` the per-frame tasks hold the N distinct frames
    as one slot (N x 1 x ...), predictions and labels alike."""
    if check_perception_frames(perception_frames) == "per_window":
        return outputs, batch
    first = batch["frame_first"]
    scored, targets = dict(outputs), dict(batch)
    for task in PER_FRAME_TARGETS:
        if task in encoded and task in batch:
            scored[task] = encoded[task].unsqueeze(1)
            targets[task] = distinct(batch[task], first).unsqueeze(1)
    return scored, targets

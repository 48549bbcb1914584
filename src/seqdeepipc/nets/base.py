"""The interface every network shares: batch checks, the per-frame split and ``forward``.

``forward(batch)`` = ``encode_frame`` on each of the K frames (everything that depends on one frame
only; an onboard runtime caches these) + ``decide`` on the K cached frames (temporal fusion,
planning, control). Both are exported to TorchScript, so a scripted net keeps the split.
"""

from __future__ import annotations

from typing import Dict, List, Mapping, Sequence

import torch
from torch import Tensor, nn

TASKS = ("seg", "depth", "bev", "waypoints", "control")
BATCH_KEYS = ("rgb", "points", "depth", "route_points", "speed", "command")
# 5 stride-2 stages in every backbone: the decoders' skips line up only at multiples of 32
INPUT_MULTIPLE = 32


class DrivingNet(nn.Module):
    """Base of the four nets. Subclasses build their modules and implement ``encode_frame`` / ``decide``.

    Attributes:
        name: the registry name (``build_net(name, **config)`` rebuilds the net).
        config: the complete, JSON-serialisable builder options (set by the registry's builder wrapper).
        tasks: the outputs the net has (subset of ``TASKS``), in schema order.
        input_keys: the batch keys ``forward`` reads.
        mgn_params: task -> name of the parameter the authors' MGN takes gradient norms at.
        speed_dim: S of the batch's ``speed`` (0 when the net reads no speed).
    """

    __jit_ignored_attributes__ = ["config"]

    def __init__(
        self,
        name: str,
        tasks: Sequence[str],
        input_keys: Sequence[str],
        mgn_params: Mapping[str, str],
        speed_dim: int = 0,
    ) -> None:
        super().__init__()
        unknown = [t for t in tasks if t not in TASKS] + [k for k in input_keys if k not in BATCH_KEYS]
        if unknown:
            raise ValueError(f"{name}: unknown tasks / input keys {unknown}")
        self.name = name
        self.config = {}  # filled in by the registry's builder (not scripted: __jit_ignored_attributes__)
        self.tasks = tuple(tasks)
        self.input_keys = tuple(input_keys)
        self.mgn_params: Dict[str, str] = dict(mgn_params)
        self.speed_dim = int(speed_dim)
        self.reads_points = "points" in input_keys
        self.reads_depth = "depth" in input_keys
        self.reads_route_points = "route_points" in input_keys
        self.reads_speed = "speed" in input_keys
        self.reads_command = "command" in input_keys

    # ----------------------------------------------------------------------------------- checks
    def check_frame(self, rgb: Tensor) -> None:
        """One frame: B x 3 x H x W with H, W multiples of 32."""
        if rgb.dim() != 4 or rgb.shape[1] != 3:
            raise ValueError(self.name + ": rgb frame must be B x 3 x H x W, got " + str(list(rgb.shape)))
        if rgb.shape[2] % 32 != 0 or rgb.shape[3] % 32 != 0:  # INPUT_MULTIPLE (TorchScript takes no globals)
            raise ValueError(
                self.name
                + ": rgb height and width must be multiples of 32 (e.g. 128 x 256), got "
                + str(list(rgb.shape[2:]))
            )

    def check_route_inputs(self, route_points: Tensor, speed: Tensor, b: int) -> None:
        """The route inputs of a batch of ``b``: ``route_points`` B x 2 x 2 and, when the net reads one,
        ``speed`` B x ``speed_dim``."""
        if list(route_points.shape) != [b, 2, 2]:
            raise ValueError(
                self.name + ": route_points must be B x 2 x 2, got " + str(list(route_points.shape))
            )
        if self.speed_dim > 0 and list(speed.shape) != [b, self.speed_dim]:
            raise ValueError(
                self.name + ": speed must be B x " + str(self.speed_dim) + ", got " + str(list(speed.shape))
            )

    def rgbd(self, x: Tensor, depth: Tensor) -> Tensor:
        """``cat[x, depth]`` for an early-fusion stem: ``depth`` one B x 1 x H x W frame like ``x``, NaN
        holes read as 0 (the authors' Huang et al. loader)."""
        if (
            depth.dim() != 4
            or depth.shape[1] != 1
            or depth.shape[0] != x.shape[0]
            or depth.shape[2:] != x.shape[2:]
        ):
            raise ValueError(
                self.name + ": depth frame must be B x 1 x H x W like rgb, got " + str(list(depth.shape))
            )
        return torch.cat([x, torch.nan_to_num(depth.to(x.dtype), nan=0.0)], dim=1)

    def _check_key(self, batch: Dict[str, Tensor], key: str, expected: List[int], what: str) -> Tensor:
        if key not in batch:
            raise ValueError(self.name + ": batch lacks '" + key + "' (" + what + ")")
        value = batch[key]
        shape = list(value.shape)
        ok = len(shape) == len(expected)
        if ok:
            for got, want in zip(shape, expected):
                if want >= 0 and got != want:
                    ok = False
        if not ok:
            raise ValueError(
                self.name
                + ": batch '"
                + key
                + "' must be "
                + what
                + " "
                + str(expected)
                + ", got "
                + str(shape)
            )
        return value

    # ---------------------------------------------------------------------------------- forward
    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """Everything that depends on one frame only. Unused inputs may be empty tensors."""
        raise NotImplementedError

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """Fuse the K encoded frames (oldest first) and produce the outputs. Unused inputs may be empty."""
        raise NotImplementedError

    def forward(self, batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        """``batch``: the docs/batch.md schema (``rgb`` B x K x 3 x H x W RGB 0..255, ...) -> the outputs."""
        if "rgb" not in batch:
            raise ValueError(self.name + ": batch lacks 'rgb' (B x K x 3 x H x W)")
        rgb = batch["rgb"]
        if rgb.dim() != 5 or rgb.shape[2] != 3:
            raise ValueError(
                self.name + ": batch 'rgb' must be B x K x 3 x H x W, got " + str(list(rgb.shape))
            )
        b, k_frames, h, w = rgb.shape[0], rgb.shape[1], rgb.shape[3], rgb.shape[4]
        if k_frames < 1:
            raise ValueError(self.name + ": batch 'rgb' has no frames (K = 0)")
        empty = torch.zeros(0, device=rgb.device)
        points = empty
        depth = empty
        route_points = empty
        speed = empty
        command = torch.zeros(0, dtype=torch.int64, device=rgb.device)
        if self.reads_points:
            points = self._check_key(batch, "points", [b, k_frames, 2, h, w], "B x K x 2 x H x W")
        if self.reads_depth:
            depth = self._check_key(batch, "depth", [b, k_frames, 1, h, w], "B x K x 1 x H x W")
        if self.reads_route_points:
            route_points = self._check_key(batch, "route_points", [b, 2, 2], "B x 2 x 2")
        if self.reads_speed:
            speed = self._check_key(batch, "speed", [b, self.speed_dim], "B x S")
        if self.reads_command:
            command = self._check_key(batch, "command", [b], "B int64")
        frames: List[Dict[str, Tensor]] = []
        for k in range(k_frames):
            frame_points = points[:, k] if self.reads_points else empty
            frame_depth = depth[:, k] if self.reads_depth else empty
            frames.append(self.encode_frame(rgb[:, k], frame_points, frame_depth))
        return self.decide(frames, route_points, speed, command)


def count_parameters(net: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameter elements."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad or not trainable_only)

"""Building blocks shared by the four networks, with the authors' module structure.

The inner structure (attribute names, Sequential indices) is the authors' so that their state-dict
keys map onto ours by a prefix rename (``nets/checkpoints.py``):

- ``ConvBNReLU``: ``conv`` (3x3, bias) -> ``bn`` -> ReLU.
- ``ConvBlock``: ``conv_block0``, ``conv_block1``; the final block's ``conv_block1`` is a Sequential whose
  index 0 is the 1x1 output conv (key ``conv_block1.0.weight``) followed by its activation.
- ``UNetDecoder``: four ``ConvBlock``s with skips and a final block, bilinear x2 (align_corners) between.
- ``WaypointPlanner``: ``gru`` (GRUCell) and ``waypoint_head`` (the authors' ``pred_dwp``).
- ``CommandHeads``: ``branches`` (ModuleList), one head per command, picked per sample by ``gather``.
"""

from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RGB_ORDERS = ("rgb", "bgr")
# imagenet: /255 then ImageNet mean/std (what ImageNet weights expect);
# imagenet_255: ImageNet mean/std on the raw 0..255 values (authors' rb15, xr14, aim_mt);
# unit: /255 only (authors' huang)
RGB_SCALES = ("imagenet", "imagenet_255", "unit")
ACTIVATIONS = ("sigmoid", "relu", "none")


def check_choice(owner: str, field: str, value: object, choices: Sequence[object]) -> None:
    """Raise a ValueError naming ``owner``/``field`` when ``value`` is not one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{owner}: {field} must be one of {list(choices)}, got {value!r}")


def check_rgb_options(owner: str, order: str, scale: str) -> None:
    """A builder's ``rgb_order`` / ``rgb_scale`` (``RGB_ORDERS`` / ``RGB_SCALES``), refused by ``owner``'s name."""
    check_choice(owner, "rgb_order", order, RGB_ORDERS)
    check_choice(owner, "rgb_scale", scale, RGB_SCALES)


def check_control_dim(owner: str, control_dim: object) -> None:
    """The joystick nets' control sizes: 3 (x, y, theta) or 4 (lx, ly, rx, ry); anything else is refused."""
    if control_dim not in (3, 4):
        raise ValueError(
            f"{owner}: control_dim must be 3 (x, y, theta) or 4 (lx, ly, rx, ry), got {control_dim}"
        )


def check_route_point_scale(owner: str, scale: object) -> float:
    """Metres per GRU input unit of the route points: a positive finite number, returned as a float."""
    if (
        isinstance(scale, bool)
        or not isinstance(scale, (int, float))
        or not math.isfinite(scale)
        or scale <= 0
    ):
        raise ValueError(f"{owner}: route_point_scale must be a positive number, got {scale}")
    return float(scale)


def kaiming_init_(module: nn.Module) -> None:
    """The authors' init: kaiming-normal (ReLU gain, fan_in) on every Conv2d / Linear weight inside."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")


def up2(x: Tensor) -> Tensor:
    """The authors' shared ``nn.Upsample(scale_factor=2, mode='bilinear', align_corners=True)``."""
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)


def stack_frames(frames: List[Dict[str, Tensor]], key: str) -> Tensor:
    """Stack one per-frame output over K (dim 1): K tensors B x ... -> B x K x ..."""
    return torch.stack([frame[key] for frame in frames], dim=1)


def sum_frames(frames: List[Dict[str, Tensor]], key: str) -> Tensor:
    """Element-wise sum of one per-frame feature over the K frames (the authors' temporal fusion)."""
    total = frames[0][key]
    for k in range(1, len(frames)):
        total = total + frames[k][key]
    return total


class RgbPreprocess(nn.Module):
    """Turn a B x 3 x H x W RGB image (uint8 or float 0..255) into the encoder's input.

    Args:
        order: ``"rgb"`` keeps the channel order; ``"bgr"`` flips RGB -> BGR first, as the authors'
            nets saw cv2 images (their ImageNet mean/std are then applied to B, G, R in that order).
        scale: one of ``RGB_SCALES`` (see the module constants).
    """

    def __init__(self, order: str = "rgb", scale: str = "imagenet") -> None:
        super().__init__()
        check_rgb_options("RgbPreprocess", order, scale)
        self.order = order
        self.scale = scale
        self.flip_to_bgr = order == "bgr"
        self.divide_255 = scale in ("imagenet", "unit")
        self.normalise = scale in ("imagenet", "imagenet_255")
        # not persistent: constants, never part of a checkpoint
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def extra_repr(self) -> str:
        return f"order={self.order!r}, scale={self.scale!r}"

    def forward(self, rgb: Tensor) -> Tensor:
        if rgb.dim() != 4 or rgb.shape[1] != 3:
            raise ValueError("rgb must be B x 3 x H x W (RGB, 0..255), got " + str(list(rgb.shape)))
        x = rgb if rgb.is_floating_point() else rgb.to(torch.float32)
        if self.flip_to_bgr:
            x = x.flip(1)
        if self.divide_255:
            x = x / 255.0
        if self.normalise:
            x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        return x


class ConvBNReLU(nn.Module):
    """Conv2d 3x3 (stride 1, pad 1, bias) -> BatchNorm2d -> ReLU (the authors' ``ConvBNRelu``)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=1, padding=1, bias=True)
        self.bn = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU()

    def forward(self, x: Tensor) -> Tensor:
        return self.relu(self.bn(self.conv(x)))


def _activation(name: str) -> nn.Module:
    check_choice("ConvBlock", "activation", name, ACTIVATIONS)
    if name == "sigmoid":
        return nn.Sigmoid()
    if name == "relu":
        return nn.ReLU()
    return nn.Identity()


class ConvBlock(nn.Module):
    """Two ConvBNReLU (``in -> out -> out``); when ``final``: ConvBNReLU(in -> in) -> 1x1 conv -> activation.

    Kaiming-normal init on its convs, as the authors' blocks.
    """

    def __init__(self, in_channels: int, out_channels: int, final: bool = False, activation: str = "none"):
        super().__init__()
        if final:
            self.conv_block0: nn.Module = ConvBNReLU(in_channels, in_channels)
            self.conv_block1: nn.Module = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, kernel_size=1), _activation(activation)
            )
        else:
            self.conv_block0 = ConvBNReLU(in_channels, out_channels)
            self.conv_block1 = ConvBNReLU(out_channels, out_channels)
        kaiming_init_(self)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv_block1(self.conv_block0(x))


class UNetDecoder(nn.Module):
    """The authors' U-Net decoder: ``block3 .. block0`` with skips, then ``final`` at input resolution.

    ``neck = cat(up(deepest), skip_0)`` is built by the caller (shared by a net's decoders), then
    ``x = block3(neck)``, ``x = block_i(cat(up(x), skip))`` for the three remaining skips, and
    ``final(up(x))``.

    Args:
        deep_channels: channels of the deepest encoder map.
        skip_channels: channels of the four skips, deepest first.
        widths: output channels of block3, block2, block1, block0.
        n_out: output channels of the final 1x1 conv.
        activation: ``"sigmoid"`` (segmentation), ``"relu"`` (depth) or ``"none"``.
    """

    def __init__(
        self,
        deep_channels: int,
        skip_channels: Sequence[int],
        widths: Sequence[int],
        n_out: int,
        activation: str,
    ) -> None:
        super().__init__()
        if len(skip_channels) != 4 or len(widths) != 4:
            raise ValueError(
                f"UNetDecoder: skip_channels and widths need 4 entries, got {skip_channels} and {widths}"
            )
        s, w = list(skip_channels), list(widths)
        self.block3 = ConvBlock(deep_channels + s[0], w[0])
        self.block2 = ConvBlock(w[0] + s[1], w[1])
        self.block1 = ConvBlock(w[1] + s[2], w[2])
        self.block0 = ConvBlock(w[2] + s[3], w[3])
        self.final = ConvBlock(w[3], n_out, final=True, activation=activation)

    def forward(self, neck: Tensor, skips: List[Tensor]) -> Tensor:
        """``neck``: cat(up(deepest), skip_0); ``skips``: the three shallower skips, deepest first."""
        x = self.block3(neck)
        x = self.block2(torch.cat([up2(x), skips[0]], dim=1))
        x = self.block1(torch.cat([up2(x), skips[1]], dim=1))
        x = self.block0(torch.cat([up2(x), skips[2]], dim=1))
        return self.final(up2(x))


class WaypointPlanner(nn.Module):
    """GRU waypoint rollout: ``h = gru(cat[xy, context], h)``, ``xy += waypoint_head(h)``, N times.

    The context (route points, speed) is the same at every step and is not moved into the frame of
    the current ``xy``, as in the authors' code. Returns the B x N x 2 cumulative waypoints and the
    final hidden state (the input of the control heads).
    """

    def __init__(self, context_size: int, hidden_size: int, n_waypoints: int) -> None:
        super().__init__()
        if n_waypoints < 1:
            raise ValueError(f"WaypointPlanner: n_waypoints must be >= 1, got {n_waypoints}")
        self.gru = nn.GRUCell(2 + context_size, hidden_size)
        self.waypoint_head = nn.Linear(hidden_size, 2)
        self.context_size = context_size
        self.n_waypoints = n_waypoints

    def forward(self, hidden: Tensor, context: Tensor) -> Tuple[Tensor, Tensor]:
        if context.dim() != 2 or context.shape[1] != self.context_size:
            raise ValueError(
                "WaypointPlanner: context must be B x "
                + str(self.context_size)
                + ", got "
                + str(list(context.shape))
            )
        xy = torch.zeros(hidden.shape[0], 2, dtype=hidden.dtype, device=hidden.device)
        waypoints: List[Tensor] = []
        for _ in range(self.n_waypoints):
            hidden = self.gru(torch.cat([xy, context], dim=1), hidden)
            xy = xy + self.waypoint_head(hidden)
            waypoints.append(xy)
        return torch.stack(waypoints, dim=1), hidden


class CommandHeads(nn.Module):
    """One head per command; each sample takes the output of the head its command selects.

    The authors loop over the batch (``head[cmd[i]](x[i])``); here every head runs on the whole batch
    and ``gather`` picks per sample, which gives the same numbers. With a single branch the command is
    ignored (DeepIPC's one controller).
    """

    def __init__(self, branches: Sequence[nn.Module]) -> None:
        super().__init__()
        if len(branches) < 1:
            raise ValueError("CommandHeads: needs at least one branch")
        self.branches = nn.ModuleList(branches)
        self.n_commands = len(branches)

    def forward(self, x: Tensor, command: Tensor) -> Tensor:
        outputs: List[Tensor] = []
        for branch in self.branches:
            outputs.append(branch(x))
        if self.n_commands == 1:
            return outputs[0]
        stacked = torch.stack(outputs, dim=1)  # B x n_commands x C
        if command.dim() != 1 or command.shape[0] != x.shape[0]:
            raise ValueError(
                "command must be a B = "
                + str(x.shape[0])
                + " vector of ints, got "
                + str(list(command.shape))
            )
        if command.is_floating_point():
            raise ValueError("command must be an integer tensor (0 straight, 1 left, 2 right)")
        index = command.to(torch.int64)
        # checked on the CPU only (on an accelerator the check would wait for the device every step; an
        # out-of-range index fails in gather there)
        if index.device.type == "cpu" and (bool((index < 0).any()) or bool((index >= self.n_commands).any())):
            raise ValueError(
                "command values must be in 0.." + str(self.n_commands - 1) + ", got " + str(index)
            )
        index = index.view(-1, 1, 1).expand(-1, 1, stacked.shape[2])
        return stacked.gather(1, index).squeeze(1)


class ControlDenorm(nn.Module):
    """The authors' affine de-normalisation of a head output: ``u_i = out_i * scale_i + offset_i``.

    E.g. ``(2, 1, 2), (-1, 0, -1)`` for rb15 / huang (x, y, theta); ``(2, max_throttle), (-1, 0)`` for xr14.
    """

    def __init__(self, scale: Sequence[float], offset: Sequence[float]) -> None:
        super().__init__()
        if len(scale) != len(offset):
            raise ValueError(f"ControlDenorm: scale {scale} and offset {offset} differ in length")
        self.register_buffer("scale", torch.tensor([float(v) for v in scale]), persistent=False)
        self.register_buffer("offset", torch.tensor([float(v) for v in offset]), persistent=False)

    def extra_repr(self) -> str:
        return f"scale={self.scale.tolist()}, offset={self.offset.tolist()}"

    def forward(self, x: Tensor) -> Tensor:
        return x * self.scale.to(x.dtype) + self.offset.to(x.dtype)


def joystick_denorm(control_dim: int) -> ControlDenorm:
    """rb15 / huang de-normalisation: ``u0*2-1, u1, u2*2-1`` (and ``u3*2-1``, the commented-out 4th line)."""
    check_control_dim("joystick_denorm", control_dim)
    scale = [2.0, 1.0, 2.0, 2.0][:control_dim]
    offset = [-1.0, 0.0, -1.0, -1.0][:control_dim]
    return ControlDenorm(scale, offset)

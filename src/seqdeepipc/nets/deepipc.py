"""DeepIPC (Natan & Miura 2024), the authors' ``xr14``, and the architecture family Seq-DeepIPC extends.

Per frame: EfficientNet RGB encoder (features[0..8] one by one) -> U-Net segmentation decoder (and,
for Seq-DeepIPC, a depth decoder) on ``cat(up(f8), f5)`` with skips f3, f2, f1 -> BEV splat of the
point cloud with the predicted classes (no grad) -> EfficientNet BEV encoder (20-channel stem, kaiming
re-init). Over the K frames: the RGB f8 maps are summed; the BEV branch either sums the per-frame BEV
features (``temporal_fusion="sum"``, the authors) or EMA-smooths the BEV maps and encodes the result
once (``"ema"``, paper eq. ``bev_ema``). Fusion: Conv1x1 -> GAP -> Linear (no activations) gives the
GRU's initial state; the GRU rolls out N waypoints from ``[xy, rp1, rp2, speed]``; the control heads
read the final hidden state.

``preset="legged"`` is DeepIPC adapted to the legged robot as the paper did (GRU input 7, 5 waypoints,
3 command heads Linear(232 -> C) + ReLU). ``preset="xr14"`` is the wheelchair model as released
(GRU input 8 with two wheel speeds, 3 waypoints, one controller Linear(232 -> 136) -> Linear(136 -> 2)
-> ReLU, steering = c0 * 2 - 1, throttle = c1 * max_throttle, the 256 x 512 "xr14" BEV grid).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

import torch
from torch import Tensor, nn

from seqdeepipc.labels import N_CLASSES
from seqdeepipc.nets.base import INPUT_MULTIPLE, DrivingNet
from seqdeepipc.nets.bev import BevProjector, ema_fuse
from seqdeepipc.nets.blocks import (
    CommandHeads,
    ControlDenorm,
    RgbPreprocess,
    UNetDecoder,
    WaypointPlanner,
    check_choice,
    check_control_dim,
    check_rgb_options,
    check_route_point_scale,
    joystick_denorm,
    stack_frames,
    sum_frames,
    up2,
)
from seqdeepipc.nets.encoders import EfficientNetEncoder, Pretrained
from seqdeepipc.nets.registry import register_model

BEV_GRIDS = ("paper", "authors", "xr14")
TEMPORAL_FUSIONS = ("ema", "sum")
# How the fusion turns the f8 map into the GRU's initial state. "gap" is the authors' (Conv1x1 -> global
# average pool -> Linear): it keeps what the map holds, not where. "flatten" keeps every cell (Conv1x1 ->
# Linear over C x H/32 x W/32): the lane's place in the image survives (docs/variants.md).
FUSION_POOLS = ("gap", "flatten")
PRESETS = ("legged", "xr14")


class DeepIPC(DrivingNet):
    """The DeepIPC / Seq-DeepIPC network (module registration order = the authors', so the authors'
    parameter indices point at the same tensors).

    Args:
        identity: ``DrivingNet``'s name, tasks, input_keys and mgn_params (keywords, passed on).
        rgb_variant, bev_variant: EfficientNet variants of the RGB and BEV encoders.
        seg_widths: output channels of the segmentation decoder's block3..block0.
        depth_widths: the same for the depth decoder, or None for no depth head.
        fusion_width, hidden_size: fusion conv channels and GRU hidden size.
        speed_dim: S of the speed input (1 scalar speed, 2 wheel speeds).
        n_waypoints: GRU rollout steps.
        control_heads, control_denorm: the head(s) on the final hidden state and their de-normalisation.
        pretrained: the RGB encoder's weights (the BEV encoder is always kaiming-initialised).
        rgb_order, rgb_scale: input preprocessing (``RgbPreprocess``).
        bev_grid: ``BevProjector`` grid; bev_rows, bev_cols: its size (None = the grid's preset; the BEV
            must have the input image's H x W so both encoders end at the same feature size);
            temporal_fusion: ``"ema"`` or ``"sum"``; ema_alpha: EMA factor.
        route_point_scale: the route points (metres) are divided by it before the GRU; 1 = the authors.
            Map route points lie tens of metres away, far outside the GRU's input range (docs/variants.md).
        fusion_pool: ``"gap"`` (the authors) or ``"flatten"`` (``FUSION_POOLS``; the Linear then reads
            every cell of the bev_rows/32 x bev_cols/32 map, so its size is fixed by the BEV's).
    """

    # The modules that feed only a training loss -> the output each makes: ``export heads=drive`` leaves
    # them out (docs/deploy.md). The depth decoder (Seq-DeepIPC's) only; the seg decoder drives: its
    # classes place the points in the BEV.
    TRAINING_ONLY_HEADS = {"depth_decoder": "depth"}

    def __init__(
        self,
        *,
        rgb_variant: str,
        bev_variant: str,
        seg_widths: Sequence[int],
        depth_widths: Optional[Sequence[int]],
        fusion_width: int,
        hidden_size: int,
        speed_dim: int,
        n_waypoints: int,
        control_heads: CommandHeads,
        control_denorm: ControlDenorm,
        pretrained: Pretrained,
        rgb_order: str,
        rgb_scale: str,
        bev_grid: str,
        bev_rows: Optional[int],
        bev_cols: Optional[int],
        temporal_fusion: str,
        ema_alpha: float,
        route_point_scale: float = 1.0,
        fusion_pool: str = "gap",
        **identity: Any,
    ) -> None:
        super().__init__(speed_dim=speed_dim, **identity)
        name = self.name
        check_choice(name, "bev_grid", bev_grid, BEV_GRIDS)
        check_choice(name, "temporal_fusion", temporal_fusion, TEMPORAL_FUSIONS)
        check_choice(name, "fusion_pool", fusion_pool, FUSION_POOLS)
        if not 0.0 < float(ema_alpha) <= 1.0:
            raise ValueError(f"{name}: ema_alpha must be in (0, 1], got {ema_alpha}")
        scale = check_route_point_scale(name, route_point_scale)
        self.preprocess = RgbPreprocess(rgb_order, rgb_scale)
        self.rgb_encoder = EfficientNetEncoder(rgb_variant, in_channels=3, pretrained=pretrained)
        c = self.rgb_encoder.channels
        skips = [c[5], c[3], c[2], c[1]]
        self.seg_decoder = UNetDecoder(c[8], skips, seg_widths, N_CLASSES, activation="sigmoid")
        self.depth_decoder: Optional[UNetDecoder] = None
        if depth_widths is not None:
            self.depth_decoder = UNetDecoder(c[8], skips, depth_widths, 1, activation="relu")
        self.bev_projector = BevProjector(grid=bev_grid, n_classes=N_CLASSES, rows=bev_rows, cols=bev_cols)
        self.bev_encoder = EfficientNetEncoder(bev_variant, in_channels=N_CLASSES, kaiming_reinit=True)
        fused_in = c[8] + self.bev_encoder.channels[8]
        cells = 1
        if fusion_pool == "flatten":
            cells = (self.bev_projector.rows // INPUT_MULTIPLE) * (self.bev_projector.cols // INPUT_MULTIPLE)
        # the same four indices either way (fusion.0 / fusion.3 are the MGN parameters' names)
        self.fusion = nn.Sequential(
            nn.Conv2d(fused_in, fusion_width, kernel_size=1),
            nn.AdaptiveAvgPool2d(1) if fusion_pool == "gap" else nn.Identity(),
            nn.Flatten(),
            nn.Linear(fusion_width * cells, hidden_size),
        )
        self.planner = WaypointPlanner(
            context_size=4 + speed_dim, hidden_size=hidden_size, n_waypoints=n_waypoints
        )
        self.control_heads = control_heads
        self.control_denorm = control_denorm
        self.sum_bev_features = temporal_fusion == "sum"
        self.ema_alpha = float(ema_alpha)
        self.route_point_scale = scale

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """RGB features f8, seg (B x 20 x H x W), depth (Seq-DeepIPC), BEV map, and the per-frame BEV
        features when the fusion is ``"sum"``. ``depth`` is not read (the BEV uses ``points``)."""
        self.check_frame(rgb)
        feats = self.rgb_encoder(self.preprocess(rgb))
        neck = torch.cat([up2(feats[8]), feats[5]], dim=1)
        skips = [feats[3], feats[2], feats[1]]
        seg = self.seg_decoder(neck, skips)
        out: Dict[str, Tensor] = {"rgb_features": feats[8], "seg": seg}
        depth_decoder = self.depth_decoder
        if depth_decoder is not None:
            out["depth"] = depth_decoder(neck, skips)
        bev = self.bev_projector(seg, points)
        out["bev"] = bev
        if self.sum_bev_features:
            out["bev_features"] = self.bev_encoder(bev)[-1]
        return out

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """Sum RGB features over K, fuse the BEV branch, roll out the waypoints, run the control head."""
        if len(frames) == 0:
            raise ValueError(self.name + ": decide needs at least one encoded frame")
        rgb_features = sum_frames(frames, "rgb_features")
        bevs = stack_frames(frames, "bev")
        if self.sum_bev_features:
            bev_features = sum_frames(frames, "bev_features")
        else:
            bev_features = self.bev_encoder(ema_fuse(bevs, self.ema_alpha))[-1]
        if rgb_features.shape[2:] != bev_features.shape[2:]:
            raise ValueError(
                self.name
                + ": RGB features "
                + str(list(rgb_features.shape[2:]))
                + " and BEV features "
                + str(list(bev_features.shape[2:]))
                + " differ: the BEV grid (bev_rows x bev_cols = "
                + str([self.bev_projector.rows, self.bev_projector.cols])
                + ") must equal the image H x W"
            )
        hidden = self.fusion(torch.cat([rgb_features, bev_features], dim=1))
        self.check_route_inputs(route_points, speed, hidden.shape[0])
        rp = route_points / self.route_point_scale
        context = torch.cat([rp[:, 0], rp[:, 1], speed.to(hidden.dtype)], dim=1)
        waypoints, hidden = self.planner(hidden, context)
        control = self.control_denorm(self.control_heads(hidden, command))
        out: Dict[str, Tensor] = {"seg": stack_frames(frames, "seg")}
        if self.depth_decoder is not None:
            out["depth"] = stack_frames(frames, "depth")
        out["bev"] = bevs
        out["waypoints"] = waypoints
        out["control"] = control
        return out


# The head's output activation. "relu" is the authors' (rb15, xr14); with the de-normalisation 2u - 1 a
# unit that is off outputs -1 and gets no gradient back (measured: docs/learning_check.md). "sigmoid" is
# bounded and never dead; it has no parameters, so the state dict and the counts do not change.
CONTROL_ACTIVATIONS = ("relu", "sigmoid")


def control_activation_module(name: str) -> nn.Module:
    check_choice("command_heads", "control_activation", name, CONTROL_ACTIVATIONS)
    return nn.ReLU() if name == "relu" else nn.Sigmoid()


def command_heads(
    hidden_size: int, control_dim: int, n_commands: int, activation: str = "relu"
) -> CommandHeads:
    """rb15's ``mlp_controller``: ``n_commands`` x Sequential(Linear(hidden -> control_dim), ReLU)."""
    if n_commands < 1:
        raise ValueError(f"n_commands must be >= 1, got {n_commands}")
    return CommandHeads(
        [
            nn.Sequential(nn.Linear(hidden_size, control_dim), control_activation_module(activation))
            for _ in range(n_commands)
        ]
    )


@register_model(display="DeepIPC", row=30, cost=1.4)
def deepipc(
    *,
    preset: str = "legged",
    control_dim: Optional[int] = None,
    n_commands: Optional[int] = None,
    n_waypoints: Optional[int] = None,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "imagenet",
    bev_grid: Optional[str] = None,
    bev_rows: Optional[int] = None,
    bev_cols: Optional[int] = None,
    temporal_fusion: str = "ema",
    ema_alpha: float = 0.5,
    max_throttle: float = 1.0,
    control_activation: str = "relu",
    route_point_scale: float = 1.0,
    fusion_pool: str = "gap",
) -> DeepIPC:
    """Build DeepIPC: EfficientNet-B3 RGB encoder, B1 BEV encoder, fusion 2816 -> 384 -> 232.

    Args:
        preset: ``"legged"`` (paper's adaptation; default control_dim 3, n_commands 3, n_waypoints 5,
            bev_grid "paper") or ``"xr14"`` (as released; control_dim 2 = steering, throttle, one
            controller, n_waypoints 3, bev_grid "xr14", speed = two wheel speeds).
        control_dim: 3 (x, y, theta) or 4 (lx, ly, rx, ry) for "legged"; must be 2 (or None) for "xr14".
        n_commands: command heads for "legged"; must be 1 (or None) for "xr14".
        bev_rows, bev_cols: BEV size, None = the grid's (128 x 256; xr14 256 x 512); must equal the
            input image size.
        max_throttle: xr14's throttle scale (unused by "legged").
        control_activation: the control head's output activation, "relu" (as coded) or "sigmoid"
            (never dead; see ``CONTROL_ACTIVATIONS``).
        route_point_scale: metres per GRU input unit of the route points (1 = as coded).
        fusion_pool: "gap" (as coded) or "flatten" (keeps where things are; ``FUSION_POOLS``).
        Others: see ``DeepIPC``.
    """
    check_choice("deepipc", "preset", preset, PRESETS)
    check_rgb_options("deepipc", rgb_order, rgb_scale)
    check_choice("deepipc", "control_activation", control_activation, CONTROL_ACTIVATIONS)
    xr14 = preset == "xr14"
    if xr14:
        if control_dim not in (None, 2) or n_commands not in (None, 1):
            raise ValueError(
                f"deepipc: preset 'xr14' has one controller with 2 outputs (steering, throttle); "
                f"got control_dim={control_dim}, n_commands={n_commands}"
            )
        control_dim, n_commands = 2, 1
        n_waypoints = 3 if n_waypoints is None else n_waypoints
        bev_grid = "xr14" if bev_grid is None else bev_grid
        speed_dim = 2
        act = control_activation_module(control_activation)
        heads = CommandHeads([nn.Sequential(nn.Linear(232, 136), nn.Linear(136, 2), act)])
        denorm = ControlDenorm([2.0, float(max_throttle)], [-1.0, 0.0])
        input_keys = ("rgb", "points", "route_points", "speed")
    else:
        control_dim = 3 if control_dim is None else control_dim
        check_control_dim("deepipc", control_dim)
        n_commands = 3 if n_commands is None else n_commands
        n_waypoints = 5 if n_waypoints is None else n_waypoints
        bev_grid = "paper" if bev_grid is None else bev_grid
        speed_dim = 1
        heads = command_heads(232, control_dim, n_commands, control_activation)
        denorm = joystick_denorm(control_dim)
        input_keys = ("rgb", "points", "route_points", "speed", "command")
    # xr14 indices [335, 675]: the RGB head conv (last layer shared by the segmentation) and the fusion conv
    mgn = {
        "seg": "rgb_encoder.features.8.0.weight",
        "waypoints": "fusion.0.weight",
        "control": "fusion.0.weight",
    }
    net = DeepIPC(
        name="deepipc",
        tasks=("seg", "bev", "waypoints", "control"),
        input_keys=input_keys,
        mgn_params=mgn,
        rgb_variant="b3",
        bev_variant="b1",
        seg_widths=(136, 48, 32, 40),
        depth_widths=None,
        fusion_width=384,
        hidden_size=232,
        speed_dim=speed_dim,
        n_waypoints=int(n_waypoints),
        control_heads=heads,
        control_denorm=denorm,
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
        bev_grid=bev_grid,
        bev_rows=bev_rows,
        bev_cols=bev_cols,
        temporal_fusion=temporal_fusion,
        ema_alpha=ema_alpha,
        route_point_scale=route_point_scale,
        fusion_pool=fusion_pool,
    )
    # the preset's resolved values, so that the config rebuilds the same net whatever the preset
    net.config.update(
        control_dim=control_dim, n_commands=n_commands, n_waypoints=n_waypoints, bev_grid=bev_grid
    )
    return net

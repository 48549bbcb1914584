"""Seq-DeepIPC (Natan & Miura 2026), the authors' ``rb15``.

DeepIPC's architecture (``nets/deepipc.py``) with an EfficientNet-B0 RGB encoder, a depth decoder
beside the segmentation decoder (both on ``cat(up(f8), f5)``: 1392 -> 112, 152 -> 40, 64 -> 24,
40 -> 32, final 32 -> 20 sigmoid / 32 -> 1 ReLU), an EfficientNet-B0 BEV encoder (20 -> 32 stem,
kaiming re-init), fusion Conv1x1 2560 -> 320 -> GAP -> Linear 320 -> 192, GRUCell(7, 192) over
``[xy, rp1, rp2, speed]``, 5 waypoints, and 3 command heads Linear(192 -> C) + ReLU with the
de-normalisation ``u0*2-1, u1, u2*2-1`` (and ``u3*2-1`` for C = 4).
"""

from __future__ import annotations

from seqdeepipc.nets.blocks import check_choice, check_control_dim, check_rgb_options, joystick_denorm
from seqdeepipc.nets.deepipc import CONTROL_ACTIVATIONS, DeepIPC, command_heads
from seqdeepipc.nets.encoders import Pretrained
from seqdeepipc.nets.registry import register_model

MGN_BOTTLENECKS = ("conv", "as_coded")


class SeqDeepIPC(DeepIPC):
    """DeepIPC with the depth head and B0 encoders; built by ``seq_deepipc``."""


@register_model(display="Seq-DeepIPC", row=40, cost=1.0, proposed=True)
def seq_deepipc(
    *,
    control_dim: int = 3,
    n_commands: int = 3,
    n_waypoints: int = 5,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "imagenet",
    bev_grid: str = "paper",
    bev_rows: int | None = None,
    bev_cols: int | None = None,
    temporal_fusion: str = "ema",
    ema_alpha: float = 0.5,
    mgn_bottleneck: str = "conv",
    control_activation: str = "relu",
    route_point_scale: float = 1.0,
    fusion_pool: str = "gap",
) -> SeqDeepIPC:
    """Build Seq-DeepIPC (12,290,648 parameters with control_dim 3; 12,291,227 with 4 = Table 2).

    Args:
        control_dim: 3 (x, y, theta) or 4 (lx, ly, rx, ry).
        n_commands: command heads (0 straight, 1 left, 2 right).
        n_waypoints: GRU rollout steps.
        pretrained: RGB encoder weights (False, True = IMAGENET1K_V1, a weights name, a file path).
        rgb_order: "rgb" (paper) or "bgr" (authors: cv2 images).
        rgb_scale: "imagenet" (paper: /255 then ImageNet) or "imagenet_255" (authors: no /255).
        bev_grid: "paper" (+-16 m, floor) or "authors" (+-8 m, round).
        bev_rows, bev_cols: BEV size, None = 128 x 256; must equal the input image size.
        temporal_fusion: "ema" (paper: EMA of the BEV maps, encoded once) or "sum" (authors: sum of the
            per-frame BEV features).
        ema_alpha: the EMA factor in (0, 1] (the paper gives no value).
        mgn_bottleneck: "conv" (the RGB head conv ``features.8.0`` and the fusion conv, the xr14 pattern)
            or "as_coded" (rb15's indices [209, 500]: the head BN weight ``features.8.1`` and the fusion
            Linear ``fusion.3``).
        control_activation: the command heads' output activation, "relu" (as coded: a unit that is off
            gives -1 and no gradient) or "sigmoid" (never dead; same state dict).
        route_point_scale: metres per GRU input unit of the route points (1 = as coded; see ``DeepIPC``).
        fusion_pool: "gap" (as coded) or "flatten" (keeps where things are; ``nets.deepipc.FUSION_POOLS``).
    """
    check_rgb_options("seq_deepipc", rgb_order, rgb_scale)
    check_choice("seq_deepipc", "control_activation", control_activation, CONTROL_ACTIVATIONS)
    check_choice("seq_deepipc", "mgn_bottleneck", mgn_bottleneck, MGN_BOTTLENECKS)
    check_control_dim("seq_deepipc", control_dim)
    if mgn_bottleneck == "as_coded":
        perception, driving = "rgb_encoder.features.8.1.weight", "fusion.3.weight"
    else:
        perception, driving = "rgb_encoder.features.8.0.weight", "fusion.0.weight"
    mgn = {"seg": perception, "depth": perception, "waypoints": driving, "control": driving}
    return SeqDeepIPC(
        name="seq_deepipc",
        tasks=("seg", "depth", "bev", "waypoints", "control"),
        input_keys=("rgb", "points", "route_points", "speed", "command"),
        mgn_params=mgn,
        rgb_variant="b0",
        bev_variant="b0",
        seg_widths=(112, 40, 24, 32),
        depth_widths=(112, 40, 24, 32),
        fusion_width=320,
        hidden_size=192,
        speed_dim=1,
        n_waypoints=int(n_waypoints),
        control_heads=command_heads(192, int(control_dim), int(n_commands), control_activation),
        control_denorm=joystick_denorm(int(control_dim)),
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

"""AIM-MT reading Seq-DeepIPC's inputs (the paper's "variants of theirs that consume the same inputs").

The smallest change that lets AIM-MT see what Seq-DeepIPC sees, besides its own RGB and route points:

- depth (the point cloud as a range image) is early-fused: conv1 of the ResNet-34 takes
  ``cat[rgb, depth]`` (4 channels, NaN depth -> 0, as Huang et al.'s loader); with ``pretrained`` the
  ImageNet kernels fill the first three input channels and the depth channel starts at random;
- the speed joins the GRU input, ``[xy, rp1, rp2, speed]`` (GRUCell(7, 64)), as in DeepIPC.

Everything else (seg and depth U-Nets, neck, waypoints, no control head) is AIM-MT's. Its depth head now
predicts a map it also reads, so its depth MAE is not comparable with the other nets'.
"""

from __future__ import annotations

from seqdeepipc.nets.aim_mt import AimMT
from seqdeepipc.nets.blocks import RGB_ORDERS, RGB_SCALES, check_choice
from seqdeepipc.nets.encoders import Pretrained
from seqdeepipc.nets.registry import register_model


@register_model(display="AIM-MT (same inputs)", row=21, cost=1.7, study=False, base="aim_mt")
def aim_mt_si(
    *,
    n_waypoints: int = 5,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "imagenet",
    control_dim: int = 3,
) -> AimMT:
    """Build AIM-MT on RGB-D, route points and speed (27,970,391 parameters: aim_mt's 27,967,063 +
    64 x 7 x 7 for conv1's depth channel + 3 x 64 for the GRU's speed input column).

    The options are aim_mt's (``control_dim`` is the PID's, the net has no control head).
    """
    check_choice("aim_mt_si", "rgb_order", rgb_order, RGB_ORDERS)
    check_choice("aim_mt_si", "rgb_scale", rgb_scale, RGB_SCALES)
    if control_dim not in (3, 4):
        raise ValueError(f"aim_mt_si: control_dim must be 3 or 4, got {control_dim}")
    return AimMT(
        n_waypoints=int(n_waypoints),
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
        name="aim_mt_si",
        depth_input=True,
        speed_input=True,
    )

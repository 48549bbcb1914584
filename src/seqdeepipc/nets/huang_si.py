"""Huang et al. reading Seq-DeepIPC's inputs (the paper's "variants of theirs that consume the same inputs").

Huang et al. already read RGB-D and the command; the smallest change that adds the GNSS inputs is to
concatenate the two route points and the speed to the 2048-d pooled latent, so every command head
starts with Linear(2048 + 5 -> 256). Encoder, seg U-Net, heads and de-normalisation are otherwise
Huang et al.'s.
"""

from __future__ import annotations

from seqdeepipc.nets.blocks import RGB_ORDERS, RGB_SCALES, check_choice
from seqdeepipc.nets.encoders import Pretrained
from seqdeepipc.nets.huang import Huang
from seqdeepipc.nets.registry import register_model


# rgb_scale is "unit" in both variants, as for huang
@register_model(
    display="Huang et al. (same inputs)",
    row=11,
    cost=4.0,
    study=False,
    variant_keys=("rgb_order",),
    base="huang",
)
def huang_si(
    *,
    control_dim: int = 3,
    n_commands: int = 3,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "unit",
    n_waypoints: int = 5,
) -> Huang:
    """Build Huang et al. on RGB-D, route points, speed and command (74,957,149 parameters with
    control_dim 3, 74,957,200 with 4: huang's + 5 x 256 input weights in each of the 3 heads).

    The options are huang's (``n_waypoints`` accepted, no waypoints predicted).
    """
    check_choice("huang_si", "rgb_order", rgb_order, RGB_ORDERS)
    check_choice("huang_si", "rgb_scale", rgb_scale, RGB_SCALES)
    if n_commands < 1:
        raise ValueError(f"huang_si: n_commands must be >= 1, got {n_commands}")
    if control_dim not in (3, 4):
        raise ValueError(
            f"huang_si: control_dim must be 3 (x, y, theta) or 4 (lx, ly, rx, ry), got {control_dim}"
        )
    return Huang(
        control_dim=int(control_dim),
        n_commands=int(n_commands),
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
        name="huang_si",
        gnss_input=True,
    )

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

from seqdeepipc.nets import aim_mt  # noqa: F401  (registers the base model)
from seqdeepipc.nets.registry import register_variant

register_variant(
    "aim_mt_si",
    base="aim_mt",
    fixed={"depth_input": True, "speed_input": True},
    display="AIM-MT (same inputs)",
    row=21,
)

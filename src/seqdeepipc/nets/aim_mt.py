"""AIM-MT as the Seq-DeepIPC authors use it (``Seq-DeepIPC/aim_mt/model.py``).

AIM (TransFuser's image-only baseline) with segmentation and depth U-Nets: a ResNet-34 encoder shared
by the K frames (f0 = relu(bn1(conv1)), f1 = layer1(maxpool f0), f2..f4 = layer2..4), two U-Nets on
``cat(up(f4), f3)`` with skips f2, f1, f0 (768 -> 256, 384 -> 128, 192 -> 64, 128 -> 64, final 64 -> n;
seg sigmoid, depth ReLU), layer4 summed over K, a neck GAP -> 512 -> 256 -> 128 -> 64 with no
activations giving the GRU's initial state, GRUCell(6, 64) over ``[xy, rp1, rp2]`` (no speed) and
Linear(64, 2) for 5 waypoints. No control head: control comes from a PID on the waypoints elsewhere.
"""

from __future__ import annotations

from typing import Dict, List

import torch
from torch import Tensor, nn

from seqdeepipc.data.layout import N_CLASSES
from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.blocks import (
    RGB_ORDERS,
    RGB_SCALES,
    RgbPreprocess,
    UNetDecoder,
    WaypointPlanner,
    check_choice,
    stack_frames,
    sum_frames,
    up2,
)
from seqdeepipc.nets.encoders import Pretrained, ResNetEncoder
from seqdeepipc.nets.registry import register_model


class AimMT(DrivingNet):
    """AIM-MT (module registration order = the authors')."""

    def __init__(
        self,
        *,
        n_waypoints: int,
        pretrained: Pretrained,
        rgb_order: str,
        rgb_scale: str,
    ) -> None:
        # indices [105, 188]: layer4.2.conv2 (shared by seg and depth) and the neck's last Linear
        mgn = {"seg": "rgb_encoder.layer4.2.conv2.weight", "depth": "rgb_encoder.layer4.2.conv2.weight"}
        mgn["waypoints"] = "neck.4.weight"
        super().__init__(
            "aim_mt", ("seg", "depth", "waypoints"), ("rgb", "route_points"), mgn, speed_dim=0
        )
        self.preprocess = RgbPreprocess(rgb_order, rgb_scale)
        self.rgb_encoder = ResNetEncoder("resnet34", in_channels=3, pretrained=pretrained)
        c = self.rgb_encoder.channels  # 64, 64, 128, 256, 512
        skips = [c[3], c[2], c[1], c[0]]
        self.seg_decoder = UNetDecoder(c[4], skips, (256, 128, 64, 64), N_CLASSES, activation="sigmoid")
        self.depth_decoder = UNetDecoder(c[4], skips, (256, 128, 64, 64), 1, activation="relu")
        self.neck = nn.Sequential(
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Linear(c[4], 256),
            nn.Linear(256, 128),
            nn.Linear(128, 64),
        )
        self.planner = WaypointPlanner(context_size=4, hidden_size=64, n_waypoints=n_waypoints)

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """layer4 features, seg and depth of one frame (``points`` and ``depth`` are not read)."""
        self.check_frame(rgb)
        feats = self.rgb_encoder(self.preprocess(rgb))
        neck = torch.cat([up2(feats[4]), feats[3]], dim=1)  # up(f4) shared by both decoders
        skips = [feats[2], feats[1], feats[0]]
        return {
            "rgb_features": feats[4],
            "seg": self.seg_decoder(neck, skips),
            "depth": self.depth_decoder(neck, skips),
        }

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """Sum layer4 over K, neck, GRU rollout over ``[xy, rp1, rp2]`` (``speed``, ``command`` unused)."""
        if len(frames) == 0:
            raise ValueError(self.name + ": decide needs at least one encoded frame")
        if route_points.dim() != 3 or route_points.shape[1] != 2 or route_points.shape[2] != 2:
            raise ValueError(
                self.name + ": route_points must be B x 2 x 2, got " + str(list(route_points.shape))
            )
        hidden = self.neck(sum_frames(frames, "rgb_features"))
        waypoints, _ = self.planner(hidden, torch.cat([route_points[:, 0], route_points[:, 1]], dim=1))
        return {
            "seg": stack_frames(frames, "seg"),
            "depth": stack_frames(frames, "depth"),
            "waypoints": waypoints,
        }


@register_model(display="AIM-MT", row=20, cost=1.7)
def aim_mt(
    *,
    n_waypoints: int = 5,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "imagenet",
    control_dim: int = 3,
) -> AimMT:
    """Build AIM-MT (27,967,063 parameters).

    Args:
        n_waypoints: GRU rollout steps.
        pretrained: ResNet-34 weights (False, True = IMAGENET1K_V1, a weights name, a file path).
        rgb_order: "rgb" (paper) or "bgr" (authors: cv2 images).
        rgb_scale: "imagenet" (paper) or "imagenet_255" (authors: ImageNet mean/std on 0..255).
        control_dim: the dimension of the control the PID produces from the waypoints (kept in the config
            so every net answers the same options; the net itself has no control head).
    """
    check_choice("aim_mt", "rgb_order", rgb_order, RGB_ORDERS)
    check_choice("aim_mt", "rgb_scale", rgb_scale, RGB_SCALES)
    if control_dim not in (3, 4):
        raise ValueError(f"aim_mt: control_dim must be 3 or 4, got {control_dim}")
    return AimMT(
        n_waypoints=int(n_waypoints),
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
    )

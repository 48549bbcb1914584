"""AIM-MT as the Seq-DeepIPC authors use it (``Seq-DeepIPC/aim_mt/model.py``).

AIM (TransFuser's image-only baseline) with segmentation and depth U-Nets: a ResNet-34 encoder shared
by the K frames (f0 = relu(bn1(conv1)), f1 = layer1(maxpool f0), f2..f4 = layer2..4), two U-Nets on
``cat(up(f4), f3)`` with skips f2, f1, f0 (768 -> 256, 384 -> 128, 192 -> 64, 128 -> 64, final 64 -> n;
seg sigmoid, depth ReLU), layer4 summed over K, a neck GAP -> 512 -> 256 -> 128 -> 64 with no
activations giving the GRU's initial state, GRUCell(6, 64) over ``[xy, rp1, rp2]`` (no speed) and
Linear(64, 2) for 5 waypoints. No control head: control comes from a PID on the waypoints elsewhere.

``depth_input`` and ``speed_input`` (off here) make the same-input variant ``aim_mt_si``
(``nets/aim_mt_si.py``): the depth frame as a 4th channel of conv1, the speed appended to the GRU input.
"""

from __future__ import annotations

from typing import Dict, List

import torch
from torch import Tensor, nn

from seqdeepipc.labels import N_CLASSES
from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.blocks import (
    RgbPreprocess,
    UNetDecoder,
    WaypointPlanner,
    check_control_dim,
    check_rgb_options,
    stack_frames,
    sum_frames,
    up2,
)
from seqdeepipc.nets.encoders import Pretrained, ResNetEncoder
from seqdeepipc.nets.registry import register_model


class AimMT(DrivingNet):
    """AIM-MT (module registration order = the authors').

    ``depth_input``: conv1 takes ``cat[rgb, depth]`` (4 channels, NaN depth -> 0); ``speed_input``: the
    GRU input is ``[xy, rp1, rp2, speed]`` (7). Both off = the paper's AIM-MT.
    """

    # The modules that feed only a training loss -> the output each makes: ``export heads=drive`` leaves
    # them out (docs/deploy.md); the waypoints come from layer4 alone.
    TRAINING_ONLY_HEADS = {"seg_decoder": "seg", "depth_decoder": "depth"}

    def __init__(
        self,
        *,
        n_waypoints: int,
        pretrained: Pretrained,
        rgb_order: str,
        rgb_scale: str,
        depth_input: bool = False,
        speed_input: bool = False,
    ) -> None:
        # indices [105, 188]: layer4.2.conv2 (shared by seg and depth) and the neck's last Linear
        mgn = {"seg": "rgb_encoder.layer4.2.conv2.weight", "depth": "rgb_encoder.layer4.2.conv2.weight"}
        mgn["waypoints"] = "neck.4.weight"
        inputs = ("rgb",) + (("depth",) if depth_input else ()) + ("route_points",)
        inputs = inputs + (("speed",) if speed_input else ())
        speed_dim = 1 if speed_input else 0
        super().__init__("aim_mt", ("seg", "depth", "waypoints"), inputs, mgn, speed_dim=speed_dim)
        self.depth_input = bool(depth_input)
        self.speed_input = bool(speed_input)
        self.preprocess = RgbPreprocess(rgb_order, rgb_scale)
        in_channels = 4 if depth_input else 3
        self.rgb_encoder = ResNetEncoder("resnet34", in_channels=in_channels, pretrained=pretrained)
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
        self.planner = WaypointPlanner(context_size=4 + speed_dim, hidden_size=64, n_waypoints=n_waypoints)

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """layer4 features, seg and depth of one frame (``points`` is not read; ``depth`` only with
        ``depth_input``)."""
        self.check_frame(rgb)
        x = self.preprocess(rgb)
        if self.depth_input:
            x = self.rgbd(x, depth)
        feats = self.rgb_encoder(x)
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
        """Sum layer4 over K, neck, GRU rollout over ``[xy, rp1, rp2]`` (``+ [speed]`` with ``speed_input``;
        ``command`` unused)."""
        if len(frames) == 0:
            raise ValueError(self.name + ": decide needs at least one encoded frame")
        hidden = self.neck(sum_frames(frames, "rgb_features"))
        self.check_route_inputs(route_points, speed, hidden.shape[0])
        context = torch.cat([route_points[:, 0], route_points[:, 1]], dim=1)
        if self.speed_input:
            context = torch.cat([context, speed.to(context.dtype)], dim=1)
        waypoints, _ = self.planner(hidden, context)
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
    depth_input: bool = False,
    speed_input: bool = False,
) -> AimMT:
    """Build AIM-MT (27,967,063 parameters).

    Args:
        n_waypoints: GRU rollout steps.
        pretrained: ResNet-34 weights (False, True = IMAGENET1K_V1, a weights name, a file path).
        rgb_order: "rgb" (paper) or "bgr" (authors: cv2 images).
        rgb_scale: "imagenet" (paper) or "imagenet_255" (authors: ImageNet mean/std on 0..255).
        control_dim: the dimension of the control the PID produces from the waypoints (kept in the config
            so every net answers the same options; the net itself has no control head).
        depth_input, speed_input: read the depth frame (a 4th conv1 channel) and the speed (GRU input);
            both on = ``aim_mt_si``, the same-input baseline (``nets/aim_mt_si.py``).
    """
    check_rgb_options("aim_mt", rgb_order, rgb_scale)
    check_control_dim("aim_mt", control_dim)
    return AimMT(
        n_waypoints=int(n_waypoints),
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
        depth_input=bool(depth_input),
        speed_input=bool(speed_input),
    )

"""Huang et al. (2021) as the Seq-DeepIPC authors use it (``Seq-DeepIPC/huang/model.py``).

Early RGB-D fusion: a ResNet-50 trained from scratch whose conv1 takes 4 channels (7x7, stride 2,
pad 3, no bias) fed ``cat[rgb / 255, depth]`` (no ImageNet normalisation; NaN depth -> 0), a
segmentation U-Net on ``cat(up(f4), f3)`` with skips f2, f1, f0 (3072 -> 1024, 1536 -> 512,
768 -> 256, 320 -> 64, final 64 -> 20 sigmoid), layer4 summed over K -> GAP -> 3 command heads
Linear 2048 -> 256 -> 64 -> 16 -> C with no activations, picked per sample, de-normalised as rb15.

``gnss_input`` (off here) makes the same-input variant ``huang_si`` (``nets/huang_si.py``): the two
route points and the speed concatenated to the pooled latent, so each head starts Linear(2053 -> 256).
"""

from __future__ import annotations

from typing import Dict, List

import torch
from torch import Tensor, nn

from seqdeepipc.labels import N_CLASSES
from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.blocks import (
    CommandHeads,
    RgbPreprocess,
    UNetDecoder,
    check_control_dim,
    check_rgb_options,
    joystick_denorm,
    stack_frames,
    sum_frames,
    up2,
)
from seqdeepipc.nets.encoders import Pretrained, ResNetEncoder
from seqdeepipc.nets.registry import register_model


class Huang(DrivingNet):
    """Huang et al. (module registration order = the authors').

    ``gnss_input``: the command heads read ``[latent, rp1, rp2, speed]`` (2048 + 5). Off = the paper's
    Huang et al.
    """

    # The modules that feed only a training loss -> the output each makes: ``export heads=drive`` leaves
    # them out (docs/deploy.md); the control comes from layer4 alone.
    TRAINING_ONLY_HEADS = {"seg_decoder": "seg"}

    def __init__(
        self,
        *,
        control_dim: int,
        n_commands: int,
        pretrained: Pretrained,
        rgb_order: str,
        rgb_scale: str,
        gnss_input: bool = False,
    ) -> None:
        # index 156 for both tasks: layer4.2.conv3, the last conv shared by segmentation and control
        bottleneck = "rgbd_encoder.layer4.2.conv3.weight"
        gnss = ("route_points", "speed") if gnss_input else ()
        super().__init__(
            "huang",
            ("seg", "control"),
            ("rgb", "depth") + gnss + ("command",),
            {"seg": bottleneck, "control": bottleneck},
            speed_dim=1 if gnss_input else 0,
        )
        self.gnss_input = bool(gnss_input)
        self.preprocess = RgbPreprocess(rgb_order, rgb_scale)
        self.rgbd_encoder = ResNetEncoder("resnet50", in_channels=4, pretrained=pretrained)
        c = self.rgbd_encoder.channels  # 64, 256, 512, 1024, 2048
        skips = [c[3], c[2], c[1], c[0]]
        self.seg_decoder = UNetDecoder(c[4], skips, (1024, 512, 256, 64), N_CLASSES, activation="sigmoid")
        self.pool = nn.AdaptiveAvgPool2d(1)
        latent = c[4] + (5 if gnss_input else 0)  # + rp1, rp2 (x, y each) and the speed
        self.control_heads = CommandHeads(
            [
                nn.Sequential(
                    nn.Linear(latent, 256), nn.Linear(256, 64), nn.Linear(64, 16), nn.Linear(16, control_dim)
                )
                for _ in range(n_commands)
            ]
        )
        self.control_denorm = joystick_denorm(control_dim)

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        """layer4 features and seg of one RGB-D frame (``points`` is not read)."""
        self.check_frame(rgb)
        feats = self.rgbd_encoder(self.rgbd(self.preprocess(rgb), depth))
        neck = torch.cat([up2(feats[4]), feats[3]], dim=1)
        return {
            "rgb_features": feats[4],
            "seg": self.seg_decoder(neck, [feats[2], feats[1], feats[0]]),
        }

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        """Sum layer4 over K, GAP, the command's head, de-normalisation (route points and speed are
        appended to the latent with ``gnss_input``, unused otherwise)."""
        if len(frames) == 0:
            raise ValueError(self.name + ": decide needs at least one encoded frame")
        latent = torch.flatten(self.pool(sum_frames(frames, "rgb_features")), 1)
        if self.gnss_input:
            self.check_route_inputs(route_points, speed, latent.shape[0])
            gnss = torch.cat([route_points[:, 0], route_points[:, 1], speed], dim=1)
            latent = torch.cat([latent, gnss.to(latent.dtype)], dim=1)
        control = self.control_denorm(self.control_heads(latent, command))
        return {"seg": stack_frames(frames, "seg"), "control": control}


# rgb_scale is "unit" in both variants: the authors feed /255 RGB-D into a net trained from scratch
@register_model(display="Huang et al.", row=10, cost=4.0, variant_keys=("rgb_order",))
def huang(
    *,
    control_dim: int = 3,
    n_commands: int = 3,
    pretrained: Pretrained = False,
    rgb_order: str = "rgb",
    rgb_scale: str = "unit",
    n_waypoints: int = 5,
    gnss_input: bool = False,
) -> Huang:
    """Build Huang et al. (74,953,309 parameters with control_dim 3; 74,953,360 with 4 = Table 2).

    Args:
        control_dim: 3 (x, y, theta) or 4 (lx, ly, rx, ry).
        n_commands: command heads (0 straight, 1 left, 2 right).
        pretrained: False (the authors train from scratch); True / a weights name / a file path load
            ImageNet ResNet-50 weights, the RGB kernels going into conv1's first three channels.
        rgb_order: "rgb" (paper) or "bgr" (authors: cv2 images).
        rgb_scale: "unit" (/255, both variants); "imagenet" / "imagenet_255" exist for ablations.
        n_waypoints: accepted so every net answers the same options; huang predicts no waypoints.
        gnss_input: the command heads also read the route points and the speed (``huang_si``, the
            same-input baseline, ``nets/huang_si.py``).
    """
    check_rgb_options("huang", rgb_order, rgb_scale)
    if n_commands < 1:
        raise ValueError(f"huang: n_commands must be >= 1, got {n_commands}")
    check_control_dim("huang", control_dim)
    return Huang(
        control_dim=int(control_dim),
        n_commands=int(n_commands),
        pretrained=pretrained,
        rgb_order=rgb_order,
        rgb_scale=rgb_scale,
        gnss_input=bool(gnss_input),
    )

"""Torchvision backbones that return their multi-scale features, with the stems the nets need.

``EfficientNetEncoder`` keeps ``features`` only (the authors emptied ``avgpool`` and ``classifier``,
which have no parameters), so its state-dict keys are ``features.*`` as the authors' ``RGB_encoder`` /
``SC_encoder``. ``ResNetEncoder`` keeps ``conv1 bn1 relu maxpool layer1..4`` (``fc`` and ``avgpool``
dropped), as the authors' ``RGB_encoder`` / ``RGBD_encoder``.

``pretrained``: ``False`` (random init), ``True`` (torchvision's ``IMAGENET1K_V1``, what the authors'
legacy ``pretrained=True`` meant), a torchvision weights name such as ``"IMAGENET1K_V1"``, or a path
to a local torchvision state-dict file (nothing is downloaded then).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Dict, List, Tuple, Union

import torch
from torch import Tensor, nn
from torchvision import models

from seqdeepipc.nets.blocks import kaiming_init_
from seqdeepipc.nets.checkpoint_io import load_checkpoint

Pretrained = Union[bool, str, None]

EFFICIENTNETS: Dict[str, Tuple[Callable[..., nn.Module], type]] = {
    "b0": (models.efficientnet_b0, models.EfficientNet_B0_Weights),
    "b1": (models.efficientnet_b1, models.EfficientNet_B1_Weights),
    "b3": (models.efficientnet_b3, models.EfficientNet_B3_Weights),
}
RESNETS: Dict[str, Tuple[Callable[..., nn.Module], type]] = {
    "resnet34": (models.resnet34, models.ResNet34_Weights),
    "resnet50": (models.resnet50, models.ResNet50_Weights),
}


def _torchvision_model(
    builder: Callable[..., nn.Module], weights_enum: type, pretrained: Pretrained, owner: str
) -> nn.Module:
    """Build a torchvision classifier with the weights ``pretrained`` asks for."""
    if pretrained is None or pretrained is False:
        return builder(weights=None)
    if pretrained is True:
        return builder(weights=weights_enum.IMAGENET1K_V1)
    if not isinstance(pretrained, str):
        raise ValueError(
            f"{owner}: pretrained must be False, True, a weights name or a file path, got {pretrained!r}"
        )
    path = Path(pretrained).expanduser()
    names = [w.name for w in weights_enum] + ["DEFAULT"]
    if path.is_file() or (pretrained not in names and (path.exists() or path.suffix or len(path.parts) > 1)):
        # a file path (or one that looks like it): load_checkpoint names a missing, cut or foreign file
        state = load_checkpoint(path, what=f"pretrained weights (a {builder.__name__} state dict)")
        if isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
        model = builder(weights=None)
        result = model.load_state_dict(state, strict=False)
        if result.missing_keys or result.unexpected_keys:
            raise ValueError(
                f"{path}: not a {builder.__name__} state dict (missing {result.missing_keys[:5]}, "
                f"unexpected {result.unexpected_keys[:5]})"
            )
        return model
    if pretrained in names:
        return builder(weights=weights_enum[pretrained])
    raise ValueError(
        f"{owner}: pretrained={pretrained!r} is neither an existing file nor one of the weights {names}"
    )


def _new_stem(old: nn.Conv2d, in_channels: int, copy_rgb: bool) -> nn.Conv2d:
    """A stem conv like ``old`` with ``in_channels`` inputs; ``copy_rgb``: its first 3 take old's kernels."""
    new = nn.Conv2d(
        in_channels,
        old.out_channels,
        kernel_size=old.kernel_size,
        stride=old.stride,
        padding=old.padding,
        bias=old.bias is not None,
    )
    if copy_rgb:
        with torch.no_grad():
            n = min(in_channels, old.in_channels)
            new.weight[:, :n] = old.weight[:, :n]
    return new


def _last_conv_channels(module: nn.Module) -> int:
    out = -1
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            out = m.out_channels
    return out


class EfficientNetEncoder(nn.Module):
    """EfficientNet ``features[0..8]``, called one by one; returns the 9 stage outputs f0..f8.

    Args:
        variant: ``"b0"``, ``"b1"`` or ``"b3"``.
        in_channels: input channels; other than 3 replaces the stem conv ``features[0][0]`` by a
            ``Conv2d(in_channels, stem, 3, stride 2, pad 1, bias=False)`` (the BEV encoder's 20 -> 32).
        pretrained: see the module docstring.
        kaiming_reinit: re-initialise every Conv2d / Linear weight kaiming-normal afterwards (the
            authors' ``SC_encoder.apply(kaiming_init)``).
    """

    def __init__(
        self,
        variant: str = "b0",
        in_channels: int = 3,
        pretrained: Pretrained = False,
        kaiming_reinit: bool = False,
    ) -> None:
        super().__init__()
        if variant not in EFFICIENTNETS:
            raise ValueError(
                f"EfficientNetEncoder: variant must be one of {sorted(EFFICIENTNETS)}, got {variant!r}"
            )
        builder, weights_enum = EFFICIENTNETS[variant]
        model = _torchvision_model(builder, weights_enum, pretrained, f"EfficientNetEncoder({variant})")
        self.features = model.features
        if in_channels != 3:
            stem = self.features[0][0]
            self.features[0][0] = _new_stem(stem, in_channels, copy_rgb=bool(pretrained))
        if kaiming_reinit:
            kaiming_init_(self)
        self.variant = variant
        self.in_channels = in_channels
        self.channels: List[int] = [_last_conv_channels(stage) for stage in self.features]

    def forward(self, x: Tensor) -> List[Tensor]:
        feats: List[Tensor] = []
        for stage in self.features:
            x = stage(x)
            feats.append(x)
        return feats


class ResNetEncoder(nn.Module):
    """ResNet stem and stages; returns f0 = relu(bn1(conv1 x)), f1 = layer1(maxpool f0), f2..f4 = layer2..4.

    Args:
        variant: ``"resnet34"`` or ``"resnet50"``.
        in_channels: other than 3 replaces ``conv1`` by ``Conv2d(in_channels, 64, 7, stride 2, pad 3,
            bias=False)`` (huang's early RGB-D fusion: 4 channels).
        pretrained: see the module docstring; with a changed stem the RGB kernels are copied into the
            first three input channels.
    """

    def __init__(
        self, variant: str = "resnet34", in_channels: int = 3, pretrained: Pretrained = False
    ) -> None:
        super().__init__()
        if variant not in RESNETS:
            raise ValueError(f"ResNetEncoder: variant must be one of {sorted(RESNETS)}, got {variant!r}")
        builder, weights_enum = RESNETS[variant]
        model = _torchvision_model(builder, weights_enum, pretrained, f"ResNetEncoder({variant})")
        self.conv1 = (
            model.conv1 if in_channels == 3 else _new_stem(model.conv1, in_channels, bool(pretrained))
        )
        self.bn1 = model.bn1
        self.relu = model.relu
        self.maxpool = model.maxpool
        self.layer1 = model.layer1
        self.layer2 = model.layer2
        self.layer3 = model.layer3
        self.layer4 = model.layer4
        self.variant = variant
        self.in_channels = in_channels
        self.channels: List[int] = [64] + [
            _last_conv_channels(getattr(self, f"layer{i}")) for i in range(1, 5)
        ]

    def forward(self, x: Tensor) -> List[Tensor]:
        f0 = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f0, f1, f2, f3, f4]


def rgb_encoder(net: nn.Module) -> nn.Module | None:
    """A net's 3-channel RGB encoder (its ``rgb_encoder``: what ImageNet weights, or the pretraining
    stage's, start), or None for a net without one (a blind net, an RGB-D encoder)."""
    encoder = getattr(net, "rgb_encoder", None)
    if isinstance(encoder, (EfficientNetEncoder, ResNetEncoder)) and encoder.in_channels == 3:
        return encoder
    return None

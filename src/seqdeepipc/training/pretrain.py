"""The pretraining stage: a model's RGB encoder trained on the training frames for segmentation and depth.

The authors start every RGB encoder from ImageNet (``pretrained=True``: Seq-DeepIPC's and DeepIPC's
EfficientNets, AIM-MT's ResNet-34). Where nothing can be downloaded, this stage stands in for it: the
encoder a model builds is trained once, on the training split's frames only, under a U-Net head pair
(segmentation with the project's BCE + Dice, depth with the masked L1 + L2), and saved as a torchvision
classifier state dict, the format ``pretrained=<file>`` loads (``nets.encoders``). The decoders are thrown
away, as ImageNet's classifier is: the model trains its own heads from scratch.

Frames are drawn at random (K = 1 windows, never clips), so batch-norm statistics see varied scenes.

``encoders=stage`` (training) starts every such encoder from this stage's file for the dataset and input
size, ``encoders=imagenet`` from ImageNet (``apply_encoders``): one switch for a sweep over models whose
files differ.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, open_dict
from torch import Tensor, nn
from torch.utils.data import DataLoader

from seqdeepipc.errors import InputError
from seqdeepipc.labels import N_CLASSES
from seqdeepipc.nets.blocks import UNetDecoder, up2
from seqdeepipc.nets.encoders import EFFICIENTNETS, RESNETS, EfficientNetEncoder, ResNetEncoder, rgb_encoder
from seqdeepipc.training.losses import check_finite, depth_loss, seg_loss
from seqdeepipc.training.metrics import global_iou, masked_mae

# the decoders' block widths (block3..block0): thrown away after the stage, so one size for all encoders
DECODER_WIDTHS = (128, 64, 32, 16)


def encoder_stages(encoder: nn.Module) -> tuple[int, tuple[int, int, int, int]]:
    """The deepest feature index and the four skips (deepest first) the U-Net heads read, per backbone:
    an EfficientNet's f8 with f5, f3, f2, f1 (as DeepIPC's decoders); a ResNet's f4 with f3, f2, f1, f0."""
    if isinstance(encoder, EfficientNetEncoder):
        return 8, (5, 3, 2, 1)
    if isinstance(encoder, ResNetEncoder):
        return 4, (3, 2, 1, 0)
    raise ValueError(f"pretrain: no U-Net heads for an encoder of type {type(encoder).__name__}")


def torchvision_builder(encoder: nn.Module):
    """The torchvision classifier builder whose weights ``encoder`` holds (e.g. ``efficientnet_b0``)."""
    if isinstance(encoder, EfficientNetEncoder):
        return EFFICIENTNETS[encoder.variant][0]
    if isinstance(encoder, ResNetEncoder):
        return RESNETS[encoder.variant][0]
    raise ValueError(f"pretrain: unknown encoder type {type(encoder).__name__}")


def weights_name(encoder: nn.Module) -> str:
    """The torchvision builder's name: the file holds that classifier's weights."""
    return torchvision_builder(encoder).__name__


def rgb_encoder_of(net: nn.Module) -> nn.Module:
    """The net's RGB encoder (``nets.encoders.rgb_encoder``), refused by name for a net without one."""
    encoder = rgb_encoder(net)
    if encoder is None:
        raise InputError(
            f"pretrain: {getattr(net, 'name', type(net).__name__)} has no 3-channel RGB encoder to pretrain "
            "(python -m seqdeepipc.nets names=true rgb_encoder=true lists the models that have one)"
        )
    return encoder


ENCODER_STARTS = ("stage", "imagenet")


def stage_weights_file(out_dir: str | Path, data_root: str | Path, input_size, builder: str) -> Path:
    """Where the stage writes (and ``encoders=stage`` reads) ``builder``'s weights for a dataset and size:
    ``<out_dir>/<dataset folder>_<builder>_<H>x<W>.pt``."""
    h, w = (int(v) for v in input_size)
    return Path(str(out_dir)) / f"{Path(str(data_root)).name}_{builder}_{h}x{w}.pt"


def apply_encoders(cfg: DictConfig) -> None:
    """``encoders=stage|imagenet``: set ``model.net.pretrained`` of a model whose authors start its RGB
    encoder from ImageNet to the stage's file (refused by name when it is missing) or to ImageNet.

    Models without that encoder keep their config (the blind net has none; Huang et al.'s RGB-D ResNet-50
    starts from scratch in the authors' code), so one sweep can name every model. ``null`` changes nothing.
    """
    start = cfg.get("encoders")
    if start is None:
        return
    if start not in ENCODER_STARTS:
        raise InputError(f"encoders must be null, stage or imagenet, got {start!r}")
    if "pretrained" not in cfg.model.net:
        return
    # the builder's name is the net's own: build it once without weights to read it
    encoder = rgb_encoder(instantiate(cfg.model.net, pretrained=False))
    if encoder is None:
        return
    weights: bool | str = True
    if start == "stage":
        path = stage_weights_file(
            cfg.paths.pretrained_dir, cfg.data.root, cfg.data.input_size, weights_name(encoder)
        )
        if not path.is_file():
            raise InputError(
                f"encoders=stage: no pretraining-stage weights for {cfg.model.name} at {path}; write them with "
                f"python -m seqdeepipc.pretrain model={cfg.model.name} data.root={cfg.data.root} (or make pretrain)"
            )
        weights = str(path)
    with open_dict(cfg):
        cfg.model.net.pretrained = weights


class PerceptionNet(nn.Module):
    """A model's RGB preprocessing and encoder under a segmentation and a depth U-Net head."""

    def __init__(self, preprocess: nn.Module, encoder: nn.Module) -> None:
        super().__init__()
        self.preprocess = preprocess
        self.encoder = encoder
        self.deep, self.skips = encoder_stages(encoder)
        c = encoder.channels
        skip_channels = [c[i] for i in self.skips]
        self.seg = UNetDecoder(c[self.deep], skip_channels, DECODER_WIDTHS, N_CLASSES, activation="sigmoid")
        self.depth = UNetDecoder(c[self.deep], skip_channels, DECODER_WIDTHS, 1, activation="relu")

    def forward(self, rgb: Tensor) -> tuple[Tensor, Tensor]:
        """B x 3 x H x W RGB -> (B x C x H x W class probabilities, B x 1 x H x W depth)."""
        feats = self.encoder(self.preprocess(rgb))
        neck = torch.cat([up2(feats[self.deep]), feats[self.skips[0]]], dim=1)
        skips = [feats[i] for i in self.skips[1:]]
        return self.seg(neck, skips), self.depth(neck, skips)


@dataclass(frozen=True)
class PretrainResult:
    """What the stage did, written beside the weights as ``<file>.json``."""

    weights: str
    builder: str
    model: str
    data_root: str
    input_size: list[int]
    steps: int
    batch_size: int
    lr: float
    seed: int
    train_frames: int
    val_seg_iou_before: float
    val_seg_iou: float
    val_depth_mae_before: float
    val_depth_mae: float
    minutes: float


def read_record(weights: Path) -> PretrainResult:
    """The record the stage wrote beside ``weights`` (``<file>.json``), refused by name when unreadable."""
    path = weights.with_suffix(weights.suffix + ".json")
    try:
        return PretrainResult(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as err:
        raise InputError(
            f"{path}: not a pretraining record ({err}); delete {weights} to write both again"
        ) from err


def _endless(loader: DataLoader) -> Iterator[dict]:
    while True:
        yield from loader


def frame_losses(net: PerceptionNet, batch: dict) -> dict[str, Tensor]:
    """Segmentation and depth losses of the batch's newest frames (K = 1 windows)."""
    seg, depth = net(batch["rgb"][:, -1])
    return {
        "seg": seg_loss(seg.unsqueeze(1), batch["seg"][:, -1:]),
        "depth": depth_loss(depth.unsqueeze(1), batch["depth"][:, -1:]),
    }


@torch.no_grad()
def evaluate(net: PerceptionNet, loader: DataLoader, device: torch.device) -> tuple[float, float]:
    """Mean per-frame segmentation IoU (the authors' global IoU) and depth MAE over the loader's frames."""
    net.eval()
    ious, maes = [], []
    for batch in loader:
        seg, depth = net(batch["rgb"][:, -1].to(device))
        ious.append(global_iou(seg, batch["seg"][:, -1].to(device)))
        maes.append(masked_mae(depth, batch["depth"][:, -1].to(device)))
    net.train()
    iou, mae = torch.cat(ious), torch.cat(maes)
    return float(iou.mean()), float(mae[~torch.isnan(mae)].mean())


def torchvision_state(encoder: nn.Module) -> dict[str, Tensor]:
    """The encoder's weights as a full torchvision classifier state dict (a fresh classifier head), so
    ``pretrained=<file>`` loads it as it loads an ImageNet file."""
    builder = torchvision_builder(encoder)
    state = builder(weights=None).state_dict()
    own = encoder.state_dict()
    foreign = sorted(set(own) - set(state))
    if foreign:
        raise ValueError(f"pretrain: encoder keys {foreign[:5]} are not in torchvision's {builder.__name__}")
    state.update({k: v.detach().cpu().clone() for k, v in own.items()})
    return state


def pretrain_encoder(
    net: nn.Module,
    datamodule,
    out: Path,
    *,
    steps: int,
    lr: float,
    seed: int,
    device: str = "cpu",
    progress: bool = True,
) -> PretrainResult:
    """Train ``net``'s RGB encoder for ``steps`` batches of the datamodule's training frames and write
    it to ``out`` (a torchvision state dict) and ``out.json`` (the record)."""
    if steps < 1:
        raise InputError(f"pretrain.steps must be >= 1, got {steps}")
    if not math.isfinite(lr) or lr <= 0:
        raise InputError(f"pretrain.lr must be a positive number, got {lr}")
    if datamodule.params.seq_len != 1 or datamodule.clip_windows != 1:
        raise InputError("pretrain: the datamodule must give single frames (seq=1, data.clip_windows=1)")
    torch.manual_seed(seed)
    start = time.perf_counter()
    encoder = rgb_encoder_of(net)
    model = PerceptionNet(net.preprocess, encoder).to(device)
    datamodule.setup("fit")
    train, val = datamodule.train_dataloader(), datamodule.val_dataloader()
    iou0, mae0 = evaluate(model, val, torch.device(device))
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=steps)
    from tqdm.auto import tqdm  # lightning's dependency

    bar = tqdm(total=steps, desc=f"pretrain {weights_name(encoder)}", disable=not progress)
    model.train()
    for step, batch in zip(range(steps), _endless(train)):
        batch = {k: v.to(device) if isinstance(v, Tensor) else v for k, v in batch.items()}
        losses = frame_losses(model, batch)
        check_finite(losses, batch.get("meta"))  # names the batch's frames, as a training step does
        total = losses["seg"] + losses["depth"]
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        schedule.step()
        bar.update(1)
        if step % 20 == 0:
            bar.set_postfix({k: f"{v.item():.4f}" for k, v in losses.items()})
    bar.close()
    iou, mae = evaluate(model, val, torch.device(device))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(torchvision_state(encoder), out)
    result = PretrainResult(
        weights=str(out),
        builder=weights_name(encoder),
        model=str(getattr(net, "name", type(net).__name__)),
        data_root=str(Path(datamodule.root).resolve()),
        input_size=list(datamodule.input_size),
        steps=int(steps),
        batch_size=int(datamodule.batch_size),
        lr=float(lr),
        seed=int(seed),
        train_frames=len(datamodule.dataset("train")),
        val_seg_iou_before=iou0,
        val_seg_iou=iou,
        val_depth_mae_before=mae0,
        val_depth_mae=mae,
        minutes=(time.perf_counter() - start) / 60.0,
    )
    out.with_suffix(out.suffix + ".json").write_text(json.dumps(asdict(result), indent=2) + "\n")
    return result

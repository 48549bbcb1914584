"""``python -m seqdeepipc.pretrain model=deepipc data.root=data/study``: the pretraining stage.

Trains the model's RGB encoder on the training split's frames for segmentation and depth
(``training.pretrain``) and writes it as a torchvision weights file; train with
``model.net.pretrained=<that file>`` to start from it, as the authors start from ImageNet.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, open_dict

from seqdeepipc.config import hydra_main
from seqdeepipc.training.pretrain import (
    PretrainResult,
    pretrain_encoder,
    read_record,
    rgb_encoder_of,
    stage_weights_file,
    weights_name,
)


def weights_path(cfg: DictConfig, builder: str) -> Path:
    if cfg.pretrain.out:
        return Path(str(cfg.pretrain.out))
    return stage_weights_file(cfg.pretrain.out_dir, cfg.data.root, cfg.data.input_size, builder)


def pretrain(cfg: DictConfig) -> PretrainResult:
    L.seed_everything(int(cfg.seed), workers=True)
    with open_dict(cfg):
        cfg.model.net.pretrained = False
        cfg.data.batch_size = int(cfg.pretrain.batch_size)
        cfg.data.clip_windows = 1
    net = instantiate(cfg.model.net)
    out = weights_path(cfg, weights_name(rgb_encoder_of(net)))
    if cfg.pretrain.keep_existing and out.is_file():
        print(f"{out}: kept (pretrain.keep_existing=true)")
        return read_record(out)
    return pretrain_encoder(
        net,
        instantiate(cfg.data),
        out,
        steps=int(cfg.pretrain.steps),
        lr=float(cfg.pretrain.lr),
        seed=int(cfg.seed),
        device=str(cfg.device),
        progress=bool(cfg.pretrain.progress),
    )


@hydra_main("pretrain")
def main(cfg: DictConfig) -> None:
    result = pretrain(cfg)
    print(
        f"{result.weights}: {result.builder} after {result.steps} steps ({result.minutes:.1f} min); "
        f"val seg IoU {result.val_seg_iou_before:.3f} -> {result.val_seg_iou:.3f}, "
        f"depth MAE {result.val_depth_mae_before:.4f} -> {result.val_depth_mae:.4f}"
    )
    print(f"train from it: model.net.pretrained={result.weights}")


if __name__ == "__main__":
    main()

"""The training objects of a composed config: the LightningModule, the Trainer and the process-wide torch
switches they run under.

The train and evaluate commands build them here, and so do the benchmarks' fit path and the tests, so
a job is built one way wherever it is built.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from seqdeepipc.errors import InputError
from seqdeepipc.training.lit import NavModule
from seqdeepipc.training.probes import make_probe

PROTOCOL_KEYS = (
    "lr", "weight_decay", "lr_patience", "lr_factor", "min_lr", "blend_policy", "turn_sign", "pid_reset_per_route",
)  # fmt: skip

MATMUL_PRECISIONS = ("highest", "high", "medium")


def config_flag(cfg: DictConfig, key: str, default: bool = False) -> bool:
    """A top-level true/false switch (set by e.g. trainer=gpu), refused by name when not a boolean."""
    value = cfg.get(key, default)
    if not isinstance(value, bool):
        raise InputError(f"config {key}={value!r}: expected true or false")
    return value


def apply_backend_switches(cfg: DictConfig) -> None:
    """Process-wide torch switches of the config: ``float32_matmul_precision`` (trainer=gpu sets it) and
    ``fill_uninitialized_memory`` (the speed= group sets it).

    ``cudnn.benchmark`` is the Trainer's own ``trainer.benchmark``.
    """
    # Under deterministic algorithms (trainer.deterministic) torch fills every new tensor with NaN so that
    # a read of uninitialised memory shows; correct code never reads it, and the fills cost a Seq-DeepIPC
    # CPU step about half its time (docs/performance.md). The results are the same either way.
    torch.utils.deterministic.fill_uninitialized_memory = config_flag(cfg, "fill_uninitialized_memory", True)
    precision = cfg.get("float32_matmul_precision")
    if precision is None:
        return
    if precision not in MATMUL_PRECISIONS:
        raise InputError(
            f"config float32_matmul_precision={precision!r}: expected one of {MATMUL_PRECISIONS}"
        )
    torch.set_float32_matmul_precision(precision)


def build_module(cfg: DictConfig, net: torch.nn.Module, out_dir: Path) -> NavModule:
    protocol = {k: cfg.variant[k] for k in PROTOCOL_KEYS}
    figures = int(cfg.logger.get("figures", 0) or 0)
    return NavModule(
        net,
        weighting=instantiate(cfg.weighting),
        protocol=protocol,
        figures=figures,
        out_dir=out_dir,
        channels_last=config_flag(cfg, "channels_last"),
        # the evaluation's probe= (training.probes); train.yaml has none
        input_probe=make_probe(cfg.get("probe"), cfg.data.invalid_points, cfg.data.depth_range_m),
        perception_frames=str(cfg.get("perception_frames", "distinct")),
        compile=config_flag(cfg, "compile"),
        adamw=str(cfg.get("adamw", "default")),
    )


def build_trainer(cfg: DictConfig, logger) -> L.Trainer:
    apply_backend_switches(cfg)
    callbacks = [instantiate(c) for c in cfg.callbacks.values() if c is not None and "_target_" in c]
    return instantiate(cfg.trainer, callbacks=callbacks, logger=logger if logger is not None else False)

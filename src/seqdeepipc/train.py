"""Train one configuration: ``python -m seqdeepipc.train model=aim_mt seq=3 [seed=..] [variant=..]``.

Compose the config, instantiate data, network, module, logger and trainer, fit, test the best
checkpoint, and leave everything in the run folder and in MLflow.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from seqdeepipc.config import hydra_main
from seqdeepipc.info import git_state
from seqdeepipc.nets.bundle import read_bundle
from seqdeepipc.training import tracking
from seqdeepipc.training.build import build_module, build_trainer
from seqdeepipc.training.pretrain import apply_encoders

INPUT_SPEC_KEYS = ("seq_len", "seq_gap", "wp_gap", "n_waypoints", "bearing_gap", "input_size", "control_dim")


def best_checkpoint(trainer: L.Trainer) -> str:
    """The monitored checkpoint's best path ('' before one is saved); the monitor-free one is last.ckpt."""
    for cb in trainer.checkpoint_callbacks:
        if getattr(cb, "monitor", None) is not None:
            return cb.best_model_path
    return ""


def input_spec(cfg: DictConfig) -> dict:
    """What a checkpoint needs to be fed correctly later: K, frame gaps, input size, control layout."""
    data = OmegaConf.to_container(cfg.data, resolve=True)
    return {k: data[k] for k in INPUT_SPEC_KEYS} | {"channel_order": "rgb", "rgb_dtype": "uint8 0..255"}


# What Lightning restores from ckpt_path= (a weights-only file has no optimizer or loop state to resume).
RESUME_KEYS = ("state_dict", "optimizer_states", "lr_schedulers", "loops")


def resolve_ckpt_path(cfg: DictConfig) -> str | None:
    """``ckpt_path=last``: the newest ``last.ckpt`` of an earlier run of this model/K/seed/variant."""
    if cfg.ckpt_path in (None, "", "null"):
        return None
    if cfg.ckpt_path != "last":
        return str(cfg.ckpt_path)  # train() reads it first: a missing or bad file is refused by name there
    family = Path(cfg.paths.output_dir).parent
    here = Path(cfg.paths.output_dir).resolve()
    found = sorted(
        (p for p in family.glob("*/checkpoints/last.ckpt") if p.parent.parent.resolve() != here),
        key=lambda p: p.stat().st_mtime,
    )
    if not found:
        raise FileNotFoundError(f"ckpt_path=last: no earlier run with checkpoints/last.ckpt under {family}")
    return str(found[-1])


def count_params(net: torch.nn.Module) -> int:
    return sum(p.numel() for p in net.parameters() if p.requires_grad)


def state_dict_bytes(net: torch.nn.Module) -> int:
    """Size of ``torch.save(net.state_dict())``: the paper's Table 2 "model size"."""
    buffer = io.BytesIO()
    torch.save(net.state_dict(), buffer)
    return buffer.tell()


def write_result(out_dir: Path, cfg: DictConfig, net: torch.nn.Module, metrics: dict, logger) -> Path:
    """``result.json``: one job's record for the comparison tables (read without MLflow)."""
    result = {
        "model": cfg.model.name,
        "seq": int(cfg.seq),
        "seed": int(cfg.seed),
        "variant": cfg.variant.name,
        "n_params": count_params(net),
        "state_dict_bytes": state_dict_bytes(net),
        "tasks": list(net.tasks),
        "mlflow_run_id": logger.run_id if logger is not None else None,
        "metrics": metrics,
    }
    path = out_dir / "result.json"
    path.write_text(json.dumps(result, indent=2, sort_keys=True))
    return path


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit and test one configuration; returns the final metrics (also written to metrics.json)."""
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = resolve_ckpt_path(cfg)
    resume_run_id = None
    if ckpt_path:  # read before any data or logger is set up: a truncated last.ckpt fails here, by name
        resume = read_bundle(ckpt_path, require=RESUME_KEYS, purpose="to resume training (ckpt_path=)")
        resume_run_id = resume.get("mlflow_run_id")
    L.seed_everything(int(cfg.seed), workers=True)  # after the refusals: their message is stderr's one line

    apply_encoders(cfg)  # before config.yaml and the bundle record it: they name the weights file
    datamodule = instantiate(cfg.data)
    net = instantiate(cfg.model.net)
    module = build_module(cfg, net, out_dir)
    logger = tracking.make_logger(cfg, run_id=resume_run_id)
    if logger is not None and resume_run_id is not None:  # a killed (RUNNING) or FAILED run goes on
        logger.experiment.update_run(resume_run_id, status="RUNNING")
    n_params = count_params(net)
    module.bundle_extra = {
        "input_spec": input_spec(cfg) | {"frame_rate_hz": float(datamodule.frame_rate_hz)},
        "dataset": datamodule.fingerprint(),
        "mlflow_run_id": logger.run_id if logger is not None else None,
        "git": git_state(Path(__file__).parent),
        "config": {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k != "hydra"},
    }
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    with tracking.run_outcome(logger, out_dir):
        trainer = build_trainer(cfg, logger)
        if logger is not None and resume_run_id is None:
            logger.log_hyperparams(tracking.run_params(cfg, n_params))
            tracking.log_dataset(logger, datamodule)  # the runs table's Dataset column
        metrics: dict[str, float] = {}
        if cfg.train:
            trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
            metrics.update({k: float(v) for k, v in trainer.callback_metrics.items()})
        best = best_checkpoint(trainer)
        if cfg.test:
            trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
            metrics.update({k: float(v) for k, v in trainer.callback_metrics.items()})
            if cfg.get("closed_loop") and best:
                from seqdeepipc.closed_loop.checkpoint import run_closed_loop  # the export and the world

                closed = run_closed_loop(cfg, best, out_dir)
                metrics.update(closed)
                if logger is not None:
                    logger.log_metrics(closed)
        write_result(out_dir, cfg, net, metrics, logger)
        tracking.log_artifacts(logger, [out_dir / "config.yaml"])
        tracking.log_artifacts(logger, [Path(best)] if best else [], "checkpoints")
    return metrics


@hydra_main("train")
def main(cfg: DictConfig) -> float | None:
    metrics = train(cfg)
    return metrics.get("val/total")


if __name__ == "__main__":
    main()

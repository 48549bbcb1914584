"""Evaluate a checkpoint on the held-out routes: ``python -m seqdeepipc.evaluate ckpt_path=... [data.root=...]``.

``probe=blank_camera`` tests it with the camera inputs blanked (``seqdeepipc.training.probes``).

The network, K and the input layout come from the checkpoint itself, so a checkpoint is tested exactly
as it was trained; the test runs in frame order with the PID state reset per route (variant=paper).
"""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, open_dict

from seqdeepipc.config import hydra_main
from seqdeepipc.nets import build_net
from seqdeepipc.nets.bundle import read_bundle, require_fields
from seqdeepipc.training import tracking
from seqdeepipc.training.build import build_module, build_trainer


def evaluate(cfg: DictConfig) -> dict[str, float]:
    ckpt_path = str(cfg.ckpt_path)
    # refuses a missing, cut-short or foreign file by name before any data is read (and before the seed's
    # log line: a refusal is the one line on stderr)
    bundle = read_bundle(ckpt_path, require=("state_dict",), purpose="to test its weights")
    require_fields(ckpt_path, bundle, ("input_spec",))
    L.seed_everything(int(cfg.seed), workers=True)
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open_dict(cfg):
        for key, value in bundle["input_spec"].items():
            if key in cfg.data:
                cfg.data[key] = value
        cfg.model.name = bundle["net_name"]
        trained = bundle.get("config", {})
        cfg.seq = bundle["input_spec"]["seq_len"]
        if "variant" in trained:
            cfg.variant = trained["variant"]
    net = build_net(bundle["net_name"], **bundle["net_config"])
    module = build_module(cfg, net, out_dir)
    datamodule = instantiate(cfg.data)
    logger = tracking.make_logger(cfg)
    trainer = build_trainer(cfg, logger)
    with tracking.run_outcome(logger, out_dir):
        if logger is not None:
            logger.log_hyperparams({"ckpt_path": ckpt_path, "model": cfg.model.name, "seq": cfg.seq})
        trainer.test(module, datamodule=datamodule, ckpt_path=ckpt_path)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
        (out_dir / "result.json").write_text(
            json.dumps({"ckpt_path": ckpt_path, "probe": cfg.get("probe"), "metrics": metrics}, indent=2)
        )
    return metrics


@hydra_main("evaluate")
def main(cfg: DictConfig) -> None:
    metrics = evaluate(cfg)
    for key in sorted(k for k in metrics if k.startswith("test/")):
        print(f"{key:28s} {metrics[key]:.4f}")


if __name__ == "__main__":
    main()

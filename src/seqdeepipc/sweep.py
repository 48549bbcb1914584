"""Hydra callback for ``make sweep``: one MLflow parent run per sweep, tables at the end.

The parent run id reaches every job through ``SEQDEEPIPC_PARENT_RUN_ID`` (inherited by launcher
workers) and a ``parent_run_id`` file in the sweep folder. Hydra skips ``on_multirun_end`` when a job
fails, so ``make sweep`` also runs ``python -m seqdeepipc.compare sweep_dir=...`` itself in that case.
"""

from __future__ import annotations

import os
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from . import tracking


class SweepCallback(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        uri = config.logger.get("tracking_uri")
        if not uri or os.environ.get("SEQDEEPIPC_PARENT_RUN_ID"):
            return
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking.store_uri(str(uri)))
        experiment = client.get_experiment_by_name(config.logger.experiment_name)
        if experiment is None:
            location = config.logger.get("artifact_location")
            if location and "://" not in str(location):
                Path(location).mkdir(parents=True, exist_ok=True)
                location = Path(location).resolve().as_uri()
            experiment_id = client.create_experiment(config.logger.experiment_name, artifact_location=location)
        else:
            experiment_id = experiment.experiment_id
        run = client.create_run(
            experiment_id,
            run_name=f"sweep-{sweep_dir.name}",
            tags={"kind": "sweep", "sweep_id": sweep_dir.name, "sweep_dir": str(sweep_dir)},
        )
        (sweep_dir / "parent_run_id").write_text(run.info.run_id)
        os.environ["SEQDEEPIPC_PARENT_RUN_ID"] = run.info.run_id
        os.environ.setdefault("SEQDEEPIPC_SWEEP_ID", sweep_dir.name)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        from omegaconf import OmegaConf

        from .compare import compare

        cfg = OmegaConf.create(
            {
                "sweep_dir": str(config.hydra.sweep.dir),
                "experiment": config.logger.get("experiment_name"),
                "filter": None,
                "parent_run_id": None,
                "tracking_uri": config.logger.get("tracking_uri"),
                "out_dir": None,
                "paths": {"log_dir": str(config.paths.log_dir)},
            }
        )
        compare(cfg)

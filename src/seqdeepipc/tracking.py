"""MLflow tracking: the store, one run per training job, flattened params, artifacts.

MLflow >= 3.13 refuses the folder store that Lightning's MLFlowLogger falls back to, so the default is a
SQLite file with an absolute artifact root (``conf/logger/mlflow.yaml``); ``logger.tracking_uri=http://...``
points every job at a tracking server instead.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from lightning.pytorch.loggers import MLFlowLogger
from omegaconf import DictConfig, OmegaConf


def store_uri(tracking_uri: str) -> str:
    """Create the folder of a SQLite store so MLflow can open it; return the URI unchanged."""
    if tracking_uri.startswith("sqlite:///"):
        Path(tracking_uri.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    return tracking_uri


def artifact_uri(location: str | None, tracking_uri: str) -> str | None:
    """The artifact root as a URI (folder created); none for a tracking server (it stores artifacts itself)."""
    if not location or tracking_uri.startswith(("http://", "https://")):
        return None
    if "://" in str(location):
        return str(location)
    Path(location).mkdir(parents=True, exist_ok=True)
    return Path(location).resolve().as_uri()


def make_logger(cfg: DictConfig, run_id: str | None = None) -> MLFlowLogger | None:
    """The run's MLFlowLogger, or None when ``logger=none``. ``run_id`` resumes an existing run."""
    lcfg = cfg.logger
    if not lcfg.get("tracking_uri"):
        return None
    tags = {"model": cfg.model.name, "seq": str(cfg.seq), "seed": str(cfg.seed), "variant": cfg.variant.name}
    if lcfg.get("parent_run_id"):
        tags["mlflow.parentRunId"] = str(lcfg.parent_run_id)
    if os.environ.get("SEQDEEPIPC_SWEEP_ID"):
        tags["sweep_id"] = os.environ["SEQDEEPIPC_SWEEP_ID"]
    return MLFlowLogger(
        experiment_name=lcfg.experiment_name,
        run_name=lcfg.run_name,
        tracking_uri=store_uri(str(lcfg.tracking_uri)),
        artifact_location=artifact_uri(lcfg.get("artifact_location"), str(lcfg.tracking_uri)),
        tags=tags if run_id is None else None,
        run_id=run_id,
    )


def flatten(d: Mapping, prefix: str = "") -> dict[str, object]:
    """Nested mapping -> {"a.b.c": value}; lists become their string form (MLflow params are strings)."""
    flat: dict[str, object] = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value if isinstance(value, (int, float, str, bool)) or value is None else str(value)
    return flat


def run_params(cfg: DictConfig, n_params: int) -> dict[str, object]:
    """The params every run logs: the headline keys first, then the flattened resolved config."""
    resolved = OmegaConf.to_container(cfg, resolve=True)
    resolved.pop("hydra", None)
    headline = {
        "model": cfg.model.name,
        "seq": int(cfg.seq),
        "seed": int(cfg.seed),
        "variant": cfg.variant.name,
        "data": str(cfg.data.root),
        "n_params": int(n_params),
    }
    return {**flatten(resolved), **headline}


def log_artifacts(logger: MLFlowLogger | None, paths: list[Path], artifact_path: str | None = None) -> None:
    """Upload files that exist to the run (missing ones are the caller's concern, not silently fatal)."""
    if logger is None:
        return
    for path in paths:
        if Path(path).exists():
            logger.experiment.log_artifact(logger.run_id, str(path), artifact_path)


def end_run(logger: MLFlowLogger | None, status: str) -> None:
    """Mark the run FINISHED or FAILED (a crashed run must not stay RUNNING)."""
    if logger is not None and logger._initialized:
        logger.experiment.set_terminated(logger.run_id, status)

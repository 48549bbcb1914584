"""Log an export's files to the training run the checkpoint names (MLflow, under ``export/``)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

from seqdeepipc.export.source import Source


def log_artifacts(source: Source, paths: Sequence[Path], folder: str = "export") -> bool:
    """Log the files under ``folder`` (``export/``; a drive artifact ``export/drive/``) of the training run
    the checkpoint names; False when it names none."""
    if not source.mlflow_run_id:
        return False
    if not source.tracking_uri:
        warnings.warn(
            f"{source.path}: names MLflow run {source.mlflow_run_id} but no logger.tracking_uri; not logged",
            stacklevel=2,
        )
        return False
    from mlflow.tracking import MlflowClient

    from seqdeepipc.training.tracking import store_uri

    client = MlflowClient(store_uri(str(source.tracking_uri)))
    for path in paths:
        client.log_artifact(source.mlflow_run_id, str(path), folder)
    return True

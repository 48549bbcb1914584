"""Attach a comparison's files to the sweep's MLflow parent run (the MLflow UI shows them)."""

from __future__ import annotations

from pathlib import Path


def log_to_parent(
    paths: list[Path], tracking_uri: str, parent_run: str, n_missing: int = 0, finish: bool = True
) -> None:
    """Attach the tables to the sweep's parent run under ``comparison/`` (the MLflow UI shows them), tag
    how many cells are missing, and mark the run FINISHED (a sweep with missing cells still finished)."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    for p in paths:
        client.log_artifact(parent_run, str(p), "comparison")
    client.set_tag(parent_run, "comparison.missing", str(n_missing))
    if finish:
        client.set_terminated(parent_run, "FINISHED")

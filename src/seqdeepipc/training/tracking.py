"""MLflow tracking: the store, one run per training job, flattened params, artifacts.

MLflow >= 3.13 refuses the folder store that Lightning's MLFlowLogger falls back to, so the default is a
SQLite file with an absolute artifact root (``conf/logger/mlflow.yaml``); ``logger.tracking_uri=http://...``
points every job at a tracking server instead.

Each training run also logs its data as MLflow dataset inputs (:func:`log_dataset`), one per split, so
the runs table's Dataset column names the data a run saw and its digest.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from omegaconf import DictConfig, OmegaConf

if TYPE_CHECKING:  # Lightning is imported by make_logger only: importing tracking stays light
    from lightning.pytorch.loggers import MLFlowLogger

# The ``kind`` tag of a run started outside a sweep (``make demo`` sets ``demo``); ui_links finds the
# newest such run. A sweep's parent run is tagged ``kind=sweep`` by seqdeepipc.sweep.
RUN_KIND_ENV = "SEQDEEPIPC_RUN_KIND"


def store_uri(tracking_uri: str) -> str:
    """Create the folder of a SQLite store so MLflow can open it; return the URI unchanged."""
    if tracking_uri.startswith("sqlite:///"):
        Path(tracking_uri.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    return tracking_uri


def prepare_store(
    tracking_uri: str | None, experiment_name: str | None = None, artifact_location: str | None = None
) -> None:
    """Create and migrate a SQLite store, and the experiment if named, once, under a file lock
    (``<store>.lock`` beside the file), before a run touches it.

    Why: jobs that start together on a new store (a SLURM array, two terminals, a parallel launcher)
    otherwise all run MLflow's schema migration and all but one die in it ("Online migration expected to
    match one row ... 0 found"), and two that find no experiment both create it. Under the lock the first
    job builds the store, the others wait and then only open it. Writes after that wait on each other
    through SQLite's busy timeout, which MLflow sets for its sessions (20 s): no "database is locked".
    """
    if not (tracking_uri and str(tracking_uri).startswith("sqlite:///")):
        return  # logger=none, or a server, which creates its own store
    from filelock import FileLock
    from mlflow.tracking import MlflowClient

    uri = store_uri(str(tracking_uri))
    with FileLock(uri.removeprefix("sqlite:///").split("?", 1)[0] + ".lock"):
        client = MlflowClient(uri)  # opening a store creates and migrates it
        if experiment_name and client.get_experiment_by_name(experiment_name) is None:
            client.create_experiment(experiment_name, artifact_location=artifact_location)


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
    from lightning.pytorch.loggers import MLFlowLogger

    lcfg = cfg.logger
    if not lcfg.get("tracking_uri"):
        return None
    tags = {"model": cfg.model.name, "seq": str(cfg.seq), "seed": str(cfg.seed), "variant": cfg.variant.name}
    if lcfg.get("parent_run_id"):
        tags["mlflow.parentRunId"] = str(lcfg.parent_run_id)
    if os.environ.get("SEQDEEPIPC_SWEEP_ID"):
        tags["sweep_id"] = os.environ["SEQDEEPIPC_SWEEP_ID"]
    if os.environ.get(RUN_KIND_ENV):
        tags["kind"] = os.environ[RUN_KIND_ENV]
    artifacts = artifact_uri(lcfg.get("artifact_location"), str(lcfg.tracking_uri))
    prepare_store(str(lcfg.tracking_uri), lcfg.experiment_name, artifacts)  # before MLflow opens it
    return MLFlowLogger(
        experiment_name=lcfg.experiment_name,
        run_name=lcfg.run_name,
        tracking_uri=store_uri(str(lcfg.tracking_uri)),
        artifact_location=artifacts,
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


def split_digest(fingerprint: str, split: str, routes: Sequence[str]) -> str:
    """12 hex digits naming one split's data: the dataset's fingerprint (dataset.yml and every split's
    route names, as stored in checkpoints) and this split's routes. K and the frame gaps are not in it:
    every run of a sweep shows the same digest for the same data."""
    blob = json.dumps({"fingerprint": fingerprint, "split": split, "routes": list(routes)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def dataset_input(root: str | Path, fingerprint: str, split: str, routes: Sequence[str], frames: int):
    """One split as an MLflow dataset input: name = the dataset folder's name, digest =
    :func:`split_digest`, source = the folder, context tag = the split, profile = its route and frame
    counts, and the dataset's fingerprint as a tag (the one checkpoints and manifest.json carry)."""
    from mlflow.entities import Dataset, DatasetInput, InputTag
    from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT

    folder = Path(root).resolve()
    dataset = Dataset(
        name=folder.name,
        digest=split_digest(fingerprint, split, routes),
        source_type="local",
        source=json.dumps({"uri": folder.as_uri()}),
        profile=json.dumps({"routes": len(routes), "frames": int(frames)}),
    )
    return DatasetInput(
        dataset, [InputTag(MLFLOW_DATASET_CONTEXT, split), InputTag("fingerprint", fingerprint)]
    )


def datamodule_inputs(datamodule) -> list:
    """The data module's splits as dataset inputs, from folder listings only (no frame is read, no cache
    is built: this runs before training starts)."""
    from seqdeepipc.data import layout

    fingerprint = datamodule.fingerprint()
    inputs = []
    for split in layout.SPLITS:
        routes = datamodule.route_names(split)
        if not routes:  # e.g. a dataset without test routes, trained with test=false
            continue
        folder = layout.split_dir(datamodule.root, split)
        frames = sum(len(layout.frame_stems(folder / name)) for name in routes)
        inputs.append(dataset_input(datamodule.root, fingerprint, split, routes, frames))
    return inputs


def log_dataset(logger: MLFlowLogger | None, datamodule) -> None:
    """Log the run's data (every split) as MLflow dataset inputs: the runs table's Dataset column."""
    if logger is None:
        return
    logger.experiment.log_inputs(logger.run_id, datasets=datamodule_inputs(datamodule))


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


@contextlib.contextmanager
def run_outcome(logger: MLFlowLogger | None, out_dir: Path):
    """Around a job's work: on success upload ``result.json``, ``test_frames.csv`` and the figures from
    ``out_dir`` and mark the run FINISHED; on any exception mark it FAILED and re-raise."""
    try:
        yield
        log_artifacts(logger, [out_dir / "result.json", out_dir / "test_frames.csv"])
        log_artifacts(logger, sorted((out_dir / "figures").glob("*.png")), "figures")
    except BaseException:
        end_run(logger, "FAILED")
        raise
    end_run(logger, "FINISHED")

"""The sweep's Hydra callback, for any launcher (``conf/hydra/default.yaml``; ``python -m seqdeepipc.sweep``
runs the multirun):

- ``on_multirun_start`` (in the process that launches the jobs): creates the parent run with the tags
  ``kind=sweep``, ``sweep_id``, ``sweep_dir`` and ``expected_cells`` (the grid, so the tables can name
  cells that never started), writes ``<sweep_dir>/parent_run_id``, and exports
  ``SEQDEEPIPC_PARENT_RUN_ID`` and ``SEQDEEPIPC_SWEEP_ID``. Launchers start their workers afterwards
  (joblib's loky processes, submitit's local processes or SLURM jobs) and they inherit both, so every
  job resolves the same sweep folder and tags its run as a child (``conf/logger/mlflow.yaml``). It also
  records the request in ``<sweep_dir>/sweep.yaml`` (what a resume reads) and holds ``<sweep_dir>/.sweep.lock``
  while the sweep runs, so a resume cannot start beside it.
- ``on_multirun_end``: the tables from MLflow (``parent_run``), or from the folder when there is no
  tracking URI (``logger=none``), logged to the parent run, which is then FINISHED.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from seqdeepipc.sweeping.resume import write_spec

SWEEP_ID_ENV = "SEQDEEPIPC_SWEEP_ID"
PARENT_ENV = "SEQDEEPIPC_PARENT_RUN_ID"
LOCK_FILE = ".sweep.lock"
STATS_KEYS = ("reference", "n_boot", "n_perm", "ci_level", "alpha", "seed")


def new_sweep_id() -> str:
    """``YYYYmmdd-HHMMSS-<pid>``: sortable, and unique among sweeps started on one machine."""
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


@dataclass
class SweepRecord:
    """What the launching process knows about the sweep in progress (for ``seqdeepipc.sweep.main``'s fallback)."""

    sweep_dir: Path
    parent_run: str | None
    tracking_uri: str | None
    experiment: str | None
    log_dir: str
    compare_options: dict
    tables_built: bool = False
    lock_fd: int | None = None  # <sweep_dir>/.sweep.lock, held while the sweep runs


class SweepCallback(Callback):
    """One MLflow parent run per multirun, and the comparison tables when it ends.

    Args:
        compare: options of the tables built at the end, keys of ``conf/compare.yaml`` (e.g.
            ``hydra.callbacks.sweep.compare.n_boot=1000``); None or absent = the value there.
    """

    last: SweepRecord | None = None  # the newest sweep started in this process

    def __init__(self, compare: dict | None = None) -> None:
        from seqdeepipc.config import CONF_DIR

        self.compare = {k: v for k, v in dict(compare or {}).items() if v is not None}
        known = set(OmegaConf.load(CONF_DIR / "compare.yaml")) - {"defaults", "hydra"}
        unknown = sorted(set(self.compare) - known)
        if unknown:  # checked when the sweep starts, not when its tables are due
            raise ValueError(
                f"hydra.callbacks.sweep.compare: unknown option(s) {unknown}; "
                f"conf/compare.yaml has {sorted(known)}"
            )

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        # Hydra sets HydraConfig per job only; the sweep folder and the store (paths.root_dir falls back on
        # ${hydra:runtime.cwd}) must resolve here too, and in the sweeper right after this.
        if not HydraConfig.initialized():
            HydraConfig.instance().set_config(config)
        check_launcher(config)
        sweep_dir = Path(str(config.hydra.sweep.dir)).resolve()
        sweep_dir.mkdir(parents=True, exist_ok=True)
        lock_fd = lock_sweep(sweep_dir)
        sweep_id = os.environ.setdefault(SWEEP_ID_ENV, sweep_dir.name)  # workers resolve the same folder
        uri = config.logger.get("tracking_uri")
        record = SweepRecord(
            sweep_dir, os.environ.get(PARENT_ENV) or None, str(uri) if uri else None,
            config.logger.get("experiment_name"), str(config.paths.log_dir), self.compare,
        )  # fmt: skip
        record.lock_fd = lock_fd
        SweepCallback.last = record  # set first: without a parent run the tables come from the folder
        write_spec(sweep_dir, config, self.compare)
        if uri and record.parent_run is None:
            record.parent_run = create_parent_run(config, sweep_dir, sweep_id)
            os.environ[PARENT_ENV] = record.parent_run
        if record.parent_run:
            (sweep_dir / "parent_run_id").write_text(record.parent_run)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        record = SweepCallback.last
        if record is not None:
            build_tables(record)
            unlock_sweep(record)


def lock_sweep(sweep_dir: Path) -> int:
    """Hold ``<sweep_dir>/.sweep.lock`` (released when this process ends): one process per sweep folder."""
    path = Path(sweep_dir) / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        # SystemExit: Hydra turns an exception raised in a callback into a warning and goes on
        raise SystemExit(
            f"seqdeepipc.sweep: {sweep_dir} is in use by {holder} (it holds {path}); wait for that sweep to "
            "end, or stop it, before resuming it"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
    return fd


def unlock_sweep(record: SweepRecord) -> None:
    if record.lock_fd is not None:
        os.close(record.lock_fd)
        record.lock_fd = None


def check_launcher(config: DictConfig) -> None:
    """Refuse DDP across several processes inside a multirun, unless SLURM starts the processes.

    Lightning starts DDP ranks by re-running the command line; under ``-m`` every rank would re-run the
    whole sweep. With ``hydra/launcher=slurm`` srun starts one task per device and Lightning joins them.
    """
    trainer = config.get("trainer") or {}
    strategy = str(trainer.get("strategy", "auto"))
    devices, nodes = trainer.get("devices", 1), trainer.get("num_nodes", 1)
    several = str(devices) not in ("1", "auto") or int(nodes or 1) > 1
    launcher = str(config.hydra.launcher.get("_target_", ""))
    if strategy.startswith("ddp") and several and "SlurmLauncher" not in launcher:
        # SystemExit: Hydra turns an exception raised in a callback into a warning and goes on
        raise SystemExit(
            f"seqdeepipc.sweep: trainer=ddp with devices={devices}, num_nodes={nodes} cannot run inside a "
            f"multirun with {launcher.rsplit('.', 1)[-1] or 'this launcher'}: Lightning would start every "
            "rank by re-running the whole sweep. Use hydra/launcher=slurm (srun starts the ranks), or run "
            "the DDP jobs one at a time without -m (docs/sweeps.md)."
        )


def create_parent_run(config: DictConfig, sweep_dir: Path, sweep_id: str) -> str:
    """The sweep's parent run in the jobs' experiment (created if new, with the logger's artifact root)."""
    from mlflow.tracking import MlflowClient

    from seqdeepipc.compare.cells import CELLS_TAG, format_cells, grid_from_overrides
    from seqdeepipc.training import tracking

    uri = tracking.store_uri(str(config.logger.tracking_uri))
    name = config.logger.experiment_name
    artifacts = tracking.artifact_uri(config.logger.get("artifact_location"), str(config.logger.tracking_uri))
    tracking.prepare_store(
        str(config.logger.tracking_uri), name, artifacts
    )  # two sweeps at once: one creates
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:  # a tracking server: prepare_store leaves it to the server
        experiment_id = client.create_experiment(name, artifact_location=artifacts)
    else:
        experiment_id = experiment.experiment_id
    overrides = [str(o) for o in OmegaConf.to_container(config.hydra.overrides.task, resolve=False)]
    cells = grid_from_overrides(overrides, (config.model.name, config.seq, config.seed))
    tags = {
        "kind": "sweep",
        "sweep_id": sweep_id,
        "sweep_dir": str(sweep_dir),
        "sweep_overrides": " ".join(overrides)[:8000],  # MLflow keeps tags up to 8000 characters
    }
    text = format_cells(cells)
    if len(text) <= 8000:  # MLflow's tag length limit; without the tag only the folder names missing cells
        tags[CELLS_TAG] = text
    run = client.create_run(experiment_id, run_name=f"sweep-{sweep_id}", tags=tags)
    return run.info.run_id


def compare_config(record: SweepRecord, options: dict | None = None) -> DictConfig:
    """The options of ``python -m seqdeepipc.compare`` for this sweep: statistics from conf/compare.yaml,
    the source (MLflow parent run, else the folder) and the output folder (the sweep's)."""
    from seqdeepipc.config import CONF_DIR

    saved = OmegaConf.load(CONF_DIR / "compare.yaml")
    cfg = OmegaConf.create(
        {
            **{key: saved[key] for key in STATS_KEYS},
            "sweep_dir": None if record.parent_run and record.tracking_uri else str(record.sweep_dir),
            "parent_run": record.parent_run,
            "experiment": record.experiment,
            "filter": None,
            "tracking_uri": record.tracking_uri,
            "out_dir": str(record.sweep_dir),
            "finish_parent": True,
            "paths": {"log_dir": record.log_dir},
        }
    )
    return OmegaConf.merge(cfg, OmegaConf.create(dict(options or {})))


def build_tables(record: SweepRecord) -> list[Path]:
    """The comparison of one sweep (once per sweep; ``seqdeepipc.sweep.main`` calls it when a job failed)."""
    from seqdeepipc.compare.command import compare

    paths = compare(compare_config(record, record.compare_options))
    record.tables_built = True
    return paths

"""The comparison study as one Hydra multirun: an MLflow parent run per sweep, the tables at its end.

    python -m seqdeepipc.sweep model=seq_deepipc,deepipc,aim_mt,huang seq=1,2,3 seed=0,1,2 [overrides]
    python -m seqdeepipc.sweep resume=logs/sweeps/<id> [hydra overrides, e.g. hydra/launcher=gpus]
    python -m seqdeepipc.sweep ... hydra/launcher=gpus [jobs_per_gpu=4] [gpus=2]

runs ``python -m seqdeepipc.train -m <overrides>`` in this process with a unique sweep id (time + pid, so
two sweeps started in the same second get two folders) and builds the tables even when a job failed.
Hydra skips ``on_multirun_end`` when any job fails; :func:`main` then runs the comparison itself, so a
failing job never loses the others. ``make sweep`` calls this. ``resume=`` runs only what a sweep folder
is missing (:mod:`seqdeepipc.sweeping.resume`); ``jobs_per_gpu=`` / ``gpus=`` are short for
``hydra.callbacks.gpus.jobs_per_gpu=`` / ``.gpus=`` of ``hydra/launcher=gpus`` (:mod:`seqdeepipc.sweeping.gpu_slots`).

:class:`SweepCallback` (``conf/hydra/default.yaml``) does the rest for any launcher:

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
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from seqdeepipc.sweeping.resume import only_cells, prepare, read_spec, resume_argv, write_spec

SWEEP_ID_ENV = "SEQDEEPIPC_SWEEP_ID"
PARENT_ENV = "SEQDEEPIPC_PARENT_RUN_ID"
LOCK_FILE = ".sweep.lock"
GPU_SHORTHANDS = ("jobs_per_gpu", "gpus")  # python -m seqdeepipc.sweep jobs_per_gpu=4 gpus=2
STATS_KEYS = ("reference", "n_boot", "n_perm", "ci_level", "alpha", "seed")


def new_sweep_id() -> str:
    """``YYYYmmdd-HHMMSS-<pid>``: sortable, and unique among sweeps started on one machine."""
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


@dataclass
class SweepRecord:
    """What the launching process knows about the sweep in progress (for :func:`main`'s fallback)."""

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
    """The comparison of one sweep (once per sweep; :func:`main` calls it when a job failed)."""
    from seqdeepipc.compare.command import compare

    paths = compare(compare_config(record, record.compare_options))
    record.tables_built = True
    return paths


def split_args(argv: list[str]) -> tuple[str | None, list[str]]:
    """``resume=DIR`` apart from the rest; ``jobs_per_gpu=`` / ``gpus=`` spelt out for ``hydra/launcher=gpus``."""
    resume, rest = None, []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if key == "resume" and sep:
            if resume is not None or not value:
                raise SystemExit(f"seqdeepipc.sweep: resume= takes one sweep folder, got {arg!r}")
            resume = value
        elif key in GPU_SHORTHANDS and sep:
            rest.append(f"hydra.callbacks.gpus.{key}={value}")
        else:
            rest.append(arg)
    return resume, rest


def check_gpu_options(argv: list[str]) -> None:
    """The gpus callback's options exist only under hydra/launcher=gpus: say so instead of Hydra's
    'Key not in' error."""
    options = [a for a in argv if a.lstrip("+").startswith("hydra.callbacks.gpus.")]
    if options and "hydra/launcher=gpus" not in argv:
        shown = ", ".join(o.rsplit(".", 1)[-1] for o in options)
        raise SystemExit(
            f"seqdeepipc.sweep: {shown}: option(s) of hydra/launcher=gpus, which is not selected; add "
            "hydra/launcher=gpus (make sweep LAUNCHER=gpus)"
        )


def main(argv: list[str] | None = None) -> int:
    """``python -m seqdeepipc.train -m <argv>``, then the tables if a failed job made Hydra skip them;
    with ``resume=DIR``, the recorded multirun of that folder, restricted to what is missing."""
    resume, argv = split_args(list(sys.argv[1:] if argv is None else argv))
    if resume is None:
        check_gpu_options(argv)
        return run_multirun(argv)
    sweep_dir = Path(resume).resolve()
    spec = read_spec(sweep_dir)
    check_gpu_options(resume_argv(spec, argv, sweep_dir))
    os.close(lock_sweep(sweep_dir))  # refuse a sweep in progress before anything is moved
    prepared = prepare(sweep_dir, argv)
    with only_cells(prepared.plan, prepared.spec.base):
        return run_multirun(prepared.argv, prepared.env, cwd=prepared.spec.cwd)


def run_multirun(argv: list[str], env: dict[str, str | None] | None = None, cwd: str | None = None) -> int:
    """The multirun in this process (``env`` set, a None value unset, and ``cwd`` entered for its
    duration), then the tables if a failed job made Hydra skip them; returns the exit code."""
    from seqdeepipc import train
    from seqdeepipc.sweep import SweepCallback as Registered  # under `python -m` this file is also __main__
    from seqdeepipc.sweeping.gpu_slots import DEVICES_ENV

    names = (SWEEP_ID_ENV, PARENT_ENV, DEVICES_ENV, *(env or {}))
    saved_env = {name: os.environ.get(name) for name in names}
    for name, value in (env or {}).items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    os.environ.setdefault(SWEEP_ID_ENV, new_sweep_id())
    Registered.last = None
    saved_cwd = os.getcwd()
    saved_argv, sys.argv = sys.argv, ["seqdeepipc.train", "-m", *argv]
    try:
        if cwd is not None:
            os.chdir(cwd)
        train.main()
        code = 0
    except SystemExit as exit_:  # Hydra exits 1 when a job raised (after running the others)
        code = exit_.code if isinstance(exit_.code, int) else 1
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        for name, value in saved_env.items():  # a second sweep in this process gets its own id and parent
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    record = Registered.last
    if code and record is not None and not record.tables_built:
        print(f"seqdeepipc.sweep: a job failed (exit {code}); building the tables from what finished")
        build_tables(record)
    if record is not None:
        unlock_sweep(record)
    return code


if __name__ == "__main__":
    sys.exit(main())

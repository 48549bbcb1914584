"""Jobs started together on one SQLite store (issue 25 item 6): the store is created and migrated once,
under a file lock beside it (seqdeepipc.training.tracking.prepare_store), so no job dies in MLflow's
schema migration and none sees "database is locked".

The fast tests start 4 processes that use the store the way a training does (tracking.make_logger, the
run's params and metrics, tracking.run_outcome); the slow one starts 4 real trainings. Without the lock the
fresh-store test fails on most tries: 3 of the 4 jobs die in the migration."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import subprocess
import sys
import traceback
from pathlib import Path

import pytest
from omegaconf import OmegaConf

JOBS = 4


def job_cfg(tmp: Path, index: int):
    """The keys of the train config that make_logger reads, as conf/logger/mlflow.yaml resolves them."""
    return OmegaConf.create(
        {
            "model": {"name": "seq_deepipc"},
            "seq": 1,
            "seed": index,
            "variant": {"name": "paper"},
            "logger": {
                "experiment_name": "seqdeepipc",
                "run_name": f"seq_deepipc-K1-s{index}-paper",
                "tracking_uri": f"sqlite:///{tmp}/logs/mlflow/mlflow.db",
                "artifact_location": str(tmp / "logs" / "mlflow" / "artifacts"),
                "parent_run_id": None,
            },
        }
    )


def one_job(tmp: str, index: int, start) -> None:
    """A training's MLflow traffic: open the store once every job is ready (the barrier), log params and a
    few metrics, upload result.json and mark the run FINISHED. MLflow's warnings (its engine retries name
    "database is locked") and any traceback go to job<index>.log."""
    folder = Path(tmp)
    logging.basicConfig(filename=folder / f"job{index}.log", level=logging.WARNING, force=True)
    try:
        from seqdeepipc.training import tracking

        out = folder / f"out{index}"
        out.mkdir()
        (out / "result.json").write_text("{}")
        start.wait(timeout=120)
        logger = tracking.make_logger(job_cfg(folder, index))
        with tracking.run_outcome(logger, out):
            logger.log_hyperparams({"seed": index, "model": "seq_deepipc"})
            for step in range(5):
                logger.log_metrics({"train/total": 1.0 / (step + 1)}, step=step)
    except BaseException:
        with open(folder / f"job{index}.log", "a") as log:
            log.write(traceback.format_exc())
        raise


def run_jobs(tmp: Path, indices: range) -> None:
    """One process per index, started together; each must exit 0 and log no "database is locked".

    Forked from this process with Lightning and MLflow imported (a spawned interpreter spends ~10 s of CPU
    importing them, 4 at once most of a minute on 2 cores). Nothing of the store is inherited: this process
    never opens a test's store, each job opens it itself, as a new job does."""
    import lightning.pytorch.loggers  # noqa: F401
    import mlflow.tracking  # noqa: F401

    context = multiprocessing.get_context("fork")
    start = context.Barrier(len(indices))
    jobs = [context.Process(target=one_job, args=(str(tmp), i, start)) for i in indices]
    for job in jobs:
        job.start()
    for job in jobs:
        job.join(timeout=300)
        if job.is_alive():  # hung: fail below with the logs, leave no process behind
            job.kill()
            job.join()
    logs = "\n".join((tmp / f"job{i}.log").read_text() for i in indices if (tmp / f"job{i}.log").exists())
    assert [job.exitcode for job in jobs] == [0] * len(indices), logs
    assert "database is locked" not in logs


def finished_runs(tmp: Path) -> list[str]:
    """The run statuses of the store's one seqdeepipc experiment (its artifact root the logger's)."""
    import sqlite3

    db = tmp / "logs" / "mlflow" / "mlflow.db"
    with contextlib.closing(sqlite3.connect(db)) as con:  # not MLflow: this process keeps no engine of it
        experiments = con.execute("select experiment_id, artifact_location from experiments where name = ?",
                                  ("seqdeepipc",)).fetchall()  # fmt: skip
        assert len(experiments) == 1
        ((experiment_id, location),) = experiments
        assert location == (tmp / "logs" / "mlflow" / "artifacts").resolve().as_uri()
        rows = con.execute("select status from runs where experiment_id = ?", (experiment_id,)).fetchall()
    return sorted(status for (status,) in rows)


def test_first_jobs_at_once_on_a_fresh_store_all_finish(tmp_path):
    run_jobs(tmp_path, range(JOBS))
    assert finished_runs(tmp_path) == ["FINISHED"] * JOBS
    assert (tmp_path / "logs" / "mlflow" / "mlflow.db.lock").exists()  # the lock lies beside the store


def test_jobs_at_once_on_an_existing_store_all_finish(tmp_path):
    run_jobs(tmp_path, range(JOBS, JOBS + 1))  # an earlier job made the store and the experiment
    run_jobs(tmp_path, range(JOBS))
    assert finished_runs(tmp_path) == ["FINISHED"] * (JOBS + 1)


@pytest.mark.slow
def test_trainings_started_together_on_a_fresh_log_dir_all_finish(synthetic_root, tmp_path):
    """The issue's case itself: 4 `python -m seqdeepipc.train ... profile=smoke` at once, one log_dir."""
    command = [sys.executable, "-m", "seqdeepipc.train", "model=seq_deepipc", "seq=1", "profile=smoke",
               "callbacks=none", f"data.root={synthetic_root}", f"paths.root_dir={tmp_path}"]  # fmt: skip
    trainings = [
        subprocess.Popen(
            [*command, f"seed={seed}"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for seed in range(JOBS)
    ]
    outputs = [training.communicate(timeout=900)[0] for training in trainings]
    for training, output in zip(trainings, outputs):
        assert training.returncode == 0, output[-4000:]
        assert "database is locked" not in output
    assert finished_runs(tmp_path) == ["FINISHED"] * JOBS

"""Scale-out paths that run on one CPU machine: DDP with 2 gloo processes, the submitit launcher in local
mode (hydra/launcher=slurm_local), and parallel joblib jobs (hydra/launcher=parallel) writing to one MLflow
tracking server on loopback; and the launcher configs as they compose.

Every run is a subprocess (DDP re-runs the command line for rank 1; the launchers start their own
workers) on the tiny synthetic dataset with DeepIPC K=1, the cheapest model.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import lightning as L
import pytest
import torch

from test_sweep import clean_env, run, tail

TESTS = Path(__file__).resolve().parent
JOB = [
    "model=deepipc",
    "seq=1",
    "profile=smoke",
    "logger.figures=0",
    "callbacks=none",
    "+trainer.enable_checkpointing=false",
]
ONE_BATCH = [f"trainer.limit_{stage}_batches=1" for stage in ("train", "val", "test")]
CHEAP_TABLES = ["hydra.callbacks.sweep.compare.n_boot=200", "hydra.callbacks.sweep.compare.n_perm=199"]


class RankProbe(L.Callback):
    """Writes, per rank, what it trained on and where its weights ended (``rank<i>.json`` in ``out_dir``)."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = Path(out_dir)
        self.frames: list[str] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.frames += [f"{m['route']}/{m['stem']}" for m in batch["meta"]]

    def on_train_end(self, trainer, pl_module) -> None:
        params = torch.cat([p.detach().double().flatten() for p in pl_module.net.parameters()])
        self.out_dir.mkdir(parents=True, exist_ok=True)
        record = {
            "rank": trainer.global_rank, "world": trainer.world_size, "frames": self.frames,
            "task_weights": pl_module.weighting.w.detach().tolist(),
            "param_sum": float(params.sum()), "param_abs_sum": float(params.abs().sum()),
        }  # fmt: skip
        (self.out_dir / f"rank{trainer.global_rank}.json").write_text(json.dumps(record))


def children(uri: str) -> tuple[object, list]:
    """The single sweep parent run of a store and its child runs."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    (exp,) = [e for e in client.search_experiments() if e.name == "seqdeepipc"]
    (parent,) = client.search_runs([exp.experiment_id], "tags.kind = 'sweep'")
    kids = client.search_runs([exp.experiment_id], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'")
    return client, parent, kids


# -------------------------------------------------------------------------------------------------- DDP
# Heavy (several interpreters): `make test-full` runs it; CI's 10-minute budget keeps it out of `make test`.
@pytest.mark.slow
def test_ddp_two_cpu_processes(synthetic_root, tmp_path):
    """trainer=ddp on 2 gloo ranks: each rank trains on its own half of the frames, gradients are averaged
    (parameters stay identical), one MLflow run. MGN's task weights are stepped per rank from that rank's
    own last-batch losses, so they differ (docs/sweeps.md, DDP); its second-order term into the model is
    switched off here so the parameters can be compared exactly."""
    from mlflow.tracking import MlflowClient

    probe = tmp_path / "probe"
    ddp = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2"]
    places = [f"data.root={synthetic_root}", f"paths.root_dir={tmp_path}"]
    probing = ["+callbacks.probe._target_=test_scaleout.RankProbe", f"+callbacks.probe.out_dir={probe}"]
    args = [sys.executable, "-m", "seqdeepipc.train", *ddp, *JOB, *places, *probing]
    args.append("+weighting.second_order_into_model=false")
    env = clean_env(PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    code = run(args, env, tmp_path / "ddp.log", timeout=900)
    assert code == 0, tail(tmp_path / "ddp.log")
    ranks = [json.loads((probe / f"rank{i}.json").read_text()) for i in (0, 1)]
    assert [r["rank"] for r in ranks] == [0, 1] and {r["world"] for r in ranks} == {2}
    # profile=smoke: 2 batches of 2 per rank, drawn by a DistributedSampler: disjoint halves
    assert [len(r["frames"]) for r in ranks] == [4, 4]
    assert not set(ranks[0]["frames"]) & set(ranks[1]["frames"])
    assert (
        ranks[0]["param_sum"] == ranks[1]["param_sum"]
        and ranks[0]["param_abs_sum"] == ranks[1]["param_abs_sum"]
    )
    assert ranks[0]["task_weights"] != ranks[1]["task_weights"]
    assert len(ranks[0]["task_weights"]) == 3  # percep, waypoints, control
    # every rank tests its own shard and writes test_frames.csv: the file holds one rank's 2 x 2 frames
    (frames,) = (tmp_path / "logs" / "runs").glob("deepipc-K1-s0-paper/*/test_frames.csv")
    assert len(frames.read_text().splitlines()) == 1 + 4 + 2  # header, frames, avg and stddev rows
    client = MlflowClient(f"sqlite:///{tmp_path}/logs/mlflow/mlflow.db")
    (run_,) = client.search_runs([client.get_experiment_by_name("seqdeepipc").experiment_id])
    assert run_.info.status == "FINISHED" and "test/wp_mae" in run_.data.metrics
    assert run_.data.params["trainer.strategy"] == "ddp" and run_.data.params["trainer.devices"] == "2"


# Heavy (several interpreters): `make test-full` runs it; CI's 10-minute budget keeps it out of `make test`.
@pytest.mark.slow
def test_ddp_inside_a_basic_multirun_is_refused_before_any_job(synthetic_root, tmp_path):
    ddp = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2"]
    places = [
        f"data.root={synthetic_root}",
        f"paths.root_dir={tmp_path}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    code = run([sys.executable, "-m", "seqdeepipc.train", "-m", *ddp, "seed=0,1", *JOB, *places], clean_env(),
               tmp_path / "refused.log", timeout=300)  # fmt: skip
    log = (tmp_path / "refused.log").read_text()
    assert code == 1 and "cannot run inside a multirun with BasicLauncher" in log
    assert not list((tmp_path / "sweep").glob("deepipc-*"))  # no job started


# ------------------------------------------------------------------------------------ submitit, local
# Heavy (several interpreters): `make test-full` runs it; CI's 10-minute budget keeps it out of `make test`.
@pytest.mark.slow
def test_submitit_local_launcher_runs_two_jobs(synthetic_root, tmp_path):
    sweep_dir = tmp_path / "sweep"
    args = [sys.executable, "-m", "seqdeepipc.train", "-m", "hydra/launcher=slurm_local", "seed=0,1", *JOB,
            *ONE_BATCH, *CHEAP_TABLES, f"data.root={synthetic_root}", f"paths.root_dir={tmp_path}",
            f"hydra.sweep.dir={sweep_dir}", "hydra.launcher.timeout_min=15"]  # fmt: skip
    code = run(args, clean_env(), tmp_path / "submitit.log", timeout=900)
    assert code == 0, tail(tmp_path / "submitit.log")
    for seed in (0, 1):
        result = json.loads((sweep_dir / f"deepipc-K1-s{seed}" / "result.json").read_text())
        assert (result["model"], result["seed"]) == ("deepipc", seed)
    job_logs = sorted((sweep_dir / ".submitit").glob("*/*_log.out"))
    assert len(job_logs) == 2  # one submitit job (own process, own log) per cell
    client, parent, kids = children(f"sqlite:///{tmp_path}/logs/mlflow/mlflow.db")
    assert sorted(r.data.params["seed"] for r in kids) == ["0", "1"]
    assert {r.info.status for r in kids} == {"FINISHED"} and parent.info.status == "FINISHED"
    assert (sweep_dir / "comparison.md").exists() and (sweep_dir / "models.md").exists()


# ---------------------------------------------------------------------------- joblib + tracking server
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until_up(url: str, server: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"mlflow server exited with {server.returncode} before answering {url}")
        try:
            with urllib.request.urlopen(url, timeout=2) as reply:
                if reply.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(f"mlflow server did not answer {url} within {timeout:.0f} s")


@pytest.fixture
def tracking_server(tmp_path):
    """``mlflow server`` on a free loopback port with a SQLite backend and a proxied artifact root."""
    port = free_port()
    store = tmp_path / "server"
    store.mkdir()
    args = [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", f"sqlite:///{store}/mlflow.db",
            "--artifacts-destination", str(store / "artifacts"), "--host", "127.0.0.1", "--port", str(port),
            "--workers", "1"]  # fmt: skip
    log = open(tmp_path / "server.log", "w")
    server = subprocess.Popen(args, cwd=tmp_path, env=clean_env(), stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)  # fmt: skip
    try:
        wait_until_up(f"http://127.0.0.1:{port}/health", server)
        yield f"http://127.0.0.1:{port}", store
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGTERM)  # the server's own process group: it and its workers
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)
                server.wait()
        log.close()


# Heavy (several interpreters): `make test-full` runs it; CI's 10-minute budget keeps it out of `make test`.
@pytest.mark.slow
def test_parallel_jobs_write_to_one_tracking_server(synthetic_root, tmp_path, tracking_server):
    uri, store = tracking_server
    sweep_dir = tmp_path / "sweep"
    places = [f"data.root={synthetic_root}", f"paths.root_dir={tmp_path}", f"hydra.sweep.dir={sweep_dir}"]
    server = [f"logger.tracking_uri={uri}", "logger.artifact_location=null"]
    launcher = ["hydra/launcher=parallel", "hydra.launcher.n_jobs=2"]
    args = [
        sys.executable,
        "-m",
        "seqdeepipc.train",
        "-m",
        *launcher,
        "seed=0,1",
        *JOB,
        *ONE_BATCH,
        *CHEAP_TABLES,
    ]
    args += [*places, *server]
    code = run(args, clean_env(), tmp_path / "joblib.log", timeout=900)
    assert code == 0, tail(tmp_path / "joblib.log")
    assert "Joblib.Parallel(n_jobs=2" in (tmp_path / "joblib.log").read_text()
    client, parent, kids = children(uri)
    assert sorted(r.data.params["seed"] for r in kids) == ["0", "1"]
    assert {r.info.status for r in kids} == {"FINISHED"} and parent.info.status == "FINISHED"
    for kid in kids:  # artifacts went through the server into its artifact root
        assert kid.info.artifact_uri.startswith("mlflow-artifacts:")
        assert list(store.glob(f"artifacts/*/{kid.info.run_id}/artifacts/result.json"))
    logged = {a.path for a in client.list_artifacts(parent.info.run_id, "comparison")}
    assert "comparison/comparison.md" in logged
    assert not (tmp_path / "logs" / "mlflow").exists()  # nothing fell back to a local store


# ----------------------------------------------------------------------------------- launcher configs
def compose_launcher(*overrides: str):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from seqdeepipc.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", ["paths.root_dir=/cluster/project", *overrides], return_hydra_config=True)
    return OmegaConf.to_container(cfg.hydra.launcher, resolve=True), cfg


def test_slurm_launcher_follows_the_ddp_trainer():
    ddp = ["trainer=ddp", "trainer.devices=4", "trainer.num_nodes=2"]
    slurm, cfg = compose_launcher("hydra/launcher=slurm", *ddp, "hydra.launcher.partition=gpu")
    assert slurm["_target_"] == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (slurm["tasks_per_node"], slurm["gpus_per_node"], slurm["nodes"]) == (4, 4, 2)
    assert (slurm["partition"], slurm["timeout_min"], slurm["array_parallelism"]) == ("gpu", 1440, 36)
    assert slurm["submitit_folder"].startswith("/cluster/project/logs/sweeps/") and slurm[
        "submitit_folder"
    ].endswith("/.submitit/%j")
    trainer = cfg.trainer
    assert (trainer.strategy, trainer.accelerator, trainer.devices, trainer.num_nodes) == ("ddp", "gpu", 4, 2)
    default, _ = compose_launcher("hydra/launcher=slurm")  # one GPU, one task, one node
    assert (default["tasks_per_node"], default["gpus_per_node"], default["nodes"]) == (1, 1, 1)


def test_local_launcher_configs_extend_the_plugins_schemas():
    """parallel.yaml and slurm_local.yaml extend the plugins' configs (typed, no schema-matching warning)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Hydra warns when a file shadows a plugin config of the same name
        parallel, _ = compose_launcher("hydra/launcher=parallel")
        local, _ = compose_launcher("hydra/launcher=slurm_local")
    assert parallel["_target_"] == "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
    assert (parallel["n_jobs"], parallel["prefer"]) == (2, "processes")
    assert local["_target_"] == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher"
    assert (local["tasks_per_node"], local["nodes"], local["gpus_per_node"], local["timeout_min"]) == (
        1,
        1,
        1,
        60,
    )
    with pytest.raises(Exception, match="n_jobs"):  # the schema types the keys
        compose_launcher("hydra/launcher=parallel", "hydra.launcher.n_jobs=many")

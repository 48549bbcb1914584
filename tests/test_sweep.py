"""The comparison study end to end: a smoke multirun of 4 models × 3 K whose tables are built from
MLflow, a sweep with one deliberately failing job, `make sweep`'s command, and the sweep callback's parts.

The multiruns run as subprocesses (Hydra's -m cannot run twice in one process) on the tiny synthetic
dataset, one train / val / test batch per job, no checkpoints and no figures.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from seqdeepipc import compare
from seqdeepipc.config import CONF_DIR
from seqdeepipc.nets.registry import display_name, list_models
from seqdeepipc.sweeping import callback

REPO = Path(__file__).resolve().parents[1]
MODELS = tuple(list_models(study_only=True))  # the registry's study: a new study model is swept with no edit
# One batch per stage, no checkpoints, no figures, cheap statistics at the end of the sweep, and fixed task
# weights: MGN's second-order step is a third of a job's time here and has its own tests (test_weighting,
# test_train); these tests are about the sweep.
TINY = [
    "profile=smoke",
    "weighting=fixed",
    *(f"trainer.limit_{stage}_batches=1" for stage in ("train", "val", "test")),
    "logger.figures=0",
    "callbacks=none",
    "+trainer.enable_checkpointing=false",
    "hydra.callbacks.sweep.compare.n_boot=300",
    "hydra.callbacks.sweep.compare.n_perm=299",
]
# Table 3 test metrics each model's tasks allow (seg, depth, waypoints, control; blended = waypoints + PID)
EXPECTED_METRICS = {
    "seq_deepipc": {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae", "ctrl_mae_blended"},
    "deepipc": {"seg_iou", "wp_mae", "ctrl_mae", "ctrl_mae_blended"},
    "aim_mt": {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae_blended"},
    "huang": {"seg_iou", "ctrl_mae"},
}
TABLE3_KEYS = {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae", "ctrl_mae_blended"}
PARAMS = {"seq_deepipc": "12,290,648", "deepipc": "20,952,567", "aim_mt": "27,967,063", "huang": "74,953,309"}
# The failure path: one cell gets an impossible learning rate through an interpolation keyed by the
# cell; AdamW refuses it inside trainer.fit, after the job's MLflow run has started.
FAULT = ["+fault={deepipc_K2:-1.0}", "variant.lr='${oc.select:fault.${model.name}_K${seq},1.0e-4}'"]


def clean_env(**extra: str) -> dict[str, str]:
    """The test process's environment without a sweep or parent run id of its own, one compute thread per
    process (on a busy 2-core machine two OpenMP threads per job spin against each other: a 3-job smoke
    sweep took 186 s with 2 threads and 24 s with 1)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SEQDEEPIPC_")}
    threads = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return {**env, **threads, "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false", **extra}


def run(args: list[str], env: dict[str, str], log: Path, timeout: int = 1500, cwd: Path = REPO) -> int:
    """A subprocess (in the repository root by default), its output in ``log``; returns the exit code."""
    with open(log, "w") as out:
        done = subprocess.run(args, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, timeout=timeout)
    return done.returncode


def tail(log: Path, n: int = 60) -> str:
    return "\n".join(log.read_text().splitlines()[-n:])


@dataclass(frozen=True)
class Sweep:
    root: Path
    sweep_dir: Path
    uri: str
    parent: str
    sweep_id: str
    seconds: float


def smoke_sweep_once(base: Path, data_root: Path) -> Sweep:
    """The 4 models × K=1,2,3 × seed 0 smoke multirun, run once per test session (shared through ``base``)."""
    done = base / "sweep.json"
    if done.exists():
        return Sweep(
            **{
                k: Path(v) if k in ("root", "sweep_dir") else v
                for k, v in json.loads(done.read_text()).items()
            }
        )
    base.mkdir(parents=True, exist_ok=True)
    sweep_id = f"smoke-{os.getpid()}"
    grid = [f"model={','.join(MODELS)}", "seq=1,2,3", "seed=0"]
    places = [f"data.root={data_root}", f"paths.root_dir={base}", f"hydra.sweep.dir={base / 'sweep'}"]
    args = [sys.executable, "-m", "seqdeepipc.train", "-m", *grid, *places, *TINY]
    start = time.perf_counter()
    code = run(args, clean_env(SEQDEEPIPC_SWEEP_ID=sweep_id), base / "sweep.log")
    seconds = time.perf_counter() - start
    assert code == 0, tail(base / "sweep.log")
    sweep_dir = base / "sweep"
    record = Sweep(base, sweep_dir, f"sqlite:///{base}/logs/mlflow/mlflow.db",
                   (sweep_dir / "parent_run_id").read_text().strip(), sweep_id, seconds)  # fmt: skip
    done.write_text(json.dumps({k: str(v) if isinstance(v, Path) else v for k, v in record.__dict__.items()}))
    return record


@pytest.fixture(scope="session")
def smoke(tmp_path_factory, synthetic_root) -> Sweep:
    return smoke_sweep_once(tmp_path_factory.getbasetemp() / "smoke_sweep", synthetic_root)


# ------------------------------------------------------------------------------------- the smoke sweep
@pytest.mark.slow  # a whole multirun; make test-full runs it (CI's 10-minute budget)
def test_smoke_sweep_jobs_write_what_their_tasks_allow(smoke):
    jobs = sorted(p.parent.name for p in smoke.sweep_dir.glob("*/result.json"))
    assert jobs == sorted(f"{m}-K{k}-s0" for m in MODELS for k in (1, 2, 3))
    for model in MODELS:
        for k in (1, 2, 3):
            result = json.loads((smoke.sweep_dir / f"{model}-K{k}-s0" / "result.json").read_text())
            assert (result["model"], result["seq"], result["seed"]) == (model, k, 0)
            got = {m.removeprefix("test/") for m in result["metrics"] if m.startswith("test/")}
            assert got & TABLE3_KEYS == EXPECTED_METRICS[model], (model, k)
            assert (
                result["mlflow_run_id"]
                and (smoke.sweep_dir / f"{model}-K{k}-s0" / "test_frames.csv").exists()
            )


@pytest.mark.slow  # a whole multirun; make test-full runs it (CI's 10-minute budget)
def test_smoke_sweep_has_one_parent_with_twelve_children_and_the_tables(smoke):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(smoke.uri)
    parent = client.get_run(smoke.parent)
    assert parent.info.status == "FINISHED"
    assert (parent.data.tags["kind"], parent.data.tags["sweep_id"]) == ("sweep", smoke.sweep_id)
    assert parent.data.tags["comparison.missing"] == "0"
    assert compare.parse_cells(parent.data.tags[compare.CELLS_TAG]) == [
        (m, k, 0) for m in MODELS for k in (1, 2, 3)
    ]
    children = client.search_runs(
        [parent.info.experiment_id], f"tags.`mlflow.parentRunId` = '{smoke.parent}'"
    )
    assert len(children) == 12
    assert {r.info.status for r in children} == {"FINISHED"}
    assert {(r.data.params["model"], r.data.params["seq"]) for r in children} == {
        (m, str(k)) for m in MODELS for k in (1, 2, 3)
    }
    assert {r.data.tags["sweep_id"] for r in children} == {smoke.sweep_id}
    logged = {a.path.removeprefix("comparison/") for a in client.list_artifacts(smoke.parent, "comparison")}
    assert logged == set(compare.OUTPUT_FILES) | {"stats.csv"}
    assert {p.name for p in smoke.sweep_dir.iterdir() if p.is_file()} >= logged


@pytest.mark.slow  # a whole multirun; make test-full runs it (CI's 10-minute budget)
def test_smoke_sweep_tables_rebuilt_from_mlflow_by_parent_run(smoke, tmp_path):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        source = [f"parent_run={smoke.parent}", f"tracking_uri={smoke.uri}", f"out_dir={tmp_path}"]
        cfg = compose("compare", [*source, "n_boot=300", "n_perm=299"])
    compare.compare(cfg)
    md = (tmp_path / "comparison.md").read_text()
    assert (
        md == (smoke.sweep_dir / "comparison.md").read_text()
    )  # the sweep's own tables came from MLflow too
    assert "Missing" not in md
    rows = [line for line in md.splitlines() if line.startswith("| ") and "Seq Input" not in line]
    assert len(rows) == 12
    cells = {}
    model = None
    for line in rows:
        parts = [c.strip() for c in line.strip("|").split("|")]
        model = parts[0] or model
        cells[(model, parts[1].split()[0])] = parts[2:6]  # Seg IoU, Depth MAE, WP MAE, Ctrl MAE
    for name, model in [("Huang et al.", "huang"), ("AIM-MT", "aim_mt"), ("DeepIPC", "deepipc"),
                        ("Seq-DeepIPC", "seq_deepipc")]:  # fmt: skip
        for k in "123":
            dashes = [c == "–" for c in cells[(name, k)]]
            has = [key in EXPECTED_METRICS[model] for key in ("seg_iou", "depth_mae", "wp_mae", "ctrl_mae")]
            assert dashes == [not h for h in has], (name, k, cells[(name, k)])
    models = (tmp_path / "models.md").read_text()
    for model, params in PARAMS.items():
        assert f"| {display_name(model)} | {params} |" in models
    assert (tmp_path / "comparison.png").stat().st_size > 5000
    assert r"\toprule" in (tmp_path / "comparison.tex").read_text()


# --------------------------------------------------------------------------------- a failing job
@pytest.mark.slow  # a whole multirun; make test-full runs it (CI's 10-minute budget)
def test_failing_job_is_named_missing_and_marked_failed(synthetic_root, tmp_path):
    from mlflow.tracking import MlflowClient

    # from tmp_path with the default paths (root = the working directory) and sweep folder, as make runs it
    args = [
        sys.executable,
        "-m",
        "seqdeepipc.sweep",
        "model=deepipc",
        "seq=1,2",
        "seed=0",
        f"data.root={synthetic_root}",
    ]
    code = run([*args, *TINY, *FAULT], clean_env(), tmp_path / "sweep.log", cwd=tmp_path)
    log = (tmp_path / "sweep.log").read_text()
    assert code == 1, tail(tmp_path / "sweep.log")
    assert "ValueError: Invalid learning rate: -1.0" in log
    assert "seqdeepipc.sweep: a job failed (exit 1); building the tables from what finished" in log
    (sweep_dir,) = (tmp_path / "logs" / "sweeps").iterdir()
    assert re.fullmatch(r"\d{8}-\d{6}-\d+", sweep_dir.name)  # time + pid of seqdeepipc.sweep
    assert (sweep_dir / "deepipc-K1-s0" / "result.json").exists()
    assert not (sweep_dir / "deepipc-K2-s0" / "result.json").exists()
    client = MlflowClient(f"sqlite:///{tmp_path}/logs/mlflow/mlflow.db")
    parent = (sweep_dir / "parent_run_id").read_text().strip()
    runs = client.search_runs(
        [client.get_run(parent).info.experiment_id], f"tags.`mlflow.parentRunId` = '{parent}'"
    )
    status = {r.data.params["seq"]: (r.info.status, r.info.run_id) for r in runs}
    assert {k: s for k, (s, _) in status.items()} == {"1": "FINISHED", "2": "FAILED"}
    md = (sweep_dir / "comparison.md").read_text()
    assert f"**Missing (1 job did not finish):** deepipc K=2 seed=0 (run {status['2'][1]} FAILED)" in md
    assert "| DeepIPC | 1 |" in md and "|  | 2 |" not in md
    assert "| DeepIPC | 20,952,567 |" in (sweep_dir / "models.md").read_text()
    assert client.get_run(parent).info.status == "FINISHED"
    assert client.get_run(parent).data.tags["comparison.missing"] == "1"
    logged = {a.path for a in client.list_artifacts(parent, "comparison")}
    assert {"comparison/comparison.md", "comparison/models.md", "comparison/comparison.png"} <= logged


# ---------------------------------------------------------------------------------- make sweep's command
def make_dry(*args: str) -> list[str]:
    """The commands ``make -n`` prints (nothing runs)."""
    done = subprocess.run(["make", "-n", *args], cwd=REPO, capture_output=True, text=True, check=True)
    return [line.strip() for line in done.stdout.splitlines()]


def test_make_sweep_quick_composes_36_jobs():
    (line,) = [
        x for x in make_dry("sweep", "PROFILE=quick", "ARGS=trainer.max_epochs=2") if "seqdeepipc.sweep" in x
    ]
    argv = shlex.split(line)
    assert argv[:3] == [".venv/bin/python", "-m", "seqdeepipc.sweep"]
    overrides = argv[3:]
    # the Makefile's default MODELS is the registry's study, in table order
    assert overrides == [f"model={','.join(MODELS)}", "seq=1,2,3", "seed=0,1,2", "profile=quick",
                         "trainer.max_epochs=2"]  # fmt: skip
    grid = compare.grid_from_overrides(overrides)
    assert len(grid) == 36 and len(set(grid)) == 36
    fixed = [o for o in overrides if o.split("=")[0] not in ("model", "seq", "seed")]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for model in MODELS:  # one cell per model: the job config composes and resolves
            cfg = compose("train", [f"model={model}", "seq=3", "seed=2", *fixed])
            job = OmegaConf.to_container(cfg, resolve=False)
            assert cfg.model.name == model and cfg.data.seq_len == 3 and cfg.seed == 2
            assert cfg.trainer.max_epochs == 2 and cfg.trainer.limit_train_batches == 50
            assert (
                list(cfg.data.input_size) == [64, 128]
                and job["trainer"]["_target_"] == "lightning.pytorch.Trainer"
            )
    (ui,) = [x for x in make_dry("ui", "PORT=5123") if "mlflow ui" in x]
    assert f"--backend-store-uri sqlite:///{REPO}/logs/mlflow/mlflow.db --host 127.0.0.1 --port 5123" in ui


def test_make_compare_passes_the_source():
    assert any(
        x.endswith("seqdeepipc.compare sweep_dir=logs/sweeps/x")
        for x in make_dry("compare", "SWEEP=logs/sweeps/x")
    )
    assert any(x.endswith("seqdeepipc.compare parent_run=abc") for x in make_dry("compare", "PARENT=abc"))
    assert any(
        x.endswith("seqdeepipc.compare experiment=study") for x in make_dry("compare", "EXPERIMENT=study")
    )


# ------------------------------------------------------------------------------ the callback's parts
def hydra_like(launcher: str, **trainer) -> OmegaConf:
    return OmegaConf.create({"trainer": trainer, "hydra": {"launcher": {"_target_": launcher}}})


def test_ddp_inside_a_multirun_needs_slurm():
    basic = "hydra._internal.core_plugins.basic_launcher.BasicLauncher"
    slurm = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    refused = (
        r"trainer=ddp with devices=2, num_nodes=1 cannot run inside a multirun with BasicLauncher: Lightning"
    )
    with pytest.raises(SystemExit, match=refused):  # not an exception: Hydra would only warn about it
        callback.check_launcher(hydra_like(basic, strategy="ddp", devices=2, num_nodes=1))
    callback.check_launcher(hydra_like(slurm, strategy="ddp", devices=4, num_nodes=2))
    one_rank = hydra_like(basic, strategy="ddp", devices=1, num_nodes=1)
    callback.check_launcher(one_rank)  # nothing to start
    callback.check_launcher(hydra_like(basic, devices=1))


def test_sweep_ids_differ_between_processes_in_one_second(monkeypatch):
    monkeypatch.setattr(callback.time, "strftime", lambda fmt: "20260101-120000")
    monkeypatch.setattr(callback.os, "getpid", lambda: 111)
    first = callback.new_sweep_id()
    monkeypatch.setattr(callback.os, "getpid", lambda: 112)
    assert (first, callback.new_sweep_id()) == ("20260101-120000-111", "20260101-120000-112")


def test_callback_compare_options(tmp_path):
    with pytest.raises(
        ValueError, match=r"hydra.callbacks.sweep.compare: unknown option\(s\) \['n_bootstrap'\]"
    ):
        callback.SweepCallback(compare={"n_bootstrap": 5})
    made = callback.SweepCallback(compare={"n_boot": 50, "reference": None})
    assert made.compare == {"n_boot": 50}  # None = conf/compare.yaml's value
    record = callback.SweepRecord(
        tmp_path, "abc", "sqlite:///x.db", "seqdeepipc", str(tmp_path), made.compare
    )
    cfg = callback.compare_config(record, record.compare_options)
    assert (cfg.n_boot, cfg.n_perm, cfg.reference) == (50, 10000, None)  # None: the proposed model at K = 3
    assert (cfg.sweep_dir, cfg.parent_run, cfg.out_dir) == (None, "abc", str(tmp_path))  # MLflow source
    no_mlflow = callback.SweepRecord(tmp_path, None, None, None, str(tmp_path), {})
    assert callback.compare_config(no_mlflow).sweep_dir == str(tmp_path)  # logger=none: the folder

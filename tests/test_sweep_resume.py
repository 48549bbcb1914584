"""Resuming a sweep: the record a sweep leaves, the plan of what is missing, the sweeper restricted to it,
the command line of the resume, the lock against a second process, and (slow) a sweep killed mid-training
and resumed end to end.

The fast tests work on hand-made sweep folders; the slow one runs the multiruns as subprocesses on the tiny
synthetic dataset, like tests/test_sweep.py.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import open_dict

from seqdeepipc import sweep
from seqdeepipc.config import CONF_DIR
from seqdeepipc.nets import list_models
from seqdeepipc.sweeping import callback
from seqdeepipc.sweeping import resume as sweep_resume
from seqdeepipc.sweeping.resume import CellPlan, plan_resume
from test_sweep import clean_env, run, tail  # the subprocess helpers of the sweep tests

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------ the record
def composed(task: list[str], hydra: list[str], cwd: Path):
    """A train config as a multirun's callback sees it: the overrides as given (sweeps included)."""
    single = [o for o in task if "," not in o and "${" not in o]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", single, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.overrides.task = task
        cfg.hydra.overrides.hydra = hydra
        cfg.hydra.runtime.cwd = str(cwd)
    HydraConfig.instance().set_config(cfg)
    return cfg


def test_spec_records_the_request_unresolved_and_is_written_once(tmp_path):
    task = ["model=deepipc,huang", "seq=1", "seed=0,1", "+callbacks.kill.cell=${model.name}-K${seq}"]
    hydra = ["hydra.sweep.dir=/somewhere", "hydra.mode=MULTIRUN"]
    cfg = composed(task, hydra, tmp_path)
    sweep_dir = tmp_path / "sweeps" / "20260101-000000-1"
    sweep_dir.mkdir(parents=True)
    path = sweep_resume.write_spec(sweep_dir, cfg, {"n_boot": 300})
    spec = sweep_resume.read_spec(sweep_dir)
    assert spec.task_overrides == task  # the interpolation is kept for every job to resolve
    assert spec.hydra_overrides == hydra
    assert spec.grid == [("deepipc", 1, 0), ("deepipc", 1, 1), ("huang", 1, 0), ("huang", 1, 1)]
    assert (spec.sweep_id, spec.cwd, spec.base) == ("20260101-000000-1", str(tmp_path), ["seq_deepipc", 1, 0])
    assert spec.tracking_uri == f"sqlite:///{tmp_path}/logs/mlflow/mlflow.db"
    assert (spec.log_dir, spec.compare, spec.resumes) == (f"{tmp_path}/logs", {"n_boot": 300}, [])
    before = path.read_text()
    other = composed(["model=aim_mt"], [], tmp_path / "elsewhere")
    sweep_resume.write_spec(sweep_dir, other, {})
    assert path.read_text() == before  # a resume's own request does not replace the first one


@pytest.mark.parametrize(
    "edit, message",
    [
        (None, "no sweep.yaml in it (expected a sweep folder written by seqdeepipc.sweep"),
        ({"version": 7}, "field 'version' is 7, expected 1"),
        ({"task_overrides": "model=huang"}, "field 'task_overrides' should be a list, got str"),
        ({"cells": ["huang:one:0"]}, "field 'cells': expected_cells tag: expected model:K:seed items"),
    ],
)
def test_spec_errors_name_the_file_and_field(tmp_path, edit, message):
    sweep_dir = tmp_path / "s"
    sweep_dir.mkdir()
    if edit is not None:
        saved = {
            "sweep_id": "s", "cwd": "/", "task_overrides": ["model=huang"], "hydra_overrides": [],
            "base": ["huang", 3, 0], "cells": ["huang:3:0"], "log_dir": "/logs", "version": 1,
        }  # fmt: skip
        (sweep_dir / "sweep.yaml").write_text(yaml.safe_dump(saved | edit))
    with pytest.raises(SystemExit) as err:
        sweep_resume.read_spec(sweep_dir)
    assert message in str(err.value) and str(sweep_dir) in str(err.value)


# -------------------------------------------------------------------------------------------- the plan
def job_folder(sweep_dir: Path, name: str, files: dict[str, object]) -> Path:
    folder = sweep_dir / name
    for rel, content in files.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif rel.endswith(".ckpt"):
            torch.save(content, path)
        elif rel.endswith(".json"):
            path.write_text(json.dumps(content))
        else:
            path.write_text(yaml.safe_dump(content))
    return folder


def test_plan_names_what_each_cell_needs(tmp_path):
    config = lambda m, k, s: {"model": {"name": m}, "seq": k, "seed": s}  # noqa: E731
    result = lambda m, k, s, run: {"model": m, "seq": k, "seed": s, "mlflow_run_id": run}  # noqa: E731
    job_folder(
        tmp_path, "a-K1-s0", {"result.json": result("a", 1, 0, "r1"), "config.yaml": config("a", 1, 0)}
    )
    job_folder(tmp_path, "a-K1-s1", {"result.json": result("a", 1, 1, "r2")})
    job_folder(tmp_path, "a-K2-s0", {"config.yaml": config("a", 2, 0), "checkpoints/last.ckpt": {"epoch": 1}})
    job_folder(tmp_path, "a-K2-s1", {".hydra/config.yaml": config("a", 2, 1)})
    job_folder(
        tmp_path, "b-K1-s0", {"config.yaml": config("b", 1, 0), "checkpoints/last.ckpt": b"PK\x03\x04cut"}
    )
    job_folder(tmp_path, "notes", {"readme.txt": "not a job"})
    job_folder(tmp_path, ".attempts/a-K2-s1-x", {"config.yaml": config("a", 2, 1)})  # set aside: not a job
    folders = sweep_resume.cell_folders(tmp_path)
    assert sorted(folders) == [("a", 1, 0), ("a", 1, 1), ("a", 2, 0), ("a", 2, 1), ("b", 1, 0)]
    runs = {
        ("a", 1, 0): [("r1", "FINISHED")],
        ("a", 1, 1): [("r2", "RUNNING")],
        ("a", 2, 0): [("r4", "RUNNING")],
        ("a", 2, 1): [("r5", "FAILED")],
        ("b", 2, 0): [("r6", "FAILED"), ("r7", "FINISHED")],
    }
    cells = [(m, k, s) for m in "ab" for k in (1, 2) for s in (0, 1)]
    plan = {p.cell: p for p in plan_resume(cells, folders, runs)}
    assert {cell: p.action for cell, p in plan.items()} == {
        ("a", 1, 0): "keep", ("a", 1, 1): "finish", ("a", 2, 0): "resume", ("a", 2, 1): "run",
        ("b", 1, 0): "run", ("b", 1, 1): "run", ("b", 2, 0): "keep", ("b", 2, 1): "run",
    }  # fmt: skip
    assert plan[("a", 1, 1)].run_id == "r2"
    assert plan[("a", 1, 1)].why == "result.json written, run r2 RUNNING: log its artifacts, mark it FINISHED"
    resume = plan[("a", 2, 0)]
    assert (resume.ckpt, resume.epochs) == (tmp_path / "a-K2-s0" / "checkpoints" / "last.ckpt", 2)
    assert resume.why == "2 epoch(s) done, run r4 RUNNING"
    assert plan[("a", 2, 1)].why == "stopped before its first checkpoint (run r5 FAILED)"
    assert plan[("b", 1, 0)].why == "checkpoints/last.ckpt cannot be read (cut short by the kill?)"
    assert plan[("b", 1, 1)].why == "never started"
    assert plan[("b", 2, 0)].why == "run r7 FINISHED (no result.json in the sweep folder)"
    text = sweep_resume.describe(list(plan.values()), tmp_path)
    assert text.splitlines()[0].endswith(
        "(8 cells): 2 finished (kept), 1 to finish logging, 1 interrupted (resumed from last.ckpt), 4 to run"
    )
    assert "  resume a K=2 seed=0 from a-K2-s0/checkpoints/last.ckpt: 2 epoch(s) done, run r4 RUNNING" in text
    assert "a K=1 seed=0" not in text  # kept cells are only counted
    # without a store the folder alone decides
    alone = {p.cell: p.action for p in plan_resume(cells, folders, {})}
    assert (alone[("a", 1, 1)], alone[("b", 2, 0)]) == ("keep", "run")


def test_two_folders_of_one_cell_are_refused(tmp_path):
    for name in ("a-K1-s0", "a-K1-s0-again"):
        job_folder(tmp_path, name, {"config.yaml": {"model": {"name": "a"}, "seq": 1, "seed": 0}})
    with pytest.raises(SystemExit, match="folders a-K1-s0 and a-K1-s0-again are both a K=1 seed=0"):
        sweep_resume.cell_folders(tmp_path)


# ------------------------------------------------------------------------------- the sweeper, the argv
def expand(overrides: list[str]) -> list[list[str]]:
    (sweeper,) = sweep_resume.basic_sweeper_classes()[:1]
    batches = sweeper.split_arguments(OverridesParser.create().parse_overrides(overrides), None)
    return [job for batch in batches for job in batch]


def test_only_cells_launches_the_missing_jobs_with_their_checkpoint(tmp_path):
    ckpt = tmp_path / "a dir" / "it's" / "last.ckpt"  # a space and a quote survive the override grammar
    plan = [
        CellPlan(("deepipc", 1, 0), "keep", "result.json"),
        CellPlan(("deepipc", 1, 1), "resume", "1 epoch(s) done", ckpt=ckpt, epochs=1),
        CellPlan(("huang", 1, 0), "run", "never started"),
        CellPlan(("huang", 1, 1), "keep", "result.json"),
    ]
    grid = ["model=deepipc,huang", "seed=0,1", "seq=1", "ckpt_path=null"]
    assert len(expand(grid)) == 4
    with sweep_resume.only_cells(plan, ["seq_deepipc", 3, 0]):
        jobs = expand(grid)
        with pytest.raises(RuntimeError, match=r"is cell \('aim_mt', 1, 0\), not in the recorded grid"):
            expand(["model=aim_mt", "seed=0", "seq=1"])
    assert len(expand(grid)) == 4  # restored
    assert [job[:3] for job in jobs] == [
        ["model=deepipc", "seed=1", "seq=1"],
        ["model=huang", "seed=0", "seq=1"],
    ]
    assert jobs[1][-1] == "ckpt_path=null"
    (ckpt_override,) = [o for o in jobs[0] if o.startswith("ckpt_path=")]  # the recorded one is replaced
    assert OverridesParser.create().parse_override(ckpt_override).value() == str(ckpt)


def spec_of(**fields) -> sweep_resume.SweepSpec:
    base = dict(
        sweep_id="s", cwd="/", task_overrides=["model=huang", "seed=0,1"], base=["huang", 3, 0],
        cells=["huang:3:0", "huang:3:1"], tracking_uri=None, experiment=None, log_dir="/logs",
        hydra_overrides=["hydra.sweep.dir=/old/place", "hydra/launcher=parallel", "hydra.launcher.n_jobs=2",
                         "hydra.mode=MULTIRUN", "hydra.callbacks.sweep.compare.n_boot=300"],
    )  # fmt: skip
    return sweep_resume.SweepSpec(**(base | fields))


def test_resume_argv_replays_the_request_in_its_folder(tmp_path):
    argv = sweep_resume.resume_argv(spec_of(), [], tmp_path / "my sweep")
    assert argv == [
        "model=huang", "seed=0,1", "hydra/launcher=parallel", "hydra.launcher.n_jobs=2",
        "hydra.callbacks.sweep.compare.n_boot=300", f"hydra.sweep.dir='{tmp_path}/my sweep'",
    ]  # fmt: skip
    # another launcher replaces the recorded one and its options
    argv = sweep_resume.resume_argv(
        spec_of(), ["hydra/launcher=gpus", "hydra.callbacks.gpus.gpus=2"], tmp_path
    )
    assert argv == [
        "model=huang", "seed=0,1", "hydra.callbacks.sweep.compare.n_boot=300", "hydra/launcher=gpus",
        "hydra.callbacks.gpus.gpus=2", f"hydra.sweep.dir={tmp_path}",
    ]  # fmt: skip
    with pytest.raises(SystemExit, match=r"'trainer.max_epochs=5' would change the training of a sweep half"):
        sweep_resume.resume_argv(spec_of(), ["trainer.max_epochs=5"], tmp_path)


def test_sweep_command_line_options(tmp_path):
    assert sweep.split_args(["resume=logs/sweeps/x", "hydra/launcher=gpus", "jobs_per_gpu=3", "gpus=2"]) == (
        "logs/sweeps/x",
        ["hydra/launcher=gpus", "hydra.callbacks.gpus.jobs_per_gpu=3", "hydra.callbacks.gpus.gpus=2"],
    )
    assert sweep.split_args(["model=huang"]) == (None, ["model=huang"])
    with pytest.raises(SystemExit, match="resume= takes one sweep folder, got 'resume='"):
        sweep.split_args(["resume="])
    with pytest.raises(
        SystemExit, match=r"jobs_per_gpu=3: option\(s\) of hydra/launcher=gpus, which is not selected; add"
    ):
        sweep.check_gpu_options(["model=huang", "hydra.callbacks.gpus.jobs_per_gpu=3"])
    sweep.check_gpu_options(["hydra/launcher=gpus", "hydra.callbacks.gpus.jobs_per_gpu=3"])


def test_one_process_per_sweep_folder(tmp_path):
    fd = callback.lock_sweep(tmp_path)
    try:
        with pytest.raises(SystemExit, match=rf"{tmp_path} is in use by pid {os.getpid()} on "):
            callback.lock_sweep(tmp_path)
    finally:
        os.close(fd)
    os.close(callback.lock_sweep(tmp_path))  # free again once released


def make_dry(*args: str) -> list[str]:
    done = subprocess.run(["make", "-n", *args], cwd=REPO, capture_output=True, text=True, check=True)
    return [shlex.split(line) for line in done.stdout.splitlines() if "seqdeepipc.sweep" in line]


def test_make_sweep_resume_and_launcher():
    # MODELS given: the Makefile's default (python -m seqdeepipc.nets, seconds of imports for each make) is
    # tested by tests/test_sweep.py::test_make_sweep_quick_composes_36_jobs; here the launcher and the resume
    study = ",".join(list_models(study_only=True))
    (argv,) = make_dry("sweep", "RESUME=logs/sweeps/20260101-000000-1")
    assert argv == [".venv/bin/python", "-m", "seqdeepipc.sweep", "resume=logs/sweeps/20260101-000000-1"]
    (argv,) = make_dry(
        "sweep", f"MODELS={study}", "PROFILE=quick", "LAUNCHER=gpus", "JOBS_PER_GPU=3", "GPUS=2"
    )
    assert argv[3:] == [f"model={study}", "seq=1,2,3", "seed=0,1,2", "profile=quick", "hydra/launcher=gpus",
                        "jobs_per_gpu=3", "gpus=2"]  # fmt: skip
    (argv,) = make_dry("sweep", "RESUME=logs/sweeps/x", "LAUNCHER=gpus")
    assert argv[3:] == ["resume=logs/sweeps/x", "hydra/launcher=gpus"]
    # the study's resume passes neither its grid (not even MODELS given) nor its overrides again (the resume
    # refuses them), only the launcher: two local jobs for STUDY=cpu, the GPU slots for STUDY=gpu
    (argv,) = make_dry("study", f"MODELS={study}", "RESUME=logs/sweeps/x")
    assert argv[3:] == ["resume=logs/sweeps/x", "hydra/launcher=parallel"]
    (argv,) = make_dry("study", "STUDY=gpu", "RESUME=logs/sweeps/x")
    assert argv[3:] == ["resume=logs/sweeps/x", "hydra/launcher=gpus"]


def test_make_study_cpu_is_the_family_and_its_blind_net_with_the_stage_encoders():
    """STUDY=cpu: cheapest model first, K = 1 and 3, 3 seeds, two jobs at a time, the fixes and the stage's
    encoders; MODELS= on the command line picks the models (and so the encoders pretrained first)."""
    lines = subprocess.run(["make", "-n", "study"], cwd=REPO, capture_output=True, text=True, check=True)
    (argv,) = make_dry("study")
    assert argv[3:] == ["model=blind,seq_deepipc,deepipc", "seq=1,3", "seed=0,1,2", "profile=quick",
                        f"data.root={REPO / 'data' / 'study'}", "hydra/launcher=parallel",
                        "model.net.control_activation=sigmoid", "model.net.route_point_scale=10",
                        "encoders=stage"]  # fmt: skip
    assert 'PRETRAIN_MODELS="seq_deepipc deepipc"' in lines.stdout and "OMP_NUM_THREADS=1 " in lines.stdout
    (argv,) = make_dry("study", "MODELS=deepipc")
    assert argv[3] == "model=deepipc"
    # STUDY=gpu: the 4 study models and the blind net at every K, the paper's nets, encoders pretrained on CUDA
    study = ",".join(list_models(study_only=True))
    lines = subprocess.run(["make", "-n", "study", "STUDY=gpu", f"MODELS=blind,{study}"], cwd=REPO,
                           capture_output=True, text=True, check=True)  # fmt: skip
    (argv,) = make_dry("study", "STUDY=gpu", f"MODELS=blind,{study}")
    assert argv[3:] == [f"model=blind,{study}", "seq=1,2,3", "seed=0,1,2", "profile=quick",
                        f"data.root={REPO / 'data' / 'study'}", "hydra/launcher=gpus", "encoders=stage"]  # fmt: skip
    assert "pretrain.keep_existing=true device=cuda" in lines.stdout and "OMP_NUM_THREADS" not in lines.stdout
    # the equal-frames cells: K = 1 for 10 x 7 / 5 epochs, the labelled frames of a K = 3 clip batch of 5
    (argv,) = make_dry("study-equal-frames")
    assert (
        argv[3:6] == ["model=blind,seq_deepipc", "seq=1", "seed=0,1,2"]
        and argv[-1] == "trainer.max_epochs=14"
    )
    assert "encoders=stage" in argv and "model.net.route_point_scale=10" in argv


@pytest.mark.slow  # a compare run on a built sweep; the plan logic is tested fast above
def test_resume_with_nothing_missing_only_rebuilds_the_tables(tmp_path):
    origin, sweep_dir = tmp_path / "origin", tmp_path / "origin" / "logs" / "sweeps" / "s1"
    task = ["model=deepipc", "seq=1", "seed=0,1", "logger=none", "data.root=data/nowhere"]  # relative root
    spec = spec_of(sweep_id="s1", cwd=str(origin), task_overrides=task, base=["seq_deepipc", 3, 0],
                   cells=["deepipc:1:0", "deepipc:1:1"], hydra_overrides=["hydra.mode=MULTIRUN"],
                   log_dir=str(origin / "logs"))  # fmt: skip
    sweep_dir.mkdir(parents=True)
    sweep_resume.save_spec(sweep_dir / "sweep.yaml", spec)
    for seed, wp in ((0, 1.0), (1, 2.0)):
        record = {"model": "deepipc", "seq": 1, "seed": seed, "variant": "paper", "n_params": 20952567,
                  "state_dict_bytes": 84000000, "tasks": ["seg", "waypoints", "control"], "mlflow_run_id": None,
                  "metrics": {"test/wp_mae": wp, "test/seg_iou": 0.5}}  # fmt: skip
        job_folder(sweep_dir, f"deepipc-K1-s{seed}", {"result.json": record})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    args = [sys.executable, "-m", "seqdeepipc.sweep", f"resume={sweep_dir}",
            "hydra.callbacks.sweep.compare.n_boot=100"]  # fmt: skip
    code = run(args, clean_env(), tmp_path / "resume.log", timeout=300, cwd=elsewhere)
    log = (tmp_path / "resume.log").read_text()
    assert code == 0, tail(tmp_path / "resume.log")
    assert (
        "(2 cells): 2 finished (kept), 0 to finish logging, 0 interrupted (resumed from last.ckpt), 0 to run"
        in log
    )
    assert "Launching" not in log  # no job at all
    md = (sweep_dir / "comparison.md").read_text()
    assert "| DeepIPC | 1 | **0.500 ± 0.000** | – | **1.500 ± 0.707** |" in md  # both seeds, from the folder
    saved = sweep_resume.read_spec(sweep_dir)
    assert saved.task_overrides == task  # the record is the first request, not the resume's
    assert [{k: v for k, v in r.items() if k != "at"} for r in saved.resumes] == [
        {"keep": 2, "finish": 0, "resume": 0, "run": 0}
    ]
    assert not (elsewhere / "logs").exists()  # the multirun ran where the sweep was started


# ------------------------------------------------------------------------- killed mid-training, resumed

KILLED = "seq_deepipc-K1-s1"
# 3 epochs of 2 batches: last.ckpt is written after epoch 1's validation (step 2); the kill at step 3 is in
# epoch 2, so the resumed job must run epochs 2 and 3 from it.
CELL_ARGS = [
    "model=seq_deepipc", "seq=1", "profile=smoke", "weighting=fixed", "trainer.max_epochs=3",
    "trainer.limit_val_batches=1", "trainer.limit_test_batches=1", "logger.figures=0",
]  # fmt: skip
KILL = ["+callbacks.kill._target_=helpers.sweep_kill.ExitAtStep", "+callbacks.kill.cell=${model.name}-K${seq}-s${seed}",
        "+callbacks.kill.step=3"]  # fmt: skip
STATS = ["hydra.callbacks.sweep.compare.n_boot=300", "hydra.callbacks.sweep.compare.n_perm=299"]


@pytest.mark.slow  # 3 + 2 + 1 smoke trainings with checkpoints: about 2 min on 2 idle cores
def test_killed_sweep_resumes_what_is_missing(synthetic_root, tmp_path):
    from mlflow.tracking import MlflowClient

    from helpers.sweep_kill import ARM_ENV, EXIT_CODE

    tests = str(Path(__file__).parent)
    args = [sys.executable, "-m", "seqdeepipc.sweep", "seed=0,1,2", f"data.root={synthetic_root}"]
    code = run([*args, *CELL_ARGS, *KILL, *STATS], clean_env(PYTHONPATH=tests, **{ARM_ENV: KILLED}),
               tmp_path / "first.log", cwd=tmp_path)  # fmt: skip
    assert code == EXIT_CODE, tail(tmp_path / "first.log")
    (sweep_dir,) = (tmp_path / "logs" / "sweeps").iterdir()
    parent = (sweep_dir / "parent_run_id").read_text().strip()
    assert (sweep_dir / "seq_deepipc-K1-s0" / "result.json").exists()
    assert (sweep_dir / KILLED / "checkpoints" / "last.ckpt").exists()
    assert (
        not (sweep_dir / KILLED / "result.json").exists() and not (sweep_dir / "seq_deepipc-K1-s2").exists()
    )
    kept = sweep_dir / "seq_deepipc-K1-s0" / "result.json"
    kept_before = (kept.stat().st_mtime_ns, kept.read_text())
    killed_ckpt = torch.load(sweep_dir / KILLED / "checkpoints" / "last.ckpt", map_location="cpu",
                             weights_only=False)  # fmt: skip
    killed_run = killed_ckpt["seqdeepipc"]["mlflow_run_id"]
    assert (killed_ckpt["epoch"], killed_ckpt["global_step"]) == (0, 2)

    # from another folder: the record says where the sweep ran
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    resume = [sys.executable, "-m", "seqdeepipc.sweep", f"resume={sweep_dir}"]
    code = run(resume, clean_env(PYTHONPATH=tests), tmp_path / "resume.log", cwd=elsewhere)
    log = (tmp_path / "resume.log").read_text()
    assert code == 0, tail(tmp_path / "resume.log")
    assert (
        f"resuming {sweep_dir} (3 cells): 1 finished (kept), 0 to finish logging, 1 interrupted (resumed from "
        "last.ckpt), 1 to run" in log
    )
    assert (
        f"  resume seq_deepipc K=1 seed=1 from {KILLED}/checkpoints/last.ckpt: 1 epoch(s) done, run " in log
    )
    assert "Launching 2 jobs locally" in log
    assert (
        f"Restoring states from the checkpoint path at {sweep_dir / KILLED / 'checkpoints' / 'last.ckpt'}"
        in log
    )
    assert (kept.stat().st_mtime_ns, kept.read_text()) == kept_before  # not run again
    assert not (elsewhere / "logs").exists()

    client = MlflowClient(f"sqlite:///{tmp_path}/logs/mlflow/mlflow.db")
    children = client.search_runs(
        [client.get_run(parent).info.experiment_id], f"tags.`mlflow.parentRunId` = '{parent}'"
    )
    assert sorted(r.data.params["seed"] for r in children) == ["0", "1", "2"]  # one run per cell
    assert {r.info.status for r in children} == {"FINISHED"}
    assert client.get_run(parent).info.status == "FINISHED"
    resumed = json.loads((sweep_dir / KILLED / "result.json").read_text())
    assert resumed["mlflow_run_id"] == killed_run  # the same run went on
    epochs = client.get_metric_history(killed_run, "val/total")
    assert len(epochs) == 3  # epoch 1 before the kill, 2 and 3 after: none repeated
    last = torch.load(
        sweep_dir / KILLED / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    assert (last["epoch"], last["global_step"]) == (2, 6)

    md = (sweep_dir / "comparison.md").read_text()
    assert "Missing" not in md
    with open(sweep_dir / "comparison.csv", newline="") as f:
        (row,) = csv.DictReader(f)  # one row, Seq-DeepIPC K=1, over the 3 seeds
    assert (row["model"], row["seq"], row["seeds"], row["wp_mae_n"]) == ("seq_deepipc", "1", "0 1 2", "3")

    # the uninterrupted run of the killed cell, out of any sweep: the same final metrics
    reference = tmp_path / "reference"
    one = [sys.executable, "-m", "seqdeepipc.train", "seed=1", f"data.root={synthetic_root}", *CELL_ARGS,
           "logger=none", f"hydra.run.dir={reference}"]  # fmt: skip
    assert run(one, clean_env(), tmp_path / "reference.log") == 0, tail(tmp_path / "reference.log")
    expected = json.loads((reference / "result.json").read_text())["metrics"]
    tests_metrics = {k: v for k, v in expected.items() if k.startswith("test/")}
    assert len(tests_metrics) >= 5
    for key, value in tests_metrics.items():
        got = resumed["metrics"][key]
        assert got == value or (math.isnan(got) and math.isnan(value)), (key, got, value)

"""Resuming a sweep: ``python -m seqdeepipc.sweep resume=logs/sweeps/<id>`` runs only what is missing.

A sweep records what it was asked in ``<sweep dir>/sweep.yaml`` when it starts (:func:`write_spec`: the
task and Hydra overrides, the working directory, the grid of cells, the store), so the folder alone
is enough to resume it. Resuming plans every cell (model, K, seed; one variant per sweep):

- ``keep``: its ``result.json`` is there (its MLflow run FINISHED), or, without one in the folder, the
  parent run has a FINISHED child for the cell. It is not run again.
- ``finish``: ``result.json`` is there but its MLflow run is not FINISHED (killed while uploading its
  artifacts): the artifacts are logged and the run is marked FINISHED, nothing is trained.
- ``resume``: the cell's folder has ``checkpoints/last.ckpt`` (an interrupted job): the job runs again
  with ``ckpt_path=<that file>``, in the same folder and (train.py reads the run id from the checkpoint)
  the same MLflow run under the same parent.
- ``run``: nothing usable (never started, or stopped before its first checkpoint): a fresh job; an old
  folder is moved to ``<sweep dir>/.attempts/`` first.

The multirun is then the original one (same overrides, same sweep folder, sweep id and parent run) with
Hydra's basic sweeper restricted to the cells to run (:func:`only_cells`), and the tables are rebuilt at
the end from every cell.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf

from seqdeepipc.compare.cells import Cell, format_cells, grid_from_overrides, parse_cells

SPEC_FILE = "sweep.yaml"
SPEC_VERSION = 1
ATTEMPTS_DIR = ".attempts"
LAST_CKPT = Path("checkpoints") / "last.ckpt"
ROOT_ENV = "SEQDEEPIPC_ROOT"
# Hydra overrides a resume sets itself: the folder (where the resume was pointed) and the mode (-m).
OWN_HYDRA_KEYS = ("hydra.sweep.dir", "hydra.mode")


# -------------------------------------------------------------------------------------- what was asked
@dataclass
class SweepSpec:
    """``sweep.yaml``: everything a resume needs, written once when the sweep starts."""

    sweep_id: str
    cwd: str  # the launching process's working directory (relative data roots, ${hydra:runtime.cwd})
    task_overrides: list[str]
    hydra_overrides: list[str]
    base: list  # the (model, K, seed) of an axis that is not swept
    cells: list[str]  # model:K:seed, the grid
    log_dir: str
    tracking_uri: str | None = None  # None: logger=none, the tables come from the folder
    experiment: str | None = None
    compare: dict = field(default_factory=dict)  # the callback's table options
    root_env: str | None = None  # $SEQDEEPIPC_ROOT when the sweep started
    created: str = ""
    version: int = SPEC_VERSION
    resumes: list[dict] = field(default_factory=list)

    @property
    def grid(self) -> list[Cell]:
        return parse_cells(",".join(self.cells))


def write_spec(sweep_dir: Path, config: DictConfig, compare: dict) -> Path:
    """Record the sweep's request in ``<sweep_dir>/sweep.yaml`` (kept as it is when it exists: a resume
    must not replace what the sweep was first asked)."""
    path = Path(sweep_dir) / SPEC_FILE
    if path.exists():
        return path
    # resolve=False: an override may hold an interpolation (``+x=${model.name}``) meant for each job
    task = [str(o) for o in OmegaConf.to_container(config.hydra.overrides.task, resolve=False)]
    hydra = [str(o) for o in OmegaConf.to_container(config.hydra.overrides.hydra, resolve=False)]
    base = [str(config.model.name), int(config.seq), int(config.seed)]
    uri = config.logger.get("tracking_uri")
    spec = SweepSpec(
        sweep_id=Path(sweep_dir).name,
        cwd=str(config.hydra.runtime.cwd),
        task_overrides=task,
        hydra_overrides=hydra,
        base=base,
        cells=format_cells(grid_from_overrides(task, tuple(base))).split(","),
        tracking_uri=str(uri) if uri else None,
        experiment=config.logger.get("experiment_name"),
        log_dir=str(config.paths.log_dir),
        compare=dict(compare),
        root_env=os.environ.get(ROOT_ENV),
        created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    save_spec(path, spec)
    return path


def save_spec(path: Path, spec: SweepSpec) -> None:
    tmp = path.with_suffix(".yaml.tmp")  # never a half-written record
    tmp.write_text(yaml.safe_dump(asdict(spec), sort_keys=False, width=120))
    os.replace(tmp, path)


def read_spec(sweep_dir: Path) -> SweepSpec:
    """``<sweep_dir>/sweep.yaml``, checked field by field."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / SPEC_FILE
    if not sweep_dir.is_dir():
        raise SystemExit(f"resume={sweep_dir}: no such folder")
    if not path.is_file():
        raise SystemExit(
            f"resume={sweep_dir}: no {SPEC_FILE} in it (expected a sweep folder written by seqdeepipc.sweep; "
            "sweeps started before resume existed cannot be resumed this way, see docs/sweeps.md)"
        )
    try:
        saved = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SystemExit(f"{path}: not valid YAML ({err})") from None
    if not isinstance(saved, dict):
        raise SystemExit(f"{path}: expected a mapping of the sweep's fields, got {type(saved).__name__}")
    if saved.get("version") != SPEC_VERSION:
        raise SystemExit(f"{path}: field 'version' is {saved.get('version')!r}, expected {SPEC_VERSION}")
    expected = {
        "sweep_id": str, "cwd": str, "task_overrides": list, "hydra_overrides": list, "base": list,
        "cells": list, "log_dir": str,
    }  # fmt: skip
    for name, kind in expected.items():
        if not isinstance(saved.get(name), kind):
            got = type(saved.get(name)).__name__ if name in saved else "nothing"
            raise SystemExit(f"{path}: field {name!r} should be a {kind.__name__}, got {got}")
    known = {f for f in SweepSpec.__dataclass_fields__}
    spec = SweepSpec(**{k: v for k, v in saved.items() if k in known})
    try:
        spec.grid  # noqa: B018 (parse the cells now, not when the plan needs them)
    except ValueError as err:
        raise SystemExit(f"{path}: field 'cells': {err}") from None
    return spec


# ------------------------------------------------------------------------------------- the cells' state
def cell_of_folder(folder: Path) -> Cell | None:
    """The (model, K, seed) a job folder belongs to: from its result.json, else the config train.py
    wrote, else the one Hydra wrote before the job started; None for a folder that is not a job's."""
    for name in ("result.json", "config.yaml", ".hydra/config.yaml"):
        path = folder / name
        if not path.is_file():
            continue
        try:
            saved = (
                json.loads(path.read_text()) if name.endswith(".json") else yaml.safe_load(path.read_text())
            )
            model = saved["model"] if name.endswith(".json") else saved["model"]["name"]
            return str(model), int(saved["seq"]), int(saved["seed"])
        except (ValueError, KeyError, TypeError, yaml.YAMLError):
            continue  # a file cut short by the kill: try the next one
    return None


def cell_folders(sweep_dir: Path) -> dict[Cell, Path]:
    """Every job folder of a sweep by cell; two folders of one cell are an error (which one to resume?)."""
    found: dict[Cell, Path] = {}
    for folder in sorted(p for p in Path(sweep_dir).iterdir() if p.is_dir() and not p.name.startswith(".")):
        cell = cell_of_folder(folder)
        if cell is None:
            continue
        if cell in found:
            raise SystemExit(
                f"resume={sweep_dir}: folders {found[cell].name} and {folder.name} are both "
                f"{cell[0]} K={cell[1]} seed={cell[2]}; move one away"
            )
        found[cell] = folder
    return found


def checkpoint_epochs(path: Path) -> int | None:
    """Epochs a ``last.ckpt`` holds (it is written after each validation, before the epoch counter moves
    on, so its ``epoch`` is the last finished one); None when the file cannot be read."""
    import torch

    try:
        ckpt = torch.load(path, map_location="cpu", mmap=True, weights_only=False)
    except Exception:  # a file cut short by the kill: the job will say what is wrong with it
        return None
    return int(ckpt.get("epoch", -1)) + 1


@dataclass(frozen=True)
class CellPlan:
    cell: Cell
    action: str  # keep | finish | resume | run
    why: str
    folder: Path | None = None
    ckpt: Path | None = None
    epochs: int | None = None  # epochs done in ckpt
    run_id: str | None = None


def plan_resume(
    cells: Sequence[Cell],
    folders: dict[Cell, Path],
    runs: dict[Cell, list[tuple[str, str]]],
    epochs_of: Callable[[Path], int | None] = checkpoint_epochs,
) -> list[CellPlan]:
    """What to do with every cell of the grid, in grid order.

    ``runs`` are the MLflow children of the sweep's parent by cell, oldest first, as (run id, status);
    empty without a tracking store.
    """
    status_of = {run_id: status for cell_runs in runs.values() for run_id, status in cell_runs}
    plan = []
    for cell in cells:
        folder = folders.get(cell)
        cell_runs = runs.get(cell, [])
        result = folder / "result.json" if folder is not None else None
        if result is not None and result.is_file():
            run_id = _run_of_result(result)
            status = status_of.get(run_id) if run_id else None
            if status is not None and status != "FINISHED":
                why = f"result.json written, run {run_id} {status}: log its artifacts, mark it FINISHED"
                plan.append(CellPlan(cell, "finish", why, folder, run_id=run_id))
            else:
                plan.append(CellPlan(cell, "keep", "result.json", folder, run_id=run_id))
            continue
        finished = [run_id for run_id, status in cell_runs if status == "FINISHED"]
        if finished:
            why = f"run {finished[-1]} FINISHED (no result.json in the sweep folder)"
            plan.append(CellPlan(cell, "keep", why, folder, run_id=finished[-1]))
            continue
        last_run = cell_runs[-1] if cell_runs else None
        ckpt = folder / LAST_CKPT if folder is not None else None
        run = f"run {last_run[0]} {last_run[1]}" if last_run else ""
        epochs = epochs_of(ckpt) if ckpt is not None and ckpt.is_file() else None
        if epochs is not None:
            why = f"{epochs} epoch(s) done" + (f", {run}" if run else "")
            plan.append(CellPlan(cell, "resume", why, folder, ckpt, epochs))
            continue
        if ckpt is not None and ckpt.is_file():
            why = f"{LAST_CKPT} cannot be read (cut short by the kill?)"
        elif folder is None and last_run is None:
            why = "never started"
        else:
            why = "stopped before its first checkpoint"
        plan.append(CellPlan(cell, "run", why + (f" ({run})" if run and folder is not None else ""), folder))
    return plan


def _run_of_result(path: Path) -> str | None:
    try:
        return json.loads(path.read_text()).get("mlflow_run_id")
    except (ValueError, AttributeError):
        return None


def describe(plan: Sequence[CellPlan], sweep_dir: Path) -> str:
    """The plan as a person reads it: counts, then one line per cell that is not kept."""
    counts = {a: sum(p.action == a for p in plan) for a in ("keep", "finish", "resume", "run")}
    head = (
        f"seqdeepipc.sweep: resuming {sweep_dir} ({len(plan)} cells): {counts['keep']} finished (kept), "
        f"{counts['finish']} to finish logging, {counts['resume']} interrupted (resumed from last.ckpt), "
        f"{counts['run']} to run"
    )
    lines = [head]
    for p in plan:
        name = f"{p.cell[0]} K={p.cell[1]} seed={p.cell[2]}"
        if p.action == "resume":
            lines.append(f"  resume {name} from {p.ckpt.relative_to(sweep_dir)}: {p.why}")
        elif p.action != "keep":
            lines.append(f"  {p.action:<6} {name}: {p.why}")
    return "\n".join(lines)


def mlflow_runs(tracking_uri: str | None, parent_run: str | None) -> dict[Cell, list[tuple[str, str]]]:
    """The sweep's child runs by cell as (run id, status), oldest first; none without a store or parent."""
    if not tracking_uri or not parent_run:
        return {}
    from seqdeepipc.compare.collect import child_runs

    try:
        by_cell = child_runs(tracking_uri, parent_run)
    except Exception as err:  # the parent is gone from the store: the folder alone decides
        print(f"seqdeepipc.sweep: parent run {parent_run} not readable in {tracking_uri} ({err}); "
              "planning from the sweep folder alone")  # fmt: skip
        return {}
    return {cell: [(r.info.run_id, r.info.status) for r in runs] for cell, runs in by_cell.items()}


# ------------------------------------------------------------------------------------ acting on a plan
def finish_logging(tracking_uri: str, plan: CellPlan) -> None:
    """Log what train.py logs after result.json (files, figures, the best checkpoint); mark FINISHED."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    folder = plan.folder
    for name in ("config.yaml", "result.json", "test_frames.csv"):
        if (folder / name).is_file():
            client.log_artifact(plan.run_id, str(folder / name))
    for figure in sorted((folder / "figures").glob("*.png")):
        client.log_artifact(plan.run_id, str(figure), "figures")
    best = sorted((folder / "checkpoints").glob("best*.ckpt"), key=lambda p: p.stat().st_mtime)
    if best:
        client.log_artifact(plan.run_id, str(best[-1]), "checkpoints")
    client.set_terminated(plan.run_id, "FINISHED")


def set_aside(folder: Path, sweep_dir: Path) -> Path:
    """Move a failed attempt's folder out of the sweep's job folders (kept for its logs)."""
    target = Path(sweep_dir) / ATTEMPTS_DIR / f"{folder.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    target.parent.mkdir(exist_ok=True)
    n = 1
    while target.exists():
        target = target.with_name(f"{target.name.rsplit('.', 1)[0]}.{n}")
        n += 1
    shutil.move(str(folder), str(target))
    return target


def override_value(text: str) -> str:
    """``text`` as a Hydra override value: bare when the grammar allows it, else single-quoted."""
    if re.fullmatch(r"[\w/.\-+@:]+", text):
        return text
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _key(parsed) -> str:
    return f"{parsed.key_or_group}@{parsed.package}" if parsed.package else parsed.key_or_group


def resume_argv(spec: SweepSpec, extra: Sequence[str], sweep_dir: Path) -> list[str]:
    """The multirun's command line: the recorded overrides, the hydra ones of ``extra`` in place of
    recorded ones with the same key, and the sweep folder itself."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    extras = parser.parse_overrides(list(extra))
    for parsed in extras:
        if not (parsed.key_or_group.startswith("hydra.") or parsed.key_or_group.startswith("hydra/")):
            raise SystemExit(
                f"resume: {parsed.input_line!r} would change the training of a sweep half done; a resume "
                f"takes the overrides recorded in {Path(sweep_dir) / SPEC_FILE} and only hydra overrides "
                "beside them (e.g. hydra/launcher=gpus, hydra.launcher.n_jobs=4)"
            )
    replaced = {_key(p) for p in extras} | set(OWN_HYDRA_KEYS)
    new_launcher = "hydra/launcher" in replaced  # the recorded launcher's options go with it

    def kept(parsed) -> bool:
        key = _key(parsed)
        return key not in replaced and not (new_launcher and key.startswith("hydra.launcher."))

    pairs = zip(spec.hydra_overrides, parser.parse_overrides(spec.hydra_overrides))
    recorded = [line for line, parsed in pairs if kept(parsed)]
    folder = override_value(str(Path(sweep_dir).resolve()))
    return [*spec.task_overrides, *recorded, *[p.input_line for p in extras], f"hydra.sweep.dir={folder}"]


@contextmanager
def only_cells(plan: Sequence[CellPlan], base: Sequence) -> Iterator[None]:
    """Hydra's basic sweeper, for the duration, launches only the plan's ``resume`` and ``run`` cells,
    the resumed ones with ``ckpt_path=<their last.ckpt>``.

    The sweeper expands the recorded grid as it did the first time; the jobs of cells that are kept are
    dropped from its batches before any launcher sees them. A job of a cell the plan does not know (the
    grid changed under the record) is an error.
    """
    todo = {p.cell: p for p in plan if p.action in ("resume", "run")}
    known = {p.cell for p in plan}
    classes = basic_sweeper_classes()
    saved = [cls.__dict__["split_arguments"] for cls in classes]
    expand = saved[0].__func__

    def split_arguments(overrides, max_batch_size):
        batches = []
        for batch in expand(overrides, max_batch_size):
            kept = []
            for job in batch:
                (cell,) = grid_from_overrides(job, tuple(base))
                if cell not in known:
                    raise RuntimeError(f"resume: job {job} is cell {cell}, not in the recorded grid")
                step = todo.get(cell)
                if step is None:
                    continue
                if step.action == "resume":
                    job = [o for o in job if o.split("=", 1)[0] != "ckpt_path"]
                    job.append(f"ckpt_path={override_value(str(step.ckpt))}")
                kept.append(job)
            if kept:
                batches.append(kept)
        return batches

    for cls in classes:
        cls.split_arguments = staticmethod(split_arguments)
    try:
        yield
    finally:
        for cls, original in zip(classes, saved):
            cls.split_arguments = original


def basic_sweeper_classes() -> list[type]:
    """Hydra's basic sweeper class as its plugin registry holds it (the registry's scan re-executes the
    plugin modules, so it can be another class object than an import of the module gives), and that one."""
    from hydra.core.plugins import Plugins

    module = "hydra._internal.core_plugins.basic_sweeper"
    registered = Plugins.instance().class_name_to_class.get(f"{module}.BasicSweeper")
    imported = importlib.import_module(module).BasicSweeper
    return [registered, imported] if registered not in (None, imported) else [imported]


@dataclass
class Resume:
    """A prepared resume: the multirun's arguments and where and with what environment it runs."""

    sweep_dir: Path
    spec: SweepSpec
    plan: list[CellPlan]
    argv: list[str]
    env: dict[str, str | None]
    parent_run: str | None


def prepare(sweep_dir: str | Path, extra: Sequence[str]) -> Resume:
    """Read the record, plan every cell, finish the half-logged ones, set failed attempts aside."""
    sweep_dir = Path(sweep_dir).resolve()
    spec = read_spec(sweep_dir)
    for line in spec.hydra_overrides:
        if line.split("=", 1)[0] == "hydra/sweeper" and line.split("=", 1)[1] != "basic":
            raise SystemExit(
                f"resume: the sweep used {line}; resume re-expands the grid of the basic sweeper only"
            )
    parent_file = sweep_dir / "parent_run_id"
    parent = parent_file.read_text().strip() if parent_file.is_file() else None
    runs = mlflow_runs(spec.tracking_uri, parent)
    plan = plan_resume(spec.grid, cell_folders(sweep_dir), runs)
    argv = resume_argv(spec, extra, sweep_dir)
    print(describe(plan, sweep_dir), flush=True)
    for step in plan:
        if step.action == "finish":
            finish_logging(spec.tracking_uri, step)
        elif step.action == "run" and step.folder is not None:
            moved = set_aside(step.folder, sweep_dir)
            print(f"seqdeepipc.sweep: moved the earlier attempt of {step.folder.name} to {moved}", flush=True)
    # None unsets: a root or parent in this shell that the sweep did not have must not leak into it
    env = {"SEQDEEPIPC_SWEEP_ID": spec.sweep_id, "SEQDEEPIPC_PARENT_RUN_ID": parent, ROOT_ENV: spec.root_env}
    counts = {a: sum(p.action == a for p in plan) for a in ("keep", "finish", "resume", "run")}
    spec.resumes.append({"at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **counts})
    save_spec(sweep_dir / SPEC_FILE, spec)
    if parent and spec.tracking_uri:
        from mlflow.tracking import MlflowClient

        MlflowClient(spec.tracking_uri).update_run(parent, status="RUNNING")  # FINISHED again with the tables
    return Resume(sweep_dir, spec, plan, argv, env, parent)

"""What a comparison is built from: a sweep folder (every job's ``result.json`` and ``test_frames.csv``) or
MLflow runs (a sweep's children or an experiment's runs, with their artifacts), and the cells missing."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from seqdeepipc.compare.cells import AXES, CELLS_TAG, Cell, expected_grid, missing_cells, parse_cells
from seqdeepipc.errors import InputError

FRAME_CSV = "test_frames.csv"
SUMMARY_ROUTES = ("avg", "stddev")  # the summary rows lit.write_frame_csv appends
PROGRESS_ENV = "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR"


def load_sweep(sweep_dir: str | Path) -> list[dict]:
    """Every ``result.json`` under a sweep folder."""
    return [json.loads(p.read_text()) for p in sorted(Path(sweep_dir).glob("*/result.json"))]


@dataclass(frozen=True)
class FrameTable:
    """One job's per-frame test metrics: ``values[metric][i]`` is frame ``keys[i]`` = (route, stem)."""

    path: Path
    keys: tuple[tuple[str, str], ...]
    values: dict[str, np.ndarray]


def read_frame_csv(path: str | Path) -> FrameTable:
    """A job's ``test_frames.csv`` (route, stem, per-frame metrics), without its ``avg``/``stddev`` rows.

    Empty cells read as NaN (a frame without a valid target for that metric).
    """
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        for needed in ("route", "stem"):
            if needed not in header:
                raise InputError(
                    f"{path}: missing column {needed!r} "
                    f"(expected route, stem, then per-frame metrics; got {header})"
                )
        metrics = [c for c in header if c not in ("route", "stem")]
        keys: list[tuple[str, str]] = []
        columns: dict[str, list[float]] = {m: [] for m in metrics}
        seen: dict[tuple[str, str], int] = {}
        for line, row in enumerate(reader, start=2):
            if row["route"] in SUMMARY_ROUTES and not row["stem"]:
                continue
            key = (row["route"], row["stem"])
            if key in seen:
                raise InputError(
                    f"{path}, line {line}: frame route={key[0]!r} stem={key[1]!r} repeats line {seen[key]}"
                )
            seen[key] = line
            keys.append(key)
            for m in metrics:
                text = (row[m] or "").strip()
                try:
                    columns[m].append(float(text) if text else math.nan)
                except ValueError:
                    raise InputError(
                        f"{path}, line {line}, column {m!r}: expected a number, got {row[m]!r}"
                    ) from None
    return FrameTable(path, tuple(keys), {m: np.asarray(v, dtype=np.float64) for m, v in columns.items()})


def load_frames(sweep_dir: str | Path) -> dict[tuple[str, int, int], FrameTable]:
    """The ``test_frames.csv`` of every job of a sweep, by (model, K, seed); jobs without one are absent."""
    tables = {}
    for result in sorted(Path(sweep_dir).glob("*/result.json")):
        frame_csv = result.parent / FRAME_CSV
        if frame_csv.exists():
            r = json.loads(result.read_text())
            tables[(r["model"], int(r["seq"]), int(r["seed"]))] = read_frame_csv(frame_csv)
    return tables


@dataclass
class Collected:
    """What a comparison is built from: finished results, their per-frame tables, what is missing and why.

    ``missing`` holds ``(model, K, seed)`` or ``(model, K, seed, why)``; ``sweep_dir`` is the sweep's
    folder when it is on this machine; ``parent_run`` the sweep's MLflow parent run, when known.
    """

    results: list[dict]
    frames: dict[Cell, FrameTable] | None
    missing: list[tuple] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    sweep_dir: Path | None = None
    parent_run: str | None = None


def collect_sweep_dir(sweep_dir: str | Path) -> Collected:
    """A sweep folder: every job's ``result.json`` and ``test_frames.csv``; missing = asked for, no result."""
    sweep = Path(sweep_dir)
    if not sweep.is_dir():
        raise FileNotFoundError(f"sweep_dir={sweep}: no such folder")
    results = load_sweep(sweep)
    notes = []
    try:
        grid = expected_grid(sweep)
    except ValueError as err:
        grid, notes = [], [f"Missing cells unknown: {err}"]
    missing = [
        (*cell, f"no result.json in {cell[0]}-K{cell[1]}-s{cell[2]}") for cell in missing_cells(results, grid)
    ]
    return Collected(results, load_frames(sweep), missing, notes, sweep, _parent_of(sweep))


def collect_mlflow(
    tracking_uri: str,
    parent_run: str | None = None,
    experiment: str | None = None,
    filter_string: str = "",
) -> Collected:
    """Runs from MLflow: the children of ``parent_run`` (its experiment is found from the run), or every run
    of ``experiment``; ``filter_string`` narrows either (MLflow search syntax, AND only).

    A cell (model, K, seed) is its newest FINISHED run; a cell whose runs all FAILED (or still RUN) is
    missing, and so is a cell of the parent's ``expected_cells`` tag without any run. Each chosen run's
    ``result.json`` (model size, tasks) and ``test_frames.csv`` (per-frame statistics) artifacts are read
    back when they exist.
    """
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    clauses = [filter_string] if filter_string else []
    expected: list[Cell] = []
    sweep_dir = None
    if parent_run:
        try:
            parent = client.get_run(parent_run)
        except MlflowException as err:
            raise InputError(
                f"parent_run={parent_run}: no such run in {tracking_uri} ({err.message})"
            ) from None
        experiment_ids = [parent.info.experiment_id]
        clauses.append(f"tags.`mlflow.parentRunId` = '{parent_run}'")
        expected = parse_cells(parent.data.tags.get(CELLS_TAG, ""))
        where = parent.data.tags.get("sweep_dir")
        sweep_dir = Path(where) if where and Path(where).is_dir() else None
    else:
        found = client.get_experiment_by_name(experiment) if experiment else None
        if found is None:
            names = sorted(e.name for e in client.search_experiments())
            raise InputError(f"experiment={experiment!r}: not in {tracking_uri} (its experiments: {names})")
        experiment_ids = [found.experiment_id]
    runs = _search_all(client, experiment_ids, " and ".join(clauses))
    by_cell: dict[Cell, list] = {}
    for run in sorted(runs, key=lambda r: r.info.start_time or 0):
        cell = _cell_of(run)
        if cell is not None and run.data.tags.get("kind") != "sweep":
            by_cell.setdefault(cell, []).append(run)
    results, frames, missing, notes, superseded = [], {}, [], [], 0
    for cell, cell_runs in by_cell.items():
        finished = [r for r in cell_runs if r.info.status == "FINISHED"]
        if not finished:
            last = cell_runs[-1]
            missing.append((*cell, f"run {last.info.run_id} {last.info.status}"))
            continue
        superseded += len(finished) - 1
        record, table, note = _record_of(client, finished[-1], cell)
        results.append(record)
        if table is not None:
            frames[cell] = table
        notes += [note] if note else []
    missing += [(*cell, "no run") for cell in expected if cell not in by_cell]
    order = {cell: i for i, cell in enumerate(expected)}
    missing.sort(key=lambda m: (order.get(tuple(m[:3]), len(order)), m[:3]))
    if superseded:
        notes.append(f"{superseded} older finished run(s) of a cell already run were left out (newest kept).")
    return Collected(results, frames or None, missing, notes, sweep_dir, parent_run)


def child_runs(tracking_uri: str, parent_run: str) -> dict[Cell, list]:
    """The training runs under a sweep's parent run by (model, K, seed), oldest first (the sweep's resume
    reads their status)."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    experiment_id = client.get_run(parent_run).info.experiment_id
    runs = _search_all(client, [experiment_id], f"tags.`mlflow.parentRunId` = '{parent_run}'")
    by_cell: dict[Cell, list] = {}
    for run in sorted(runs, key=lambda r: r.info.start_time or 0):
        cell = _cell_of(run)
        if cell is not None and run.data.tags.get("kind") != "sweep":
            by_cell.setdefault(cell, []).append(run)
    return by_cell


def _search_all(client, experiment_ids: list[str], filter_string: str) -> list:
    runs, token = [], None
    while True:
        page = client.search_runs(experiment_ids, filter_string, max_results=1000, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def _cell_of(run) -> Cell | None:
    """(model, K, seed) from a run's params, else from the tags every training run gets at its start."""
    params, tags = run.data.params, run.data.tags
    values = [params.get(axis, tags.get(axis)) for axis in AXES]
    if None in values:
        return None
    try:
        return values[0], int(values[1]), int(values[2])
    except ValueError:
        return None


def _record_of(client, run, cell: Cell) -> tuple[dict, FrameTable | None, str]:
    """A finished run as a result record (like result.json), its frame table and a note on what it lacks."""
    import tempfile

    params = run.data.params
    record = {
        "model": cell[0], "seq": cell[1], "seed": cell[2], "variant": params.get("variant", ""),
        "n_params": int(params["n_params"]) if "n_params" in params else None,
        "metrics": dict(run.data.metrics), "mlflow_run_id": run.info.run_id,
    }  # fmt: skip
    table, lacking = None, []
    with tempfile.TemporaryDirectory() as tmp:
        result = _download(client, run.info.run_id, "result.json", tmp)
        if result is not None:
            saved = json.loads(result.read_text())
            record.update({k: saved[k] for k in ("state_dict_bytes", "tasks") if k in saved})
            record["n_params"] = record["n_params"] or saved.get("n_params")
        else:
            lacking.append("result.json")
        frame_csv = _download(client, run.info.run_id, FRAME_CSV, tmp)
        if frame_csv is not None:
            table = read_frame_csv(frame_csv)
        else:
            lacking.append(FRAME_CSV)
    name = f"{cell[0]} K={cell[1]} seed={cell[2]}"
    note = f"Run {run.info.run_id} ({name}) has no artifact {' or '.join(lacking)}." if lacking else ""
    return record, table, note


def _download(client, run_id: str, artifact: str, dst: str) -> Path | None:
    """One artifact of a run into ``dst``, or None when the run has no such artifact."""
    import os

    from mlflow.exceptions import MlflowException

    saved = os.environ.get(PROGRESS_ENV)
    os.environ[PROGRESS_ENV] = "false"  # one bar per small file would bury the tables
    try:
        return Path(client.download_artifacts(run_id, artifact, dst))
    except (MlflowException, OSError):
        return None
    finally:
        if saved is None:
            os.environ.pop(PROGRESS_ENV, None)
        else:
            os.environ[PROGRESS_ENV] = saved


def _parent_of(sweep: Path) -> str | None:
    path = sweep / "parent_run_id"
    return path.read_text().strip() if path.exists() else None


def collect_from_config(cfg: DictConfig) -> Collected:
    """The source the options name: ``sweep_dir``, else ``parent_run`` (alias ``parent_run_id``), else
    ``experiment`` (+ ``filter``) in ``tracking_uri``."""
    parent = cfg.get("parent_run") or cfg.get("parent_run_id")
    if cfg.get("sweep_dir"):
        collected = collect_sweep_dir(cfg.sweep_dir)
        collected.parent_run = parent or collected.parent_run
        return collected
    if not cfg.get("tracking_uri"):
        raise InputError(
            "compare: nothing to read: give sweep_dir=DIR, or parent_run=ID or experiment=NAME with "
            "tracking_uri=... (logger=none leaves it empty)"
        )
    if parent:
        return collect_mlflow(cfg.tracking_uri, parent_run=parent, filter_string=cfg.get("filter") or "")
    return collect_mlflow(cfg.tracking_uri, experiment=cfg.experiment, filter_string=cfg.get("filter") or "")

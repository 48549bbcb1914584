"""The comparison study's tables: Table 3 (model × K, mean ± std over seeds, best in bold) and Table 2
(parameters, size, inputs, outputs), as Markdown, LaTeX (booktabs), CSV and a figure.

    python -m seqdeepipc.compare sweep_dir=logs/sweeps/<id>     # from the jobs' result.json files
    python -m seqdeepipc.compare parent_run=<run id>             # from MLflow: one sweep's child runs
    python -m seqdeepipc.compare experiment=seqdeepipc ["filter=\"params.variant = 'paper'\""]  # MLflow
        [out_dir=DIR] [reference=MODEL:K] [n_boot=10000] [n_perm=10000] [seed=0] [tracking_uri=...]

Every source writes ``comparison.md`` (Table 3, its legend, the missing cells), ``comparison.tex``,
``comparison.csv``, ``comparison.png``, ``models.md`` / ``models.tex`` (Table 2) and, when per-frame values
exist, ``stats.csv``, into the sweep folder (or ``out_dir``), and logs them to the sweep's parent run under
``comparison/`` so they show in the MLflow UI. A failed job leaves no ``result.json`` (or a FAILED run):
its cell is named as missing; the tables are built from what finished.

Statistics (:mod:`seqdeepipc.stats`), from the ``test_frames.csv`` beside each ``result.json`` (a sweep
folder) or logged as an artifact of each run (MLflow):

- every cell gets a bootstrap interval of its mean (comparison.csv ``<metric>_ci_low/_ci_high``): seeds
  and test frames resampled when the cell has >= 3 seeds, test frames alone when fewer, seeds alone when
  there are no per-frame values and >= 3 seeds;
- every row is compared with a reference row (``reference=model:K``, default the registry's proposed model
  at K = 3) by a
  paired sign-flip permutation test on the test frames both share (the intersection of (route, stem);
  each frame's value averaged over the cell's seeds first). The family for Holm's correction is one
  metric: all rows against the reference in that column. A cell whose difference survives gets ``†``;
  the full numbers go to stats.csv.

Only metrics whose test value is the mean of the per-frame values (``FRAME_MEAN_METRICS``) get
per-frame statistics: ``seg_miou`` pools intersections and unions over the test set, so its per-frame
values estimate a different quantity.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml
from omegaconf import DictConfig

from . import stats
from .config import ALLOWED_SEQ, hydra_main
from .metrics import METRICS
from .nets.registry import display_name, get_spec, list_models, proposed_model, table_order



@dataclass(frozen=True)
class Column:
    key: str  # metric name after "test/"
    title: str
    higher_is_better: bool


TABLE3 = tuple(Column(m.name, m.title, m.higher_is_better) for m in METRICS if m.table3)
# the other titled metrics, then the run's onboard latency (train.py measures it; not a test metric)
EXTRA = tuple(Column(m.name, m.title, m.higher_is_better) for m in METRICS if m.title and not m.table3) + (
    Column("latency_ms", "Latency ms ↓", False),
)
# Written by train.py when the sweep runs with closed_loop=true (docs/closed_loop.md).
CLOSED_LOOP = (
    Column("cl_score", "CL score ↑", True),
    Column("cl_completion", "Route completion % ↑", True),
    Column("cl_success", "Success % ↑", True),
    Column("cl_infractions_per_100m", "Infractions /100 m ↓", False),
)
CLOSED_LOOP_TITLE = "\n## Closed loop in the synthetic world, mean ± std over seeds (best in bold)\n\n"
OUTPUTS = {
    "seg": "Segmentation",
    "depth": "Depth",
    "bev": "BEV semantic",
    "waypoints": "Waypoints",
    "control": "Controls",
}
# Test metrics that are the mean of the per-frame values in test_frames.csv (see metrics.py): only these
# get per-frame intervals and paired tests.
FRAME_MEAN_METRICS = tuple(m.name for m in METRICS if m.frame_mean)
FRAME_CSV = "test_frames.csv"
SUMMARY_ROUTES = ("avg", "stddev")  # the summary rows lit.write_frame_csv appends
SIGNIFICANT = "†"


# ----------------------------------------------------------------------------------------------- loading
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
                raise ValueError(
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
                raise ValueError(
                    f"{path}, line {line}: frame route={key[0]!r} stem={key[1]!r} repeats line {seen[key]}"
                )
            seen[key] = line
            keys.append(key)
            for m in metrics:
                text = (row[m] or "").strip()
                try:
                    columns[m].append(float(text) if text else math.nan)
                except ValueError:
                    raise ValueError(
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


def default_reference() -> tuple[str, int]:
    """The paper's own model (the registry's ``proposed``) at the largest K."""
    return proposed_model(), max(ALLOWED_SEQ)


def parse_reference(text: str | tuple[str, int] | None) -> tuple[str, int]:
    """``"<model>:3"`` -> (model, 3); None -> :func:`default_reference`."""
    if text is None:
        return default_reference()
    if isinstance(text, tuple):
        return text[0], int(text[1])
    model, sep, k = str(text).partition(":")
    if not sep or not model or not k.strip().isdigit():
        example = ":".join(map(str, default_reference()))
        raise ValueError(f"reference={text!r}: expected model:K, e.g. {example}")
    return model.strip(), int(k)


Cell = tuple[str, int, int]  # (model, K, seed)
AXES = ("model", "seq", "seed")
CELLS_TAG = "expected_cells"
PROGRESS_ENV = (
    "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR"  # the parent run's tag listing a sweep's cells as model:K:seed,...
)


def grid_from_overrides(overrides: Sequence[str], base: Cell | None = None) -> list[Cell]:
    """The (model, K, seed) cells of a multirun from its command-line overrides.

    Sweeps (``a,b``, ``range(0,3)``, ``choice(...)``) of ``model``, ``seq`` and ``seed`` span the grid; an
    axis that is not swept keeps its single override or the value in ``base`` (the composed config).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    base = base or (*default_reference(), 0)
    axes = {axis: [str(value)] for axis, value in zip(AXES, base)}
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        if override.key_or_group not in axes:
            continue
        if override.is_sweep_override():
            try:
                values = list(override.sweep_string_iterator())
            except Exception as err:  # glob() and interval() sweeps have no list of values here
                raise ValueError(
                    f"override {override.input_line!r}: cannot list its values ({err})"
                ) from None
        else:
            values = [override.get_value_element_as_str()]
        axes[override.key_or_group] = values
    try:
        return [(m, int(k), int(s)) for m in axes["model"] for k in axes["seq"] for s in axes["seed"]]
    except ValueError:
        raise ValueError(f"overrides {list(overrides)}: seq and seed must be integers, got {axes}") from None


def format_cells(cells: Sequence[Cell]) -> str:
    """``[("huang", 1, 0), ...]`` -> ``"huang:1:0,..."`` (the parent run's ``expected_cells`` tag)."""
    return ",".join(f"{m}:{k}:{s}" for m, k, s in cells)


def parse_cells(text: str) -> list[Cell]:
    """Inverse of :func:`format_cells`; an empty text gives no cells."""
    cells = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        parts = item.split(":")
        if len(parts) != 3 or not parts[1].isdigit() or not parts[2].lstrip("-").isdigit():
            raise ValueError(f"{CELLS_TAG} tag: expected model:K:seed items, got {item!r}")
        cells.append((parts[0], int(parts[1]), int(parts[2])))
    return cells


def expected_grid(sweep_dir: str | Path) -> list[Cell]:
    """The (model, K, seed) cells a sweep asked for, from Hydra's ``multirun.yaml`` (none if it is absent)."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.exists():
        return []
    saved = yaml.safe_load(path.read_text())
    try:
        overrides = saved["hydra"]["overrides"]["task"]
    except (KeyError, TypeError):
        raise ValueError(f"{path}: no hydra.overrides.task list (is this a Hydra multirun.yaml?)") from None
    ref_model, ref_k = default_reference()
    base = ((saved.get("model") or {}).get("name", ref_model), saved.get("seq", ref_k), saved.get("seed", 0))
    return grid_from_overrides(overrides, base)


def missing_cells(results: list[dict], grid: list[Cell]) -> list[Cell]:
    """The cells of ``grid`` without a result, in grid order."""
    done = {(r["model"], int(r["seq"]), int(r["seed"])) for r in results}
    return [cell for cell in grid if cell not in done]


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
            raise ValueError(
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
            raise ValueError(f"experiment={experiment!r}: not in {tracking_uri} (its experiments: {names})")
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


# ------------------------------------------------------------------------------------------------ tables
def summarize(results: list[dict], columns=TABLE3 + EXTRA) -> list[dict]:
    """Rows (model, K) with mean, std (sample, over seeds) and n for each column; None where absent."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in results:
        groups.setdefault((r["model"], int(r["seq"])), []).append(r)
    rows = []
    for (model, k), runs in sorted(groups.items(), key=lambda item: (table_order(item[0][0]), item[0][1])):
        row = {"model": model, "seq": k, "seeds": sorted(int(r["seed"]) for r in runs)}
        for col in columns:
            values = [r["metrics"][f"test/{col.key}"] for r in runs if f"test/{col.key}" in r["metrics"]]
            values = [v for v in values if not math.isnan(v)]
            row[col.key] = (
                None
                if not values
                else {
                    "mean": statistics.fmean(values),
                    "std": statistics.stdev(values) if len(values) > 1 else 0.0,
                    "n": len(values),
                }
            )
        rows.append(row)
    return rows


def best_rows(rows: list[dict], columns) -> dict[str, int]:
    """Index of the best row per column (by mean)."""
    best = {}
    for col in columns:
        scored = [(i, r[col.key]["mean"]) for i, r in enumerate(rows) if r[col.key] is not None]
        if scored:
            pick = max if col.higher_is_better else min
            best[col.key] = pick(scored, key=lambda t: t[1])[0]
    return best


# ------------------------------------------------------------------------------------------- statistics
@dataclass
class Comparison:
    """One row against the reference in one metric (difference = row - reference, over paired frames)."""

    n_pairs: int = 0
    mean_diff: float = math.nan
    p_value: float = math.nan
    p_adjusted: float = math.nan
    significant: bool = False
    family_size: int = 0
    note: str = ""


@dataclass
class Analysis:
    """Intervals and reference comparisons of every (model, K, metric) cell, with notes for the reader."""

    reference: tuple[str, int]
    level: float
    alpha: float
    n_boot: int
    n_perm: int
    intervals: dict[tuple[str, int, str], stats.Interval] = field(default_factory=dict)
    comparisons: dict[tuple[str, int, str], Comparison] = field(default_factory=dict)
    untested: dict[tuple[str, int, str], str] = field(default_factory=dict)  # cell -> why it has no test
    notes: list[str] = field(default_factory=list)
    tested: bool = False  # some comparison was made: the markers mean something

    def marker(self, model: str, k: int, metric: str) -> str:
        c = self.comparisons.get((model, k, metric))
        return f" {SIGNIFICANT}" if c is not None and c.significant else ""

    def is_reference(self, model: str, k: int) -> bool:
        return self.tested and (model, k) == self.reference


def _cell_rng(seed: int, *parts) -> np.random.Generator:
    """A generator per cell: a cell's numbers do not change when rows are added or removed."""
    return np.random.default_rng([int(seed), zlib.crc32("|".join(map(str, parts)).encode())])


def _seed_frames(frames, model: str, k: int, seeds: list[int], metric: str) -> list[FrameTable] | str:
    """The frame tables of a cell's seeds, or why they cannot be used."""
    absent = [s for s in seeds if (model, k, s) not in frames]
    if absent:
        return f"no {FRAME_CSV} for seed(s) {', '.join(map(str, absent))}"
    tables = [frames[(model, k, s)] for s in seeds]
    lacking = [s for s, t in zip(seeds, tables) if metric not in t.values]
    if lacking:
        return f"{FRAME_CSV} of seed(s) {', '.join(map(str, lacking))} has no column {metric}"
    return tables


def _seed_averaged(tables: list[FrameTable], metric: str) -> dict[tuple[str, str], float]:
    """Per-frame value averaged over seeds, on the frames every seed has (NaN if any seed's is NaN)."""
    maps = [dict(zip(t.keys, t.values[metric])) for t in tables]
    common = set(maps[0]).intersection(*maps[1:])
    return {key: float(np.mean([m[key] for m in maps])) for key in tables[0].keys if key in common}


def analyse(
    results: list[dict],
    frames: dict[tuple[str, int, int], FrameTable] | None,
    reference: str | tuple[str, int] | None = None,
    columns=TABLE3 + EXTRA,
    n_boot: int = 10_000,
    n_perm: int = 10_000,
    level: float = 0.95,
    alpha: float = 0.05,
    seed: int = 0,
) -> Analysis:
    """Bootstrap intervals per cell and Holm-corrected paired tests against ``reference`` per metric.

    ``frames=None`` means the results carry no per-frame values (MLflow): intervals over seeds only, no
    tests. The Holm family is one metric: every row with a test against the reference in that column.
    """
    ref = parse_reference(reference)
    out = Analysis(ref, level, alpha, n_boot, n_perm)
    cells: dict[tuple[str, int], dict[int, dict]] = {}
    for r in results:
        cells.setdefault((r["model"], int(r["seq"])), {})[int(r["seed"])] = r["metrics"]
    if frames is None:
        out.notes.append(
            f"No significance markers: the results carry no per-frame test values (no {FRAME_CSV} "
            "with the results). Intervals in comparison.csv are over seeds, for cells with >= 3 seeds."
        )
    elif ref not in cells:
        out.notes.append(
            f"No significance markers: the reference {ref[0]} K={ref[1]} is not among the results "
            "(choose another with reference=model:K)."
        )
    unusable: dict[tuple[str, int], str] = {}
    for col in columns:
        metric = col.key
        averaged: dict[tuple[str, int], dict[tuple[str, str], float]] = {}
        for (model, k), by_seed in cells.items():
            seeds = sorted(by_seed)
            values = [by_seed[s][f"test/{metric}"] for s in seeds if f"test/{metric}" in by_seed[s]]
            values = [v for v in values if not math.isnan(v)]
            if not values:
                continue
            per_seed = None
            if frames is None:
                out.untested[(model, k, metric)] = f"no per-frame values ({FRAME_CSV})"
            elif metric not in FRAME_MEAN_METRICS:
                out.untested[(model, k, metric)] = f"{metric} is not a mean of per-frame values"
            else:
                tables = _seed_frames(frames, model, k, seeds, metric)
                if isinstance(tables, str):
                    unusable.setdefault((model, k), tables)
                    out.untested[(model, k, metric)] = tables
                else:
                    per_seed = [t.values[metric][np.isfinite(t.values[metric])] for t in tables]
                    per_seed = per_seed if all(v.size for v in per_seed) else None
                    averaged[(model, k)] = _seed_averaged(tables, metric)
            interval = stats.cell_interval(
                values, per_seed, n_boot, level, _cell_rng(seed, "ci", metric, model, k)
            )
            if interval is not None:
                out.intervals[(model, k, metric)] = interval
        if ref in averaged:
            _compare_to_reference(out, averaged, metric, seed)
        elif frames is not None and metric in FRAME_MEAN_METRICS:
            if ref not in cells:
                why = "reference not among the results"
            elif (ref[0], ref[1], metric) in out.untested:
                why = f"reference has {out.untested[(ref[0], ref[1], metric)]}"
            else:
                why = f"reference has no {metric}"
            for model, k in averaged:
                out.untested[(model, k, metric)] = why
    if frames is not None and ref in cells:
        if not out.tested and ref in unusable:
            out.notes.append(
                f"No significance markers: the reference {ref[0]} K={ref[1]} has {unusable[ref]}."
            )
        rest = {cell: why for cell, why in unusable.items() if cell != ref}
        if rest:
            listed = "; ".join(f"{display_name(m)} K={k}: {why}" for (m, k), why in rest.items())
            out.notes.append(f"Not tested (no markers): {listed}.")
    return out


def _compare_to_reference(out: Analysis, averaged: dict, metric: str, seed: int) -> None:
    """Paired tests of every row against the reference in one metric, then Holm over that family."""
    ref_values = averaged[out.reference]
    tested = []
    for (model, k), values in averaged.items():
        if (model, k) == out.reference:
            continue
        common = [key for key in ref_values if key in values]
        a = np.array([values[key] for key in common])
        b = np.array([ref_values[key] for key in common])
        finite = np.isfinite(a) & np.isfinite(b)
        c = Comparison(n_pairs=int(finite.sum()))
        if c.n_pairs == 0:
            c.note = "no test frame in common with the reference"
        else:
            result = stats.paired_test(a, b, out.n_perm, _cell_rng(seed, "test", metric, model, k))
            c.mean_diff, c.p_value = result.mean_diff, result.p_value
            tested.append((model, k))
        out.comparisons[(model, k, metric)] = c
    if tested:
        adjusted, reject = stats.holm([out.comparisons[(m, k, metric)].p_value for m, k in tested], out.alpha)
        for (m, k), p_adj, rej in zip(tested, adjusted, reject):
            c = out.comparisons[(m, k, metric)]
            c.p_adjusted, c.significant, c.family_size = float(p_adj), bool(rej), len(tested)
        out.tested = True


def legend(analysis: Analysis | None, columns=TABLE3 + EXTRA) -> str:
    """The lines under Table 3 that say what the markers mean (or why there are none)."""
    if analysis is None:
        return ""
    lines = []
    if analysis.tested:
        m, k = analysis.reference
        present = {metric for _, _, metric in analysis.untested}  # columns some row has a value in
        untested = [c.title for c in columns if c.key not in FRAME_MEAN_METRICS and c.key in present]
        lines.append(
            f"{SIGNIFICANT}: differs from the reference row ({display_name(m)} K={k}, marked ref) with "
            f"Holm-adjusted p <= {analysis.alpha:g}: two-sided paired sign-flip permutation test "
            f"({analysis.n_perm:,} flips) on the test frames both rows share, each frame's value averaged "
            "over the row's seeds; Holm family = all rows of one column."
            + (f" Not tested (not per-frame means): {', '.join(untested)}." if untested else "")
            + f" Bootstrap {analysis.level:.0%} intervals in comparison.csv; every test in stats.csv."
        )
    lines += analysis.notes
    return "".join(f"\n{line}\n" for line in lines)


def write_stats_csv(rows: list[dict], analysis: Analysis, path: Path, columns=TABLE3 + EXTRA) -> None:
    """One line per (metric, model, K): the cell's mean and interval, and its test against the reference."""
    ref = f"{analysis.reference[0]}:{analysis.reference[1]}"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["metric", "model", "seq", "seeds", "reference", "mean", "ci_low", "ci_high", "ci_method",
             "ci_level", "n_pairs", "mean_diff", "p_value", "p_adjusted", "significant", "row_vs_ref",
             "family_size", "note"]
        )  # fmt: skip
        for col in columns:
            for row in rows:
                stat = row[col.key]
                if stat is None:
                    continue
                key = (row["model"], row["seq"], col.key)
                ci = analysis.intervals.get(key)
                c = analysis.comparisons.get(key)
                if (row["model"], row["seq"]) == analysis.reference:
                    test, note = ["", "", "", "", "", "", ""], "reference"
                elif c is None:
                    test, note = ["", "", "", "", "", "", ""], analysis.untested.get(key, "")
                else:
                    significant = c.significant if c.family_size else ""
                    test = [c.n_pairs, _num(c.mean_diff), _num(c.p_value), _num(c.p_adjusted), significant,
                            _direction(c.mean_diff, col), c.family_size]  # fmt: skip
                    note = c.note
                writer.writerow(
                    [col.key, row["model"], row["seq"], " ".join(map(str, row["seeds"])), ref, stat["mean"]]
                    + (["", "", "", ""] if ci is None else [ci.low, ci.high, ci.method, ci.level])
                    + test
                    + [note]
                )


def _num(x: float) -> float | str:
    return "" if math.isnan(x) else x


def _direction(diff: float, col: Column) -> str:
    if math.isnan(diff) or diff == 0:
        return "" if math.isnan(diff) else "equal"
    return "better" if (diff > 0) == col.higher_is_better else "worse"


def _cell(stat: dict | None, digits: int = 3) -> str:
    return "–" if stat is None else f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def _seq_label(row: dict, analysis: Analysis | None) -> str:
    ref = analysis is not None and analysis.is_reference(row["model"], row["seq"])
    return f"{row['seq']} (ref)" if ref else str(row["seq"])


def markdown_table3(rows: list[dict], columns=TABLE3 + EXTRA, analysis: Analysis | None = None) -> str:
    """Table 3 in Markdown; with ``analysis``, ``†`` after cells that differ from the reference row."""
    best = best_rows(rows, columns)
    lines = [
        "| Model | Seq Input | " + " | ".join(c.title for c in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    previous = None
    for i, row in enumerate(rows):
        name = display_name(row["model"]) if row["model"] != previous else ""
        previous = row["model"]
        cells = []
        for col in columns:
            text = _cell(row[col.key])
            text = f"**{text}**" if best.get(col.key) == i else text
            cells.append(text + (analysis.marker(row["model"], row["seq"], col.key) if analysis else ""))
        lines.append(f"| {name} | {_seq_label(row, analysis)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def latex_table3(rows: list[dict], columns=TABLE3, analysis: Analysis | None = None) -> str:
    """Table 3 in LaTeX (booktabs); with ``analysis``, ``$^\\dagger$`` marks as in the Markdown table."""
    best = best_rows(rows, columns)
    head = " & ".join(c.title.replace("↑", r"$\uparrow$").replace("↓", r"$\downarrow$") for c in columns)
    lines = [
        r"\begin{tabular}{l c " + "c " * len(columns) + "}",
        r"\toprule",
        f"Model & Seq Input & {head} \\\\",
        r"\midrule",
    ]
    previous = None
    for i, row in enumerate(rows):
        if previous is not None and row["model"] != previous:
            lines.append(r"\midrule")
        name = display_name(row["model"]) if row["model"] != previous else ""
        previous = row["model"]
        cells = []
        for col in columns:
            text = _cell(row[col.key]).replace("±", r"$\pm$").replace("–", "--")
            text = rf"\textbf{{{text}}}" if best.get(col.key) == i else text
            marked = analysis is not None and analysis.marker(row["model"], row["seq"], col.key)
            cells.append(text + (r"$^\dagger$" if marked else ""))
        lines.append(f"{name} & {_seq_label(row, analysis)} & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if analysis is not None and analysis.tested:
        m, k = analysis.reference
        lines.append(
            rf"% $^\dagger$: differs from {display_name(m)} K={k} (ref), "
            f"Holm-adjusted p <= {analysis.alpha:g}, paired sign-flip permutation test, shared test frames"
        )
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path, columns=TABLE3 + EXTRA, analysis: Analysis | None = None) -> None:
    """comparison.csv: per metric mean, std, n and the bootstrap interval (empty where there is none)."""
    parts = ("mean", "std", "n", "ci_low", "ci_high")
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["model", "seq", "seeds"] + [f"{c.key}_{s}" for c in columns for s in parts])
        for row in rows:
            cells = []
            for c in columns:
                st = row[c.key]
                ci = None if analysis is None else analysis.intervals.get((row["model"], row["seq"], c.key))
                cells += ["", "", 0] if st is None else [st["mean"], st["std"], st["n"]]
                cells += ["", ""] if ci is None else [ci.low, ci.high]
            writer.writerow([row["model"], row["seq"], " ".join(map(str, row["seeds"]))] + cells)


def table2(results: list[dict]) -> list[dict]:
    """One row per model: parameters, model size (10^6 bytes and MiB), inputs, outputs."""
    seen = {}
    for r in results:
        seen.setdefault(r["model"], r)
    rows = []
    for model, r in sorted(seen.items(), key=lambda item: table_order(item[0])):
        size = r.get("state_dict_bytes")
        rows.append(
            {
                "model": model,
                "n_params": r.get("n_params"),
                "size_mb": None if size is None else size / 1e6,
                "size_mib": None if size is None else size / 2**20,
                "inputs": get_spec(model).inputs_text if model in list_models() else "",
                "outputs": ", ".join(OUTPUTS[t] for t in r.get("tasks", []) if t in OUTPUTS),
            }
        )
    return rows


def _params_text(n: int | None) -> str:
    return "–" if n is None else f"{n:,}"


def markdown_table2(rows: list[dict]) -> str:
    """Table 2 in Markdown: parameters, size, inputs, outputs."""
    lines = ["| Model | Total parameters | Model size | Input/Sensor | Output |", "|---|---:|---:|---|---|"]
    for r in rows:
        size = "–" if r["size_mb"] is None else f"{r['size_mb']:.1f} MB ({r['size_mib']:.1f} MiB)"
        name = display_name(r["model"])
        lines.append(f"| {name} | {_params_text(r['n_params'])} | {size} | {r['inputs']} | {r['outputs']} |")
    return "\n".join(lines) + "\n"


def latex_table2(rows: list[dict]) -> str:
    """Table 2 in LaTeX (booktabs); size in MB (10^6 bytes), as the paper gives it."""
    head = r"Model & Total parameters & Model size (MB) & Input/Sensor & Output \\"
    lines = [r"\begin{tabular}{l r r l l}", r"\toprule", head, r"\midrule"]
    for r in rows:
        size = "--" if r["size_mb"] is None else f"{r['size_mb']:.1f}"
        params = _params_text(r["n_params"]).replace(",", "{,}").replace("–", "--")
        name = display_name(r["model"])
        lines.append(f"{name} & {params} & {size} & {r['inputs']} & {r['outputs']} \\\\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def plot_metrics(rows: list[dict], columns=TABLE3):
    """A matplotlib figure: each metric against K per model, error bars = std over seeds."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(columns), figsize=(4 * len(columns), 3.2), squeeze=False)
    for ax, col in zip(axes[0], columns):
        for model in sorted({r["model"] for r in rows}, key=table_order):
            pts = [(r["seq"], r[col.key]) for r in rows if r["model"] == model and r[col.key] is not None]
            if pts:
                ax.errorbar(
                    [k for k, _ in pts], [s["mean"] for _, s in pts], yerr=[s["std"] for _, s in pts],
                    marker="o", capsize=3, label=display_name(model),
                )  # fmt: skip
        ax.set_title(col.title)
        ax.set_xlabel("K (input frames)")
        ax.set_xticks([1, 2, 3])
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def figure(rows: list[dict], path: Path, columns=TABLE3) -> Path:
    """:func:`plot_metrics` saved as a PNG."""
    import matplotlib.pyplot as plt

    fig = plot_metrics(rows, columns)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cell_name(item: tuple) -> str:
    text = f"{item[0]} K={item[1]} seed={item[2]}"
    return f"{text} ({item[3]})" if len(item) > 3 and item[3] else text


def missing_text(missing: Sequence[tuple]) -> str:
    """The line under Table 3 that names the cells without a result."""
    if not missing:
        return ""
    jobs = "1 job" if len(missing) == 1 else f"{len(missing)} jobs"
    return f"\n**Missing ({jobs} did not finish):** " + "; ".join(map(_cell_name, missing)) + "\n"


TABLE3_TITLE = "## Table 3: test metrics, mean ± std over seeds (best in bold)\n\n"
TABLE2_TITLE = "## Table 2: models\n\n"
OUTPUT_FILES = (
    "comparison.md",
    "comparison.tex",
    "comparison.csv",
    "comparison.png",
    "models.md",
    "models.tex",
)


def write_tables(
    results: list[dict],
    out_dir: str | Path,
    missing: Sequence[tuple] = (),
    frames: dict[Cell, FrameTable] | None = None,
    reference: str | tuple[str, int] | None = None,
    n_boot: int = 10_000,
    n_perm: int = 10_000,
    level: float = 0.95,
    alpha: float = 0.05,
    seed: int = 0,
    notes: Sequence[str] = (),
) -> list[Path]:
    """All artefacts of a comparison (:data:`OUTPUT_FILES`, plus stats.csv with ``frames``); their paths.

    ``frames`` (from :func:`load_frames` or MLflow) enables per-frame intervals, the tests against
    ``reference`` and stats.csv; without it the tables carry no markers and say why. ``missing`` items are
    ``(model, K, seed)`` or ``(model, K, seed, why)``; ``notes`` go under Table 3.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(results)
    analysis = analyse(results, frames, reference, TABLE3 + EXTRA, n_boot, n_perm, level, alpha, seed)
    md = TABLE3_TITLE + markdown_table3(rows, analysis=analysis) + legend(analysis) + missing_text(missing)
    if any("test/cl_score" in r.get("metrics", {}) for r in results):
        md += CLOSED_LOOP_TITLE + markdown_table3(summarize(results, CLOSED_LOOP), columns=CLOSED_LOOP)
    md += "".join(f"\n{note}\n" for note in notes)
    paths = {name: out / name for name in OUTPUT_FILES}
    paths["comparison.md"].write_text(md)
    paths["comparison.tex"].write_text(latex_table3(rows, analysis=analysis))
    write_csv(rows, paths["comparison.csv"], analysis=analysis)
    models = table2(results)
    paths["models.md"].write_text(TABLE2_TITLE + markdown_table2(models))
    paths["models.tex"].write_text(latex_table2(models))
    if rows:
        figure(rows, paths["comparison.png"])
    else:
        del paths["comparison.png"]
    if frames is not None:
        paths["stats.csv"] = out / "stats.csv"
        write_stats_csv(rows, analysis, paths["stats.csv"])
    return list(paths.values())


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


def default_out_dir(cfg: DictConfig, collected: Collected) -> Path:
    """``out_dir``, else the sweep's folder, else ``<log_dir>/comparisons/<parent run or experiment>``."""
    if cfg.get("out_dir"):
        return Path(cfg.out_dir)
    if collected.sweep_dir is not None:
        return collected.sweep_dir
    return Path(cfg.paths.log_dir) / "comparisons" / str(collected.parent_run or cfg.experiment)


def collect(cfg: DictConfig) -> Collected:
    """The source the options name: ``sweep_dir``, else ``parent_run`` (alias ``parent_run_id``), else
    ``experiment`` (+ ``filter``) in ``tracking_uri``."""
    parent = cfg.get("parent_run") or cfg.get("parent_run_id")
    if cfg.get("sweep_dir"):
        collected = collect_sweep_dir(cfg.sweep_dir)
        collected.parent_run = parent or collected.parent_run
        return collected
    if not cfg.get("tracking_uri"):
        raise ValueError(
            "compare: nothing to read: give sweep_dir=DIR, or parent_run=ID or experiment=NAME with "
            "tracking_uri=... (logger=none leaves it empty)"
        )
    if parent:
        return collect_mlflow(cfg.tracking_uri, parent_run=parent, filter_string=cfg.get("filter") or "")
    return collect_mlflow(cfg.tracking_uri, experiment=cfg.experiment, filter_string=cfg.get("filter") or "")


def compare(cfg: DictConfig) -> list[Path]:
    """Tables and statistics from a sweep folder or MLflow, written to the sweep folder (or ``out_dir``)
    and attached to the sweep's parent run."""
    collected = collect(cfg)
    out_dir = default_out_dir(cfg, collected)
    paths = write_tables(
        collected.results,
        out_dir,
        collected.missing,
        collected.frames,
        reference=cfg.get("reference"),
        n_boot=int(cfg.get("n_boot", 10_000)),
        n_perm=int(cfg.get("n_perm", 10_000)),
        level=float(cfg.get("ci_level", 0.95)),
        alpha=float(cfg.get("alpha", 0.05)),
        seed=int(cfg.get("seed", 0)),
        notes=collected.notes,
    )
    if collected.parent_run and cfg.get("tracking_uri"):
        log_to_parent(
            paths,
            cfg.tracking_uri,
            collected.parent_run,
            len(collected.missing),
            cfg.get("finish_parent", True),
        )
        where = f" and logged to parent run {collected.parent_run}"
    else:
        where = " (no parent run to log them to)"
    print((out_dir / "comparison.md").read_text())
    print((out_dir / "models.md").read_text())
    print(f"tables written to {out_dir}{where}")
    if collected.parent_run and cfg.get("tracking_uri"):
        from .ui_links import print_run_links

        print_run_links(str(cfg.tracking_uri), collected.parent_run)  # the UI, opened on comparison.md
    return paths


def _parent_of(sweep: Path) -> str | None:
    path = sweep / "parent_run_id"
    return path.read_text().strip() if path.exists() else None


def cli_argv(argv: Sequence[str]) -> list[str]:
    """``experiment=NAME`` -> ``logger.experiment_name=NAME``: ``experiment`` is also a config group
    (conf/experiment/), so Hydra would read the issue's spelling as a group choice."""
    return [
        f"logger.experiment_name={a.split('=', 1)[1]}" if a.startswith("experiment=") else a for a in argv
    ]


@hydra_main("compare")
def main(cfg: DictConfig) -> None:
    compare(cfg)


if __name__ == "__main__":
    import sys

    sys.argv[1:] = cli_argv(sys.argv[1:])
    main()

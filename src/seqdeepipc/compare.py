"""The comparison study's tables: Table 3 (model × K, mean ± std over seeds, best in bold) and Table 2
(parameters, size, inputs, outputs), as Markdown, LaTeX (booktabs), CSV and a figure.

Results come from the ``result.json`` each job writes (a failed job leaves none: its cells are named as
missing) or from MLflow runs (a sweep's parent run, an experiment, a filter).

    python -m seqdeepipc.compare sweep_dir=logs/sweeps/<id>
    python -m seqdeepipc.compare experiment=seqdeepipc filter="tags.sweep_id = '<id>'"
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import hydra
import yaml
from omegaconf import DictConfig

from .config import CONF_DIR

MODEL_ORDER = ("huang", "aim_mt", "deepipc", "seq_deepipc")  # the paper's row order
DISPLAY = {"huang": "Huang et al.", "aim_mt": "AIM-MT", "deepipc": "DeepIPC", "seq_deepipc": "Seq-DeepIPC"}


@dataclass(frozen=True)
class Column:
    key: str  # metric name after "test/"
    title: str
    higher_is_better: bool


TABLE3 = (
    Column("seg_iou", "Seg. IoU ↑", True),
    Column("depth_mae", "Depth MAE ↓", False),
    Column("wp_mae", "WP MAE ↓", False),
    Column("ctrl_mae", "Ctrl MAE ↓", False),
)
EXTRA = (
    Column("seg_miou", "Seg. mIoU ↑", True),
    Column("ctrl_mae_blended", "Ctrl MAE blended ↓", False),
    Column("latency_ms", "Latency ms ↓", False),
)
INPUTS = {
    "huang": "RGB-D, high-level command",
    "aim_mt": "RGB, GNSS",
    "deepipc": "RGB-D, GNSS",
    "seq_deepipc": "RGB-D, GNSS",
}
OUTPUTS = {"seg": "Segmentation", "depth": "Depth", "bev": "BEV semantic", "waypoints": "Waypoints", "control": "Controls"}


# ----------------------------------------------------------------------------------------------- loading
def load_sweep(sweep_dir: str | Path) -> list[dict]:
    """Every ``result.json`` under a sweep folder."""
    return [json.loads(p.read_text()) for p in sorted(Path(sweep_dir).glob("*/result.json"))]


def expected_grid(sweep_dir: str | Path) -> list[tuple[str, int, int]]:
    """The (model, K, seed) cells a sweep asked for, from Hydra's ``multirun.yaml``."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.exists():
        return []
    overrides = yaml.safe_load(path.read_text())["hydra"]["overrides"]["task"]
    axes = {"model": ["seq_deepipc"], "seq": ["3"], "seed": ["0"]}
    for item in overrides:
        key, _, value = item.partition("=")
        if key in axes:
            axes[key] = value.split(",")
    return [(m, int(k), int(s)) for m in axes["model"] for k in axes["seq"] for s in axes["seed"]]


def load_mlflow(tracking_uri: str, experiment: str, filter_string: str = "", parent_run_id: str | None = None):
    """Finished child runs of an experiment as result records (params are strings in MLflow)."""
    import mlflow

    mlflow.set_tracking_uri(tracking_uri)
    clauses = [c for c in [filter_string, "attributes.status = 'FINISHED'"] if c]
    if parent_run_id:
        clauses.append(f"tags.`mlflow.parentRunId` = '{parent_run_id}'")
    runs = mlflow.search_runs(experiment_names=[experiment], filter_string=" and ".join(clauses), output_format="list")
    results = []
    for run in runs:
        p = run.data.params
        if "model" not in p:
            continue
        results.append(
            {
                "model": p["model"],
                "seq": int(p["seq"]),
                "seed": int(p["seed"]),
                "variant": p.get("variant", ""),
                "n_params": int(p.get("n_params", 0)),
                "metrics": dict(run.data.metrics),
                "mlflow_run_id": run.info.run_id,
            }
        )
    return results


# ------------------------------------------------------------------------------------------------ tables
def summarize(results: list[dict], columns=TABLE3 + EXTRA) -> list[dict]:
    """Rows (model, K) with mean, std (sample, over seeds) and n for each column; None where absent."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in results:
        groups.setdefault((r["model"], int(r["seq"])), []).append(r)
    order = {m: i for i, m in enumerate(MODEL_ORDER)}
    rows = []
    for (model, k), runs in sorted(groups.items(), key=lambda item: (order.get(item[0][0], 99), item[0][1])):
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


def missing_cells(results: list[dict], grid: list[tuple[str, int, int]]) -> list[tuple[str, int, int]]:
    done = {(r["model"], int(r["seq"]), int(r["seed"])) for r in results}
    return [cell for cell in grid if cell not in done]


def _cell(stat: dict | None, digits: int = 3) -> str:
    return "–" if stat is None else f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def markdown_table3(rows: list[dict], columns=TABLE3 + EXTRA) -> str:
    best = best_rows(rows, columns)
    lines = [
        "| Model | Seq Input | " + " | ".join(c.title for c in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    previous = None
    for i, row in enumerate(rows):
        name = DISPLAY.get(row["model"], row["model"]) if row["model"] != previous else ""
        previous = row["model"]
        cells = []
        for col in columns:
            text = _cell(row[col.key])
            cells.append(f"**{text}**" if best.get(col.key) == i else text)
        lines.append(f"| {name} | {row['seq']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def latex_table3(rows: list[dict], columns=TABLE3) -> str:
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
        name = DISPLAY.get(row["model"], row["model"]) if row["model"] != previous else ""
        previous = row["model"]
        cells = []
        for col in columns:
            text = _cell(row[col.key]).replace("±", r"$\pm$").replace("–", "--")
            cells.append(rf"\textbf{{{text}}}" if best.get(col.key) == i else text)
        lines.append(f"{name} & {row['seq']} & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path, columns=TABLE3 + EXTRA) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["model", "seq", "seeds"] + [f"{c.key}_{s}" for c in columns for s in ("mean", "std", "n")])
        for row in rows:
            stats = []
            for c in columns:
                st = row[c.key]
                stats += ["", "", 0] if st is None else [st["mean"], st["std"], st["n"]]
            writer.writerow([row["model"], row["seq"], " ".join(map(str, row["seeds"]))] + stats)


def table2(results: list[dict]) -> list[dict]:
    """One row per model: parameters, model size (10^6 bytes and MiB), inputs, outputs."""
    seen = {}
    for r in results:
        seen.setdefault(r["model"], r)
    order = {m: i for i, m in enumerate(MODEL_ORDER)}
    rows = []
    for model, r in sorted(seen.items(), key=lambda item: order.get(item[0], 99)):
        size = r.get("state_dict_bytes")
        rows.append(
            {
                "model": model,
                "n_params": r.get("n_params"),
                "size_mb": None if size is None else size / 1e6,
                "size_mib": None if size is None else size / 2**20,
                "inputs": INPUTS.get(model, ""),
                "outputs": ", ".join(OUTPUTS[t] for t in r.get("tasks", []) if t in OUTPUTS),
            }
        )
    return rows


def markdown_table2(rows: list[dict]) -> str:
    lines = ["| Model | Total parameters | Model size | Input/Sensor | Output |", "|---|---:|---:|---|---|"]
    for r in rows:
        size = "–" if r["size_mb"] is None else f"{r['size_mb']:.1f} MB ({r['size_mib']:.1f} MiB)"
        lines.append(f"| {DISPLAY.get(r['model'], r['model'])} | {r['n_params']:,} | {size} | {r['inputs']} | {r['outputs']} |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path, columns=TABLE3) -> Path:
    """Each metric against K per model, with error bars (std over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(columns), figsize=(4 * len(columns), 3.2))
    for ax, col in zip(axes, columns):
        for model in MODEL_ORDER + tuple(sorted({r["model"] for r in rows} - set(MODEL_ORDER))):
            pts = [(r["seq"], r[col.key]) for r in rows if r["model"] == model and r[col.key] is not None]
            if pts:
                ax.errorbar(
                    [k for k, _ in pts], [s["mean"] for _, s in pts], yerr=[s["std"] for _, s in pts],
                    marker="o", capsize=3, label=DISPLAY.get(model, model),
                )  # fmt: skip
        ax.set_title(col.title)
        ax.set_xlabel("K (input frames)")
        ax.set_xticks([1, 2, 3])
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_tables(results: list[dict], out_dir: str | Path, missing: list[tuple[str, int, int]] = ()) -> list[Path]:
    """All artefacts of a comparison; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(results)
    note = ""
    if missing:
        cells = ", ".join(f"{m} K={k} seed={s}" for m, k, s in missing)
        note = f"\n**Missing ({len(missing)} jobs did not finish):** {cells}\n"
    md = "## Table 3: test metrics, mean ± std over seeds (best in bold)\n\n" + markdown_table3(rows) + note
    md += "\n## Table 2: models\n\n" + markdown_table2(table2(results))
    paths = [out / "comparison.md", out / "table3.tex", out / "table3.csv", out / "table3.png"]
    paths[0].write_text(md)
    paths[1].write_text(latex_table3(rows))
    write_csv(rows, paths[2])
    if rows:
        figure(rows, paths[3])
    else:
        paths.pop()
    return paths


def log_to_parent(paths: list[Path], tracking_uri: str, parent_run_id: str, finish: bool = True) -> None:
    """Attach the tables to the sweep's parent run (so they show in the MLflow UI) and close it."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri)
    for p in paths:
        client.log_artifact(parent_run_id, str(p), "comparison")
    if finish:
        client.set_terminated(parent_run_id, "FINISHED")


def compare(cfg: DictConfig) -> list[Path]:
    if cfg.sweep_dir:
        sweep = Path(cfg.sweep_dir)
        results = load_sweep(sweep)
        missing = missing_cells(results, expected_grid(sweep))
        out_dir = Path(cfg.out_dir or sweep / "comparison")
        parent = cfg.parent_run_id or _parent_of(sweep)
    else:
        results = load_mlflow(cfg.tracking_uri, cfg.experiment, cfg.filter or "", cfg.parent_run_id)
        missing = []
        out_dir = Path(cfg.out_dir or Path(cfg.paths.log_dir) / "comparisons" / (cfg.parent_run_id or cfg.experiment))
        parent = cfg.parent_run_id
    paths = write_tables(results, out_dir, missing)
    if parent and cfg.tracking_uri:
        log_to_parent(paths, cfg.tracking_uri, parent)
    print((out_dir / "comparison.md").read_text())
    print(f"tables written to {out_dir}")
    return paths


def _parent_of(sweep: Path) -> str | None:
    path = sweep / "parent_run_id"
    return path.read_text().strip() if path.exists() else None


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="compare")
def main(cfg: DictConfig) -> None:
    compare(cfg)


if __name__ == "__main__":
    main()

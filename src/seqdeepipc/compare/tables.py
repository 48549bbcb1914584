"""The comparison's files: Table 3 (Markdown, LaTeX, CSV, its legend and the missing cells), stats.csv,
Table 2 (Markdown, LaTeX) and the figure of the metrics against K."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

from seqdeepipc.compare.analysis import SIGNIFICANT, Analysis, analyse, summarize
from seqdeepipc.compare.camera_gain import camera_gains, markdown_gains, write_gains_csv
from seqdeepipc.compare.cells import Cell
from seqdeepipc.compare.collect import FrameTable
from seqdeepipc.compare.columns import CLOSED_LOOP, EXTRA, FRAME_MEAN_METRICS, TABLE3, Column
from seqdeepipc.nets.registry import display_name, get_spec, list_models, table_order

CLOSED_LOOP_TITLE = "\n## Closed loop in the synthetic world, mean ± std over seeds (best in bold)\n\n"
OUTPUTS = {
    "seg": "Segmentation",
    "depth": "Depth",
    "bev": "BEV semantic",
    "waypoints": "Waypoints",
    "control": "Controls",
}


def best_rows(rows: list[dict], columns) -> dict[str, int]:
    """Index of the best row per column (by mean)."""
    best = {}
    for col in columns:
        scored = [(i, r[col.key]["mean"]) for i, r in enumerate(rows) if r[col.key] is not None]
        if scored:
            pick = max if col.higher_is_better else min
            best[col.key] = pick(scored, key=lambda t: t[1])[0]
    return best


def legend(analysis: Analysis | None, columns=TABLE3 + EXTRA) -> str:
    """The lines under Table 3 that say what the markers mean (or why there are none)."""
    if analysis is None:
        return ""
    lines = []
    if analysis.tested:
        m, k = analysis.reference
        present = {metric for _, _, metric in analysis.untested}  # columns some row has a value in
        units = resampled_units(analysis)
        untested = [c.title for c in columns if c.key not in FRAME_MEAN_METRICS and c.key in present]
        lines.append(
            f"{SIGNIFICANT}: differs from the reference row ({display_name(m)} K={k}, marked ref) with "
            f"Holm-adjusted p <= {analysis.alpha:g}: two-sided paired sign-flip permutation test over test "
            "routes (each route's mean difference over the frames both rows share, each frame's value "
            f"averaged over the row's seeds first; all sign patterns when 2^routes <= {analysis.n_perm:,}, "
            f"else {analysis.n_perm:,} random ones); Holm family = all rows of one column."
            + (f" Not tested (not per-frame means): {', '.join(untested)}." if untested else "")
            + f" Bootstrap {analysis.level:.0%} intervals in comparison.csv"
            + (f" (resampled: {', '.join(units)})" if units else "")
            + "; every test in stats.csv."
        )
    lines += analysis.notes
    return "".join(f"\n{line}\n" for line in lines)


def resampled_units(analysis: Analysis) -> list[str]:
    """What the intervals of ``analysis`` resampled, in the order routes, seeds+routes, seeds, others."""
    found = {ci.method for ci in analysis.intervals.values()}
    known = [u for u in ("routes", "seeds+routes", "seeds") if u in found]
    return known + sorted(found - set(known))


def write_stats_csv(rows: list[dict], analysis: Analysis, path: Path, columns=TABLE3 + EXTRA) -> None:
    """One line per (metric, model, K): the cell's mean and interval, and its test against the reference.

    ``ci_method`` is what the interval resampled (``routes``, ``seeds+routes`` or ``seeds``); the test
    resamples routes (sign flips of whole routes): ``n_routes`` of them, holding ``n_pairs`` frames."""
    ref = f"{analysis.reference[0]}:{analysis.reference[1]}"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["metric", "model", "seq", "seeds", "reference", "mean", "ci_low", "ci_high", "ci_method",
             "ci_level", "n_pairs", "n_routes", "mean_diff", "p_value", "p_adjusted", "significant",
             "row_vs_ref", "family_size", "note"]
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
                    test, note = [""] * 8, "reference"
                elif c is None:
                    test, note = [""] * 8, analysis.untested.get(key, "")
                else:
                    significant = c.significant if c.family_size else ""
                    test = [c.n_pairs, c.n_routes, _num(c.mean_diff), _num(c.p_value), _num(c.p_adjusted),
                            significant, _direction(c.mean_diff, col), c.family_size]  # fmt: skip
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
            f"Holm-adjusted p <= {analysis.alpha:g}, paired sign-flip permutation test over the shared "
            "test routes"
        )
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path, columns=TABLE3 + EXTRA, analysis: Analysis | None = None) -> None:
    """comparison.csv: per metric mean, std, n and the bootstrap interval (empty where there is none; what
    it resampled is stats.csv's ``ci_method``)."""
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
    # on the first panel with a line: a sweep of nets without a camera has no Seg. IoU
    drawn = [ax for ax in axes[0] if ax.get_legend_handles_labels()[0]]
    if drawn:
        drawn[0].legend(fontsize=7)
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
    """All artefacts of a comparison (:data:`OUTPUT_FILES`, plus stats.csv with ``frames`` and
    camera_gain.csv when a blind model ran); their paths.

    ``frames`` (from :func:`load_frames` or MLflow) enables per-frame intervals, the tests against
    ``reference`` and stats.csv; without it the tables carry no markers and say why. ``missing`` items are
    ``(model, K, seed)`` or ``(model, K, seed, why)``; ``notes`` go under Table 3.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(results)
    analysis = analyse(results, frames, reference, TABLE3 + EXTRA, n_boot, n_perm, level, alpha, seed)
    md = TABLE3_TITLE + markdown_table3(rows, analysis=analysis) + legend(analysis) + missing_text(missing)
    gains = camera_gains(results, frames, level=level, n_boot=n_boot, seed=seed)
    md += markdown_gains(gains, level=level)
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
    if gains:
        paths["camera_gain.csv"] = write_gains_csv(gains, out / "camera_gain.csv")
    if frames is not None:
        paths["stats.csv"] = out / "stats.csv"
        write_stats_csv(rows, analysis, paths["stats.csv"])
    return list(paths.values())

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

Statistics (:mod:`seqdeepipc.compare.stats`), from the ``test_frames.csv`` beside each ``result.json`` (a sweep
folder) or logged as an artifact of each run (MLflow):

- the unit resampled is the test route (the ``route`` column of ``test_frames.csv``), not the frame:
  frames of one route are correlated;
- every cell gets a bootstrap interval of its mean (comparison.csv ``<metric>_ci_low/_ci_high``): test
  routes resampled (seeds too when the cell has >= 3 seeds), seeds alone when there are no per-frame
  values and >= 3 seeds (stats.csv ``ci_method``: ``routes``, ``seeds+routes``, ``seeds``);
- every row is compared with a reference row (``reference=model:K``, default the registry's proposed model
  at K = 3) by a paired sign-flip permutation test over test routes: on the test frames both share (the
  intersection of (route, stem); each frame's value averaged over the cell's seeds first) the
  differences are averaged per route, and whole routes are flipped. The family for Holm's correction is
  one metric: all rows against the reference in that column. A cell whose difference survives gets
  ``†``; the full numbers go to stats.csv.

Only metrics whose test value is the mean of the per-frame values (``FRAME_MEAN_METRICS``) get
per-frame statistics: ``seg_miou`` pools intersections and unions over the test set, so its per-frame
values estimate a different quantity.

One job per module: :mod:`.columns` (the tables' columns), :mod:`.cells` (the sweep's grid, its missing
cells, the reference row), :mod:`.collect` (reading a sweep folder or MLflow), :mod:`.analysis` (summaries,
intervals, tests), :mod:`.tables` (the files), :mod:`.parent_run` (logging them to the parent run),
:mod:`.command` (the command and its Hydra entry point, run by ``__main__``) and :mod:`.ui_links`
(``python -m seqdeepipc.compare.ui_links``: the MLflow UI's links to the runs and the comparison, ``make ui``).
"""

from seqdeepipc.compare.analysis import SIGNIFICANT, Analysis, Comparison, analyse, summarize
from seqdeepipc.compare.cells import (
    AXES,
    CELLS_TAG,
    Cell,
    default_reference,
    expected_grid,
    format_cells,
    grid_from_overrides,
    missing_cells,
    parse_cells,
    parse_reference,
)
from seqdeepipc.compare.collect import (
    FRAME_CSV,
    Collected,
    FrameTable,
    child_runs,
    collect_from_config,
    collect_mlflow,
    collect_sweep_dir,
    load_frames,
    load_sweep,
    read_frame_csv,
)
from seqdeepipc.compare.columns import CLOSED_LOOP, EXTRA, FRAME_MEAN_METRICS, TABLE3, Column
from seqdeepipc.compare.command import cli_argv, compare, default_out_dir, main
from seqdeepipc.compare.parent_run import log_to_parent
from seqdeepipc.compare.tables import (
    CLOSED_LOOP_TITLE,
    OUTPUT_FILES,
    OUTPUTS,
    TABLE2_TITLE,
    TABLE3_TITLE,
    best_rows,
    figure,
    latex_table2,
    latex_table3,
    legend,
    markdown_table2,
    markdown_table3,
    missing_text,
    plot_metrics,
    table2,
    write_csv,
    write_stats_csv,
    write_tables,
)

__all__ = [
    "AXES", "CELLS_TAG", "CLOSED_LOOP", "CLOSED_LOOP_TITLE", "EXTRA", "FRAME_CSV", "FRAME_MEAN_METRICS",
    "OUTPUTS", "OUTPUT_FILES", "SIGNIFICANT", "TABLE2_TITLE", "TABLE3", "TABLE3_TITLE",
    "Analysis", "Cell", "Collected", "Column", "Comparison", "FrameTable",
    "analyse", "best_rows", "child_runs", "cli_argv", "collect_from_config", "collect_mlflow",
    "collect_sweep_dir", "compare", "default_out_dir", "default_reference", "expected_grid", "figure",
    "format_cells", "grid_from_overrides", "latex_table2", "latex_table3", "legend", "load_frames",
    "load_sweep", "log_to_parent", "main", "markdown_table2", "markdown_table3", "missing_cells",
    "missing_text", "parse_cells", "parse_reference", "plot_metrics", "read_frame_csv", "summarize",
    "table2", "write_csv", "write_stats_csv", "write_tables",
]  # fmt: skip

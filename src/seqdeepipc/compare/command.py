"""``python -m seqdeepipc.compare``: collect the source the options name, write the tables and statistics,
log them to the sweep's parent run (the Hydra entry point is :func:`main`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

from seqdeepipc.compare.collect import Collected, collect_from_config
from seqdeepipc.compare.parent_run import log_to_parent
from seqdeepipc.compare.tables import write_tables
from seqdeepipc.config import hydra_main


def default_out_dir(cfg: DictConfig, collected: Collected) -> Path:
    """``out_dir``, else the sweep's folder, else ``<log_dir>/comparisons/<parent run or experiment>``."""
    if cfg.get("out_dir"):
        return Path(cfg.out_dir)
    if collected.sweep_dir is not None:
        return collected.sweep_dir
    return Path(cfg.paths.log_dir) / "comparisons" / str(collected.parent_run or cfg.experiment)


def compare(cfg: DictConfig) -> list[Path]:
    """Tables and statistics from a sweep folder or MLflow, written to the sweep folder (or ``out_dir``)
    and attached to the sweep's parent run."""
    collected = collect_from_config(cfg)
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
        from seqdeepipc.compare.ui_links import print_run_links

        print_run_links(str(cfg.tracking_uri), collected.parent_run)  # the UI, opened on comparison.md
    return paths


def cli_argv(argv: Sequence[str]) -> list[str]:
    """``experiment=NAME`` -> ``logger.experiment_name=NAME``: ``experiment`` is also a config group
    (conf/experiment/), so Hydra would read the issue's spelling as a group choice."""
    return [
        f"logger.experiment_name={a.split('=', 1)[1]}" if a.startswith("experiment=") else a for a in argv
    ]


@hydra_main("compare")
def main(cfg: DictConfig) -> None:
    compare(cfg)

"""``python -m seqdeepipc.study.closed_loop_cells sweep_dir=DIR [redo=true] [CLOSED-LOOP OVERRIDE ...]``: the
closed-loop score of every finished cell.

A sweep run without ``closed_loop=true`` has no closed-loop columns. This exports each finished cell's
best checkpoint and walks it through the test routes of the data it was trained on, exactly as
``closed_loop=true`` would have at the end of the job (:mod:`seqdeepipc.closed_loop.checkpoint`). It then
adds the ``test/cl_*`` metrics to the cell's ``result.json``, so ``python -m seqdeepipc.compare`` shows them.
Cells that already have them are skipped (``redo=true`` scores them again), so it can run while a sweep is
still going and again after. Every other ``key=value`` argument is a closed-loop override for every cell
(``episodes=10``, docs/closed_loop.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from omegaconf import MISSING, OmegaConf

from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError

RESULT = "result.json"


def pending_cells(sweep_dir: Path, redo: bool = False) -> list[Path]:
    """Cells of ``sweep_dir`` with a result and a best checkpoint but no closed-loop score yet."""
    from seqdeepipc.closed_loop.checkpoint import CLOSED_LOOP_METRICS

    key = CLOSED_LOOP_METRICS["score"]
    out = []
    for cell in sorted(p for p in sweep_dir.iterdir() if (p / RESULT).is_file()):
        if not (cell / "checkpoints" / "best.ckpt").is_file():
            raise FileNotFoundError(
                f"{cell / 'checkpoints' / 'best.ckpt'}: the cell has a result but no best checkpoint"
            )
        if redo or key not in json.loads((cell / RESULT).read_text()).get("metrics", {}):
            out.append(cell)
    return out


def score_cell(cell: Path, overrides: list[str]) -> dict[str, float]:
    """Export, walk and record one cell; returns the ``test/cl_*`` metrics it added."""
    from seqdeepipc.closed_loop.checkpoint import run_closed_loop

    cfg = OmegaConf.load(cell / "config.yaml")
    cfg.closed_loop_overrides = list(overrides)
    metrics = run_closed_loop(cfg, str(cell / "checkpoints" / "best.ckpt"), cell)
    result = json.loads((cell / RESULT).read_text())
    result.setdefault("metrics", {}).update(metrics)
    (cell / RESULT).write_text(json.dumps(result, indent=2, sort_keys=True))
    return metrics


@dataclass
class CellsConfig:
    PASSTHROUGH: ClassVar[str] = "closed_loop"  # every other key=value argument: a closed-loop override
    sweep_dir: str = MISSING  # a sweep folder (logs/sweeps/<id>)
    redo: bool = False  # score cells that already have a closed-loop score again
    closed_loop: list[str] = field(default_factory=list)  # overrides of python -m seqdeepipc.closed_loop


@hydra_main("study.closed_loop_cells", schema=CellsConfig)
def main(cfg: CellsConfig) -> None:
    sweep_dir = Path(cfg.sweep_dir)
    if not sweep_dir.is_dir():
        raise InputError(f"sweep_dir={sweep_dir}: not a folder")
    cells = pending_cells(sweep_dir, cfg.redo)
    print(f"{sweep_dir}: {len(cells)} cell(s) to score")
    for n, cell in enumerate(cells, 1):
        metrics = score_cell(cell, list(cfg.closed_loop))
        scores = ", ".join(f"{k.removeprefix('test/')} {v:.1f}" for k, v in metrics.items())
        print(f"[{n}/{len(cells)}] {cell.name}: {scores}", flush=True)


if __name__ == "__main__":
    main()

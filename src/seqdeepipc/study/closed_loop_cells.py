"""``python -m seqdeepipc.study.closed_loop_cells SWEEP_DIR``: the closed-loop score of every finished cell.

A sweep run without ``closed_loop=true`` has no closed-loop columns. This exports each finished cell's
best checkpoint and walks it through the test routes of the data it was trained on, exactly as
``closed_loop=true`` would have at the end of the job (:mod:`seqdeepipc.closed_loop.checkpoint`). It then
adds the ``test/cl_*`` metrics to the cell's ``result.json``, so ``python -m seqdeepipc.compare`` shows them.
Cells that already have them are skipped, so it can run while a sweep is still going and again after.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from omegaconf import OmegaConf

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m seqdeepipc.study.closed_loop_cells", description=__doc__)
    ap.add_argument("sweep_dir", type=Path, help="a sweep folder (logs/sweeps/<id>)")
    ap.add_argument(
        "--redo", action="store_true", help="score cells that already have a closed-loop score again"
    )
    ap.add_argument(
        "overrides",
        nargs="*",
        help="closed-loop overrides for every cell, e.g. episodes=10 (docs/closed_loop.md)",
    )
    a = ap.parse_args(argv)
    if not a.sweep_dir.is_dir():
        ap.error(f"{a.sweep_dir}: not a folder")
    cells = pending_cells(a.sweep_dir, a.redo)
    print(f"{a.sweep_dir}: {len(cells)} cell(s) to score")
    for n, cell in enumerate(cells, 1):
        metrics = score_cell(cell, a.overrides)
        scores = ", ".join(f"{k.removeprefix('test/')} {v:.1f}" for k, v in metrics.items())
        print(f"[{n}/{len(cells)}] {cell.name}: {scores}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

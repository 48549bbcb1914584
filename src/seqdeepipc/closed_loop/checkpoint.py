"""The closed loop of a training checkpoint: export it and walk it through the synthetic world.

``closed_loop=true`` runs it at the end of a training job (``seqdeepipc.train``), and
``python -m seqdeepipc.study.closed_loop_cells`` on the finished cells of a sweep; the metrics come back
under the ``test/cl_*`` keys the job's ``result.json`` and MLflow run get.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from omegaconf import DictConfig

CLOSED_LOOP_METRICS = {  # closed_loop.json metric -> the key this run's result and MLflow get
    "score": "test/cl_score",
    "route_completion_pct": "test/cl_completion",
    "success_rate_pct": "test/cl_success",
    "infractions_per_100m": "test/cl_infractions_per_100m",
}


def run_closed_loop(cfg: DictConfig, ckpt: str, out_dir: Path) -> dict[str, float]:
    """Export the best checkpoint and walk it through the synthetic world (``closed_loop=true``).

    Runs in a subprocess: the closed loop is a Hydra app of its own and this job already holds Hydra.
    """
    from seqdeepipc.export.source import source_from_checkpoint
    from seqdeepipc.export.writer import export

    artifact_dir = out_dir / "export"
    export(source_from_checkpoint(ckpt), artifact_dir, formats=("torchscript",), log_to_mlflow=False)
    cl_dir = out_dir / "closed_loop"
    cmd = [
        sys.executable, "-m", "seqdeepipc.closed_loop", f"artifact={artifact_dir}", f"data.root={cfg.data.root}",
        f"out_dir={cl_dir}", f"paths.root_dir={cfg.paths.root_dir}", "mlflow=false", "pictures.gif_episodes=0",
        *[str(o) for o in cfg.get("closed_loop_overrides", [])],
    ]  # fmt: skip
    subprocess.run(cmd, check=True)
    summary = json.loads((cl_dir / "closed_loop.json").read_text())["metrics"]
    return {key: float(summary[name]) for name, key in CLOSED_LOOP_METRICS.items() if name in summary}

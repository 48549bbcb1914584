"""``make demo``: the main job on the embedded default.

Trains the default model (the paper's own, Seq-DeepIPC) with K = 3 under ``profile=demo`` (the quick
profile's fast path, sized to fit 15 minutes on 2 cores, ``conf/profile/demo.yaml``; with the fixes of
docs/variants.md that the model has: the control heads' dead-ReLU fix and the route points in the GRU's
range, ``FIXES``) on the synthetic dataset,
tests it on the held-out routes, sets its test metrics beside the trivial baselines (mean waypoints, mean
control, majority class, mean depth; fitted on the training routes) in a table and a bar chart
(``<run>/baselines.png``), exports the best checkpoint to TorchScript for the robot (``<run>/export``,
also logged to the run), and prints the metrics and where the run is in MLflow. Extra ``key=value`` arguments are passed
to ``seqdeepipc.train`` (e.g. ``python -m seqdeepipc.demo model=<name>``); ``paths.*`` ones also to the
export. ONNX is left to ``make export`` (the parity check often refuses it on CPU builds).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from seqdeepipc.compare.ui_links import print_run_links
from seqdeepipc.config import compose_train, hydra_main, with_defaults
from seqdeepipc.training.tracking import RUN_KIND_ENV

DEFAULTS = ["seq=3", "profile=demo"]  # the model: train.yaml's default
# docs/variants.md's fixes, for the models that have the switch, unless it is given: with the authors' ReLU
# heads a unit that is off stays at -1, and with route points tens of metres away in metres the GRU's
# rollout starts far outside its range; the short demo would show heads that never learnt
FIXES = {"control_activation": "sigmoid", "route_point_scale": 10.0}


def compare_to_baselines(cfg, result: dict, run_dir: Path, minutes: float) -> None:
    """Print the learning check's table for this run beside the trivial baselines, on how many heads it
    beats them, and draw its bars into ``<run>/baselines.png``."""
    from hydra.utils import instantiate

    from seqdeepipc import learning_check as check
    from seqdeepipc.training.baseline_ratios import save_baseline_ratios
    from seqdeepipc.training.baselines import trivial_baselines

    baseline = trivial_baselines(
        instantiate(cfg.data), float(cfg.variant.turn_sign), bool(cfg.variant.pid_reset_per_route)
    )
    row = {"model": f"{result['model']} K={result['seq']}", "metrics": result["metrics"], "minutes": minutes}
    print("\nBeside the trivial baselines (test routes):\n" + check.table([row], baseline))
    figure = save_baseline_ratios(
        [row], baseline, check.JUDGED, check.HIGHER_IS_BETTER, check.CLEAR_MARGIN, run_dir / "baselines.png"
    )
    print(f"bar chart: {figure}")
    verdicts = {
        c: check.verdict(c, result["metrics"][f"test/{c}"], baseline[f"test/{c}"])
        for c in check.JUDGED
        if f"test/{c}" in result["metrics"] and f"test/{c}" in baseline
    }
    beaten = [c for c, v in verdicts.items() if v != "✗"]
    print(
        f"beats the trivial baselines on {len(beaten)} of its {len(verdicts)} heads ({', '.join(verdicts)})"
    )


def newest_result(log_dir: Path, since: float) -> Path:
    results = [p for p in log_dir.glob("runs/*/*/result.json") if p.stat().st_mtime >= since]
    if not results:
        raise FileNotFoundError(f"no result.json under {log_dir}/runs written by this demo")
    return max(results, key=lambda p: p.stat().st_mtime)


@dataclass
class DemoConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every key=value argument: a training override
    train: list[str] = field(default_factory=list)  # training overrides, after DEFAULTS (model=, seq=, ...)


def demo_overrides(argv: list[str]) -> list[str]:
    """The training overrides: DEFAULTS, then the FIXES the chosen model has, then what the user gave."""
    overrides = with_defaults(DEFAULTS, argv)
    net = compose_train(overrides).model.net
    return with_defaults([f"model.net.{k}={v}" for k, v in FIXES.items() if k in net], overrides)


@hydra_main("demo", schema=DemoConfig)
def main(cfg: DemoConfig) -> int:
    argv = list(cfg.train)
    overrides = demo_overrides(argv)
    started = time.time()
    cmd = [sys.executable, "-m", "seqdeepipc.train", *overrides]
    print("$", " ".join(cmd), flush=True)
    rc = subprocess.call(cmd, env={**os.environ, RUN_KIND_ENV: "demo"})  # tagged kind=demo for ui_links
    if rc != 0:
        return rc
    cfg = compose_train(overrides)
    result_path = newest_result(Path(cfg.paths.log_dir), started)
    result = json.loads(result_path.read_text())
    print(f"\n{result['model']} K={result['seq']} seed={result['seed']} variant={result['variant']}"
          f"  ({result['n_params']:,} parameters)")  # fmt: skip
    for key in sorted(k for k in result["metrics"] if k.startswith("test/")):
        print(f"  {key:26s} {result['metrics'][key]:.4f}")
    run_dir = result_path.parent
    if "test/wp_mae" in result["metrics"] or "test/ctrl_mae" in result["metrics"]:
        compare_to_baselines(cfg, result, run_dir, (time.time() - started) / 60)
    export_cmd = [
        sys.executable, "-m", "seqdeepipc.export", f"ckpt_path={run_dir / 'checkpoints' / 'best.ckpt'}",
        f"out_dir={run_dir / 'export'}", "format=torchscript", *[a for a in argv if a.startswith("paths.")],
    ]  # fmt: skip
    print("\n$", " ".join(export_cmd), flush=True)
    rc = subprocess.call(export_cmd)
    if rc != 0:
        return rc
    print(f"\nrun folder: {run_dir}")
    print(f"robot artifact: {run_dir / 'export'} (TorchScript + manifest.json; see docs/deploy.md)")
    if result.get("mlflow_run_id"):
        print(f"MLflow run: {result['mlflow_run_id']}")
        print_run_links(cfg.logger.get("tracking_uri"), result["mlflow_run_id"])
    return 0


if __name__ == "__main__":
    main()

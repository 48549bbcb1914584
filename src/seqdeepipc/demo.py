"""``make demo``: the main job on the embedded default.

Trains the default model (the paper's own, Seq-DeepIPC) with K = 3 under ``profile=demo`` (the quick
profile shortened to fit 15 minutes on 2 cores, ``conf/profile/demo.yaml``) on the synthetic dataset,
tests it on the held-out routes, exports the best checkpoint to TorchScript for the robot
(``<run>/export``, also logged to the run), and prints the metrics and where the run is in MLflow. Extra ``key=value`` arguments are passed
to ``seqdeepipc.train`` (e.g. ``python -m seqdeepipc.demo model=<name>``); ``paths.*`` ones also to the
export. ONNX is left to ``make export`` (the parity check often refuses it on CPU builds).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from seqdeepipc.config import compose_train
from seqdeepipc.study.ui_links import print_run_links
from seqdeepipc.training.tracking import RUN_KIND_ENV

DEFAULTS = ["seq=3", "profile=demo"]  # the model: train.yaml's default


def newest_result(log_dir: Path, since: float) -> Path:
    results = [p for p in log_dir.glob("runs/*/*/result.json") if p.stat().st_mtime >= since]
    if not results:
        raise FileNotFoundError(f"no result.json under {log_dir}/runs written by this demo")
    return max(results, key=lambda p: p.stat().st_mtime)


def with_defaults(defaults: list[str], argv: list[str]) -> list[str]:
    """``defaults`` (``key=value``) whose key ``argv`` does not set, then ``argv``."""
    keys = {a.split("=", 1)[0] for a in argv}
    return [d for d in defaults if d.split("=", 1)[0] not in keys] + argv


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(
            f"usage: python -m seqdeepipc.demo [TRAINING OVERRIDE ...]\n\n{__doc__.strip()}\n\n"
            f"Defaults: {' '.join(DEFAULTS)}. Every argument is a training override (key=value of "
            "python -m seqdeepipc.train, e.g. model=<name> seq=1 trainer.max_epochs=5; "
            "python -m seqdeepipc.train --help lists them)."
        )
        return 0
    overrides = with_defaults(DEFAULTS, argv)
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
    raise SystemExit(main(sys.argv[1:]))

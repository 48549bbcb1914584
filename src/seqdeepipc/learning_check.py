"""``make learn``: train every model with ``profile=quick`` and set its test metrics beside trivial
baselines (mean waypoints / mean control / majority class / mean depth). A model that has learnt
something beats them clearly. Extra ``key=value`` arguments go to every training run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from .baselines import trivial_baselines
from .config import CONF_DIR
from .demo import newest_result

MODELS = ("seq_deepipc", "deepipc", "aim_mt", "huang")
COLUMNS = ("seg_iou", "seg_miou", "depth_mae", "wp_mae", "ctrl_mae", "ctrl_mae_blended")
HIGHER_IS_BETTER = {"seg_iou", "seg_miou"}


def run_model(model: str, extra: list[str]) -> dict:
    started = time.time()
    cmd = [sys.executable, "-m", "seqdeepipc.train", f"model={model}", "seq=3", "profile=quick", *extra]
    print("$", " ".join(cmd), flush=True)
    if subprocess.call(cmd) != 0:
        return {"model": model, "metrics": {}, "failed": True}
    return json.loads(newest_result(Path("logs"), started).read_text())


def table(results: list[dict], baseline: dict[str, float]) -> str:
    lines = ["| model | " + " | ".join(COLUMNS) + " |", "|---|" + "---:|" * len(COLUMNS)]
    for r in results:
        cells = []
        for c in COLUMNS:
            v = r["metrics"].get(f"test/{c}")
            base = baseline.get(f"test/{c}")
            if v is None:
                cells.append("–")
                continue
            better = base is None or (v > base if c in HIGHER_IS_BETTER else v < base)
            cells.append(f"{v:.4f}" + ("" if better else " ✗"))
        name = r["model"] + (" (failed)" if r.get("failed") else "")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    cells = [f"{baseline[f'test/{c}']:.4f}" if f"test/{c}" in baseline else "–" for c in COLUMNS]
    lines.append("| trivial baseline | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n✗ = not better than the trivial baseline\n"


def main(argv: list[str]) -> int:
    models = MODELS
    extra = []
    for a in argv:
        if a.startswith("models="):
            models = tuple(a.split("=", 1)[1].split(","))
        else:
            extra.append(a)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "train", overrides=["profile=quick", "seq=3", "paths.root_dir=" + str(Path.cwd()), *extra]
        )
    baseline = trivial_baselines(instantiate(cfg.data))
    results = [run_model(m, extra) for m in models]
    text = table(results, baseline)
    out = Path("logs") / "learning_check.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print("\n" + text + f"\nwritten to {out}")
    return 0 if not any(r.get("failed") for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

"""``make learn``: train every model with ``profile=quick`` and set its test metrics beside trivial
baselines (mean waypoints / mean control / majority class / mean depth). A model that has learnt
something beats them clearly (by ``CLEAR_MARGIN``); the exit status is 1 unless every model does on every
metric it has.

``models=a,b`` picks models; ``jobs=N`` trains N models at once (each with cpu_count / N torch threads
and one loader worker: on a 2-core CPU two single-threaded runs do 15-40 % more work than one run with
two threads); other ``key=value`` arguments go to every training run. Each run's output goes to
``<paths.log_dir>/learning_check/<model>.log``; the table to ``<paths.log_dir>/learning_check.md`` and a bar chart of the
ratios to the baselines to ``learning_check.png`` beside it whenever a model finishes.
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

from hydra.utils import instantiate

from seqdeepipc.config import compose_train, hydra_main, with_defaults
from seqdeepipc.errors import InputError
from seqdeepipc.nets.registry import get_spec, list_models
from seqdeepipc.training.baseline_ratios import save_baseline_ratios
from seqdeepipc.training.baselines import reference_baselines
from seqdeepipc.training.metrics import METRICS
from seqdeepipc.training.tracking import prepare_store

DEFAULTS = ["seq=1", "profile=quick", "trainer.max_epochs=20"]  # each can be overridden: ARGS="seq=3"
# the metrics spec: the titled metrics are shown, the learnt outputs' are judged
COLUMNS = tuple(m.name for m in METRICS if m.title)
HIGHER_IS_BETTER = {m.name for m in METRICS if m.higher_is_better}
JUDGED = tuple(m.name for m in METRICS if m.title and m.judged)


class Run:
    """One training subprocess; its run folder ends in a suffix unique to this check and model."""

    def __init__(self, model: str, overrides: list[str], threads: int | None, log_dir: Path) -> None:
        self.model, self.started, self.log_dir = model, time.time(), log_dir
        self.suffix = f"learn{os.getpid()}-{model}"
        env = dict(os.environ, SEQDEEPIPC_RUN_SUFFIX=self.suffix)
        if threads is not None:
            env["OMP_NUM_THREADS"] = str(threads)
        cmd = [sys.executable, "-m", "seqdeepipc.train", f"model={model}", *overrides]
        self.log = log_dir / "learning_check" / f"{model}.log"
        self.log.parent.mkdir(parents=True, exist_ok=True)
        print(f"[learn] {model}: started (output in {self.log})\n  $ {' '.join(cmd)}", flush=True)
        with self.log.open("w") as out:
            self.proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)

    def result(self) -> dict:
        minutes = (time.time() - self.started) / 60
        found = sorted(self.log_dir.glob(f"runs/{self.model}-K*/*-{self.suffix}/result.json"))
        if self.proc.returncode != 0 or not found:
            print(f"[learn] {self.model}: FAILED after {minutes:.1f} min (see {self.log})", flush=True)
            return {"model": self.model, "metrics": {}, "failed": True, "minutes": minutes}
        print(f"[learn] {self.model}: finished in {minutes:.1f} min", flush=True)
        return {**json.loads(found[-1].read_text()), "model": self.model, "minutes": minutes}


def run_all(models: tuple[str, ...], overrides: list[str], jobs: int, log_dir: Path, on_result) -> list[dict]:
    """Train ``models``, ``jobs`` at a time; ``on_result(results)`` after each; results in ``models`` order."""
    threads = max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None
    if jobs > 1 and not any(o.startswith("data.num_workers=") for o in overrides):
        overrides = [*overrides, "data.num_workers=1"]
    # the registry's relative training cost: the longest start first
    queue = sorted(models, key=lambda m: -get_spec(m).cost) if jobs > 1 else list(models)
    running: list[Run] = []
    done: dict[str, dict] = {}
    while queue or running:
        while queue and len(running) < jobs:
            running.append(Run(queue.pop(0), overrides, threads, log_dir))
        time.sleep(2.0)
        for run in [r for r in running if r.proc.poll() is not None]:
            running.remove(run)
            done[run.model] = run.result()
            on_result([done[m] for m in models if m in done])
    return [done[m] for m in models]


CLEAR_MARGIN = 0.2  # "clearly better": at least 20 % lower error (or 20 % higher IoU) than the baseline
# what the camera must be worth: a camera model's error this much below the no-camera trees' (issue 24)
CAMERA_MARGINS = {"wp_mae": 0.2, "ctrl_mae": 0.1}


def verdict(metric: str, value: float, base: float) -> str:
    """✓ clearly better, ~ better by less than CLEAR_MARGIN, ✗ not better than the trivial baseline."""
    if metric in HIGHER_IS_BETTER:
        gain = value / base - 1.0 if base > 0 else float("inf")
    else:
        gain = 1.0 - value / base if base > 0 else -float("inf")
    return "✓" if gain >= CLEAR_MARGIN else ("~" if gain > 0 else "✗")


def table(results: list[dict], baseline: dict[str, float], trees: dict[str, float] | None = None) -> str:
    """Markdown: one row per model (value, ratio to the baseline, verdict), then the baseline row, the blind
    trees' row and (with ``trees``) each model's camera gain over the trees."""
    lines = ["| model | " + " | ".join(COLUMNS) + " | minutes |", "|---|" + "---:|" * (len(COLUMNS) + 1)]
    for r in results:
        cells = []
        for c in COLUMNS:
            v = r["metrics"].get(f"test/{c}")
            base = baseline.get(f"test/{c}")
            if v is None:
                cells.append("–")
            elif base is None:
                cells.append(f"{v:.4f}")
            else:
                mark = f" {verdict(c, v, base)}" if c in JUDGED else ""
                cells.append(f"{v:.4f} ({v / base:.2f}×){mark}")
        name = r["model"] + (" (failed)" if r.get("failed") else "")
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {r.get('minutes', float('nan')):.1f} |")
    cells = [f"{baseline[f'test/{c}']:.4f}" if f"test/{c}" in baseline else "–" for c in COLUMNS]
    lines.append("| trivial baseline | " + " | ".join(cells) + " | |")
    if trees:
        cells = [f"{trees[f'test/{c}']:.4f}" if f"test/{c}" in trees else "–" for c in COLUMNS]
        lines.append("| no-camera trees ([rp1, rp2, speed, command]) | " + " | ".join(cells) + " | |")
    return "\n".join(lines) + (
        "\n\n(ratio to the trivial baseline) ✓ clearly better (by ≥ 20 %), ~ better by less, ✗ not better.\n"
        "ctrl_mae_blended: the baseline cell is the authors' PID on the TRUE waypoints (the blend's reference;\n"
        "the PID is a fixed-gain controller, not a model of the joystick), shown as a ratio, not judged.\n"
        + command_reference(baseline)
        + (camera_gain(results, trees) if trees else "")
    )


def camera_gain(results: list[dict], trees: dict[str, float]) -> str:
    """Markdown: each model's error below the no-camera trees' (1 - model / trees) and whether it clears
    ``CAMERA_MARGINS``: what seeing the scene adds to the route points, speed and command."""
    cols = [c for c in CAMERA_MARGINS if f"test/{c}" in trees]
    lines = [
        "\nCamera gain over the no-camera trees (1 − model / trees; ✓ at ≥ "
        + ", ".join(f"{CAMERA_MARGINS[c]:.0%} in {c}" for c in cols)
        + "):\n",
        "| model | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * len(cols),
    ]
    for r in results:
        cells = []
        for c in cols:
            v = r["metrics"].get(f"test/{c}")
            if v is None:
                cells.append("–")
                continue
            gain = 1.0 - v / trees[f"test/{c}"]
            cells.append(f"{gain:+.1%} " + ("✓" if gain >= CAMERA_MARGINS[c] else "✗"))
        lines.append(f"| {r['model']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def command_reference(baseline: dict[str, float]) -> str:
    """The line on what the command alone gives (Huang et al.'s control sees nothing else of the route)."""
    ref, mean = baseline.get("test/ctrl_mae_command"), baseline.get("test/ctrl_mae")
    if ref is None or mean is None:
        return ""
    return (
        f"ctrl_mae from the command alone (the mean control per command, Huang et al.'s only route input):\n"
        f"{ref:.4f} ({ref / mean:.2f}× the mean control).\n"
    )


def all_clear(results: list[dict], baseline: dict[str, float]) -> bool:
    """Every model finished and beats every baseline it has a metric for by the clear margin."""
    for r in results:
        if r.get("failed"):
            return False
        for c in JUDGED:
            v, base = r["metrics"].get(f"test/{c}"), baseline.get(f"test/{c}")
            if v is not None and base is not None and verdict(c, v, base) != "✓":
                return False
    return True


@dataclass
class LearningCheckConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every other key=value argument: a training override
    models: list[str] | None = None  # the models to train; null = the registry's study models
    jobs: int = 1  # models trained at once (each with cpu_count / jobs torch threads, one loader worker)
    train: list[str] = field(default_factory=list)  # training overrides, after DEFAULTS (seq=3 wins)


@hydra_main("learning_check", schema=LearningCheckConfig)
def main(cfg: LearningCheckConfig) -> int:
    """The check; its exit status is 0 when every model beats every baseline it has clearly."""
    models = tuple(list_models(study_only=True) if cfg.models is None else cfg.models)
    jobs, extra = cfg.jobs, list(cfg.train)
    unknown = [m for m in models if m not in list_models()]
    if unknown or not models:
        raise InputError(f"models={','.join(models)}: expected some of {', '.join(list_models())}")
    if jobs < 1:
        raise InputError(f"jobs={jobs}: expected >= 1")
    overrides = with_defaults(DEFAULTS, extra)
    cfg = compose_train(overrides)
    log_dir = Path(cfg.paths.log_dir)  # where the training runs write (paths.* overrides included)
    print(
        "[learn] trivial baselines and no-camera trees: fitting on the training routes, scoring on the test routes",
        flush=True,
    )
    references = reference_baselines(
        instantiate(cfg.data), float(cfg.variant.turn_sign), bool(cfg.variant.pid_reset_per_route)
    )
    baseline, trees = references["trivial"], references["no-camera trees"]
    out = log_dir / "learning_check.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"Learning check: {' '.join(overrides)}\n\n"

    def write(results: list[dict]) -> None:  # after every model: a stopped check keeps what finished
        out.write_text(header + table(results, baseline, trees))
        save_baseline_ratios(
            results, baseline, JUDGED, HIGHER_IS_BETTER, CLEAR_MARGIN, out.with_suffix(".png")
        )

    prepare_store(cfg.logger.get("tracking_uri") if cfg.get("logger") else None)  # before parallel runs
    results = run_all(models, overrides, jobs, log_dir, write)
    print("\n" + out.read_text() + f"\nwritten to {out}")
    return 0 if all_clear(results, baseline) else 1


if __name__ == "__main__":
    main()

"""The no-camera trees as rows of a finished sweep: what a policy without a camera reaches on its frames.

``python -m seqdeepipc.study.trees_cells sweep_dir=DIR`` fits the learning check's gradient-boosted trees
on [rp1, rp2, speed, command] (``training.baselines.BlindTrees``) for every K the sweep's cells have, with
the data options of a finished cell of that K (its ``config.yaml``: the same data root, windows, sizes and
split), scores them on that cell's test windows with the networks' metrics, and writes per K
``<DIR>/_trees/trees-K<K>.csv`` (one row per test frame, as a job's ``test_frames.csv``). Then, for every
camera cell, its gain over the trees, ``trees - model`` per frame (the model's seeds averaged first) with
the percentile bootstrap over test routes, as the comparison's camera gain over the blind net
(``compare.camera_gain``): ``<DIR>/trees.md`` and ``trees_gain.csv``. The trees are deterministic for a
seed; they do not depend on the sweep's seeds.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import MISSING, OmegaConf
from tqdm import tqdm

from seqdeepipc.compare.camera_gain import GAIN_METRICS, Gain, frame_gain, markdown_gains, write_gains_csv
from seqdeepipc.compare.collect import FrameTable, load_frames, read_frame_csv
from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError
from seqdeepipc.nets.registry import display_name, get_spec, list_models, table_order
from seqdeepipc.training.baselines import BlindTrees

TREES_DIR = "_trees"


@dataclass
class TreesCellsConfig:
    sweep_dir: str = MISSING  # a sweep folder (logs/sweeps/<id>) with finished cells
    seed: int = 0  # the trees' random_state
    n_boot: int = 10_000  # bootstrap resamples of the test routes
    level: float = 0.95  # the intervals' level
    progress: bool = True  # a progress bar over the training and test windows


def cell_configs(sweep_dir: Path) -> dict[int, Path]:
    """One finished cell's ``config.yaml`` per K of the sweep (the first by folder name)."""
    found: dict[int, Path] = {}
    for result in sorted(sweep_dir.glob("*/result.json")):
        k = int(json.loads(result.read_text())["seq"])
        if k not in found and (result.parent / "config.yaml").is_file():
            found[k] = result.parent / "config.yaml"
    if not found:
        raise InputError(f"sweep_dir={sweep_dir}: no finished cell (a result.json beside a config.yaml)")
    return found


def fit_and_score(config_yaml: Path, seed: int, progress: bool) -> tuple[dict[str, float], list[dict]]:
    """The trees fitted on the training windows of that cell's data config, scored on its test windows:
    (test metrics, one row per test frame: route, stem and the per-frame metrics)."""
    data_cfg = OmegaConf.load(config_yaml).data
    datamodule = instantiate(data_cfg)
    trees = BlindTrees(seed)
    datamodule.setup("fit")
    for batch in tqdm(
        datamodule.train_dataloader(), desc=f"trees: fit ({config_yaml.parent.name})", disable=not progress
    ):
        trees.observe(batch)
    trees.fit()
    datamodule.setup("test")
    rows: list[dict] = []
    for batch in tqdm(datamodule.test_dataloader(), desc="trees: test", disable=not progress):
        trees.update(batch)  # no_grad; the per-frame values stay in the metrics' frame_values
        frame = {k: v.tolist() for k, v in trees.metrics.frame_values.items()}
        rows += [
            {"route": m["route"], "stem": m["stem"], **{k: v[i] for k, v in frame.items()}}
            for i, m in enumerate(batch["meta"])
        ]
    return trees.compute(), rows


def write_rows(rows: list[dict], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = [c for c in rows[0] if c not in ("route", "stem")]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["route", "stem", *columns])
        writer.writeheader()
        writer.writerows(rows)
    return path


def gains_over(
    trees: dict[int, FrameTable],
    frames: dict[tuple[str, int, int], FrameTable],
    level: float,
    n_boot: int,
    seed: int,
) -> dict[tuple[str, int, str], Gain]:
    """``{(model, K, metric): Gain}``: trees − model per frame (``compare.camera_gain.frame_gain``)."""
    camera = {m for m in list_models() if get_spec(m).camera}
    cells: dict[tuple[str, int], list[FrameTable]] = {}
    for (model, k, _), table in sorted(frames.items()):
        if model in camera and k in trees:
            cells.setdefault((model, k), []).append(table)
    out = {}
    for (model, k), tables in cells.items():
        for metric in GAIN_METRICS:
            mine = [t for t in tables if metric in t.values]
            if mine and metric in trees[k].values:
                gain = frame_gain(mine, [trees[k]], metric, level, n_boot, seed)
                if gain is not None:
                    out[(model, k, metric)] = gain
    return out


def relative_lines(gains: dict[tuple[str, int, str], Gain], scores: dict[int, dict[str, float]]) -> list[str]:
    """The gains as a share of the trees' error (the learning check's ``1 - model / trees``)."""
    lines = ["", "| Model | K | " + " | ".join(f"{m} vs trees" for m in GAIN_METRICS) + " |",
             "|---|---:|" + "---:|" * len(GAIN_METRICS)]  # fmt: skip
    for model, k in sorted({(m, k) for m, k, _ in gains}, key=lambda c: (table_order(c[0]), c[1])):
        cells = []
        for metric in GAIN_METRICS:
            g, base = gains.get((model, k, metric)), scores[k].get(f"test/{metric}")
            cells.append("–" if g is None or not base else f"{100 * g.mean / base:+.1f} %")
        lines.append(f"| {display_name(model)} | {k} | " + " | ".join(cells) + " |")
    return lines


def trees_report(
    sweep_dir: Path, seed: int = 0, n_boot: int = 10_000, level: float = 0.95, progress: bool = True
) -> Path:
    """Fit, score and compare (module docstring); returns ``<sweep_dir>/trees.md``."""
    scores: dict[int, dict[str, float]] = {}
    tables: dict[int, FrameTable] = {}
    for k, config_yaml in sorted(cell_configs(sweep_dir).items()):
        scores[k], rows = fit_and_score(config_yaml, seed, progress)
        tables[k] = read_frame_csv(write_rows(rows, sweep_dir / TREES_DIR / f"trees-K{k}.csv"))
    gains = gains_over(tables, load_frames(sweep_dir), level, n_boot, seed)
    lines = ["## The no-camera trees (gradient-boosted trees on [rp1, rp2, speed, command])", "",
             "| K | test frames | wp_mae | ctrl_mae |", "|---:|---:|---:|---:|"]  # fmt: skip
    for k in sorted(scores):
        lines.append(
            f"| {k} | {len(tables[k].keys)} | {scores[k]['test/wp_mae']:.4f} | {scores[k]['test/ctrl_mae']:.4f} |"
        )
    text = (
        "\n".join(lines)
        + "\n"
        + markdown_gains(gains, level=level, reference="the trees' error")
        + "\n".join(relative_lines(gains, scores))
        + "\n"
    )
    write_gains_csv(gains, sweep_dir / "trees_gain.csv")
    (sweep_dir / "trees.md").write_text(text)
    return sweep_dir / "trees.md"


@hydra_main("study.trees_cells", schema=TreesCellsConfig)
def main(cfg: TreesCellsConfig) -> None:
    sweep_dir = Path(cfg.sweep_dir)
    if not sweep_dir.is_dir():
        raise InputError(f"sweep_dir={sweep_dir}: not a folder")
    path = trees_report(sweep_dir, cfg.seed, cfg.n_boot, cfg.level, cfg.progress)
    print(path.read_text())
    print(f"written: {path}, {sweep_dir / 'trees_gain.csv'}, {sweep_dir / TREES_DIR}/")


if __name__ == "__main__":
    main()

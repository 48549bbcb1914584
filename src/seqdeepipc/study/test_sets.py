"""``python -m seqdeepipc.study.test_sets sweep_dir=DIR sets.NAME=ROOT [sets.NAME=ROOT ...]``: a sweep's cells
on other test sets.

Each finished cell's best checkpoint is tested (``python -m seqdeepipc.evaluate``) on the test routes of
every dataset ``ROOT``, into ``<cell>/test_sets/<NAME>/`` (skipped when already there). The point is an
evaluation ablation: the same worlds and walks written with different sensor-realism options
(``make data DATA=data/study-clean ROUTES=0,0,5 REALISM=none``) show which imperfection a longer
sequence copes with. Then, per model and test set, the cells of the second K of ``seq=LOW,HIGH`` (1,3)
are compared with those of the first: the mean difference over the test frames both have (each K's per-frame values averaged
over its seeds first) and a paired sign-flip test over the test routes (per-route mean differences:
frames of a route are correlated in time, so whole routes are flipped; with R routes the smallest p is
2 / 2^R). Each set is also compared with the reference set (``reference=``, the first one by default),
per model and K, in the same way. The results go to ``<SWEEP_DIR>/test_sets.md``, ``test_sets.csv``
and ``test_sets.png`` (K) and ``test_sets_vs_<reference>.csv``.

``sets.NAME=ROOT@blank_camera`` tests on ROOT with the camera inputs blanked (``seqdeepipc.training.probes``):
against the set as written, it shows what each head owes to the camera.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from omegaconf import MISSING

from seqdeepipc.compare import stats
from seqdeepipc.compare.collect import FRAME_CSV, read_frame_csv
from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError
from seqdeepipc.training.probes import PROBES

RESULT = "result.json"
DEFAULT_METRICS = ("ctrl_mae", "ctrl_mae_x", "ctrl_mae_y", "ctrl_mae_theta", "wp_mae", "seg_iou")


class EvalSet(NamedTuple):
    root: Path
    probe: str | None  # an evaluation probe (``training.probes``), None for the frames as written


@dataclass
class EvalSetsConfig:
    sweep_dir: str = MISSING  # a sweep folder (logs/sweeps/<id>)
    sets: dict[str, str] = field(
        default_factory=dict
    )  # NAME: ROOT or ROOT@PROBE, in order (the first: the reference)
    metrics: list[str] = field(
        default_factory=lambda: list(DEFAULT_METRICS)
    )  # the per-frame columns compared
    seq: list[int] = field(default_factory=lambda: [1, 3])  # the two K compared, LOW,HIGH
    reference: str | None = None  # the test set the others are compared with; null = the first
    n_perm: int = 10_000  # sign flips per paired test


def parse_sets(specs: Mapping[str, str]) -> dict[str, EvalSet]:
    """``{NAME: ROOT}`` or ``{NAME: ROOT@PROBE}`` (e.g. ``sets.blank_camera=data/study@blank_camera``)."""
    sets = {}
    for name, spec in specs.items():
        if not name.isidentifier():
            raise InputError(f"sets.{name}: expected sets.NAME=DATASET_ROOT with NAME a plain word")
        root, _, probe = str(spec).partition("@")
        if probe and probe not in PROBES:
            raise InputError(f"test set {name}: probe {probe!r} is not one of {list(PROBES)}")
        if not (Path(root) / "test_routes").is_dir():
            raise FileNotFoundError(f"test set {name}: {root} has no test_routes/ folder")
        sets[name] = EvalSet(Path(root).resolve(), probe or None)
    if not sets:
        raise InputError("no test set given: pass sets.NAME=DATASET_ROOT")
    return sets


def finished_cells(sweep_dir: Path) -> list[Path]:
    return sorted(
        p
        for p in sweep_dir.iterdir()
        if (p / RESULT).is_file() and (p / "checkpoints" / "best.ckpt").is_file()
    )


def evaluate_cell(cell: Path, name: str, test_set: EvalSet) -> Path:
    """Test ``cell``'s best checkpoint on the set's test routes into ``cell/test_sets/name`` (once)."""
    out = cell / "test_sets" / name
    if (out / RESULT).is_file() and (out / FRAME_CSV).is_file():
        return out
    cmd = [sys.executable, "-m", "seqdeepipc.evaluate", f"ckpt_path={cell / 'checkpoints' / 'best.ckpt'}",
           f"data.root={test_set.root}", f"probe={test_set.probe or 'null'}", "logger=none",
           f"hydra.run.dir={out}"]  # fmt: skip
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return out


def read_frames(
    path: Path, metrics: tuple[str, ...], has: tuple[str, ...] | None = None
) -> dict[tuple[str, str], np.ndarray]:
    """(route, stem) -> the frame's ``metrics``, from a ``test_frames.csv`` (its summary rows left out).

    ``has``: the metrics the cell's model has (its own test's); one it lacks reads as NaN (the blind net
    has no ``seg_iou``), one it has but the file lacks means a file of an older version and is refused.
    """
    table = read_frame_csv(path)
    missing = [m for m in metrics if m not in table.values and (has is None or m in has)]
    if missing:
        raise ValueError(
            f"{path}: no column(s) {missing}; test it again with this version (delete the folder)"
        )
    nan = np.full(len(table.keys), np.nan)
    columns = np.stack([table.values.get(m, nan) for m in metrics], axis=1)
    return dict(zip(table.keys, columns))


def seed_mean(tables: list[dict]) -> dict:
    """Per-frame values averaged over the seeds that have the frame in all of them."""
    shared = set.intersection(*(set(t) for t in tables))
    return {key: np.mean([t[key] for t in tables], axis=0) for key in shared}


def collect(sweep_dir: Path, names: list[str], metrics: tuple[str, ...]) -> dict[tuple, list[dict]]:
    """(model, K, test set) -> the per-frame tables of its seeds, for every finished cell tested on the set."""
    cells = defaultdict(list)
    for cell in finished_cells(sweep_dir):
        result = json.loads((cell / RESULT).read_text())
        for name in names:
            frames = cell / "test_sets" / name / FRAME_CSV
            if frames.is_file():
                has = tuple(k.removeprefix("test/") for k in result.get("metrics", {}))
                cells[(result["model"], int(result["seq"]), name)].append(read_frames(frames, metrics, has))
    return cells


def paired(a_seeds: list[dict], b_seeds: list[dict], metrics: tuple[str, ...], n_perm: int) -> list[dict]:
    """Per metric: a's and b's means over the frames both have (seed means first), a - b and its p (a
    sign-flip test over the routes of those frames). A metric neither side has a value of on any shared
    frame (the blind net's ``seg_iou``) gets no row."""
    a, b = seed_mean(a_seeds), seed_mean(b_seeds)
    keys = sorted(set(a) & set(b))
    out = []
    for j, metric in enumerate(metrics):
        x = np.array([a[k][j] for k in keys])
        y = np.array([b[k][j] for k in keys])
        if not np.isfinite(x - y).any():
            continue
        test = stats.paired_test(x, y, n_perm, rng=np.random.default_rng(j), routes=[r for r, _ in keys])
        out.append({"metric": metric, "frames": len(keys), "routes": test.n_routes,
                    "a": float(np.nanmean(x)), "b": float(np.nanmean(y)), "difference": test.mean_diff,
                    "p": test.p_value})  # fmt: skip
    return out


def compare_k(cells: dict, names: list[str], metrics: tuple[str, ...], k_lo: int, k_hi: int,
              n_perm: int) -> list[dict]:  # fmt: skip
    """One row per (model, test set, metric): means at k_lo and k_hi, their difference, the paired p."""
    rows = []
    for model in sorted({m for m, _, _ in cells}):
        for name in names:
            lo, hi = cells.get((model, k_lo, name)), cells.get((model, k_hi, name))
            if not lo or not hi:
                continue
            for r in paired(hi, lo, metrics, n_perm):
                rows.append({
                    "model": model, "test_set": name, "metric": r["metric"], "frames": r["frames"],
                    "routes": r["routes"], "seeds_lo": len(lo), "seeds_hi": len(hi), f"K{k_lo}": r["b"],
                    f"K{k_hi}": r["a"], "difference": r["difference"], "p": r["p"],
                })  # fmt: skip
    return rows


def compare_sets(cells: dict, names: list[str], metrics: tuple[str, ...], reference: str,
                 n_perm: int) -> list[dict]:  # fmt: skip
    """One row per (model, K, test set other than ``reference``, metric): the set minus the reference."""
    rows = []
    for model, k in sorted({(m, k) for m, k, _ in cells}):
        ref = cells.get((model, k, reference))
        for name in names:
            got = cells.get((model, k, name))
            if name == reference or not ref or not got:
                continue
            for r in paired(got, ref, metrics, n_perm):
                rows.append({
                    "model": model, "K": k, "test_set": name, "metric": r["metric"], "frames": r["frames"],
                    "routes": r["routes"], "seeds": min(len(got), len(ref)), reference: r["b"],
                    "on_set": r["a"], "difference": r["difference"], "p": r["p"],
                })  # fmt: skip
    return rows


def write_csv(path: Path, rows: list[dict]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def md_table(rows: list[dict]) -> list[str]:
    """A Markdown table of ``rows`` (their keys as the header), numbers to 4 decimals, differences signed."""

    def cell(key: str, v) -> str:
        if isinstance(v, float):
            return f"{v:+.4f}" if key == "difference" else f"{v:.4f}"
        return str(v)

    keys = list(rows[0])
    align = ["---:" if isinstance(rows[0][k], (int, float)) else "---" for k in keys]
    lines = ["| " + " | ".join(keys) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(cell(k, r[k]) for k in keys) + " |" for r in rows]
    return lines


def write_outputs(sweep_dir: Path, k_rows: list[dict], set_rows: list[dict], k_lo: int, k_hi: int,
                  reference: str) -> list[Path]:  # fmt: skip
    """test_sets.md (both comparisons), test_sets.csv + .png (K) and test_sets_vs_<reference>.csv."""
    written, lines = [], []
    if k_rows:
        written += [write_csv(sweep_dir / "test_sets.csv", k_rows), sweep_dir / "test_sets.png"]
        draw(k_rows, k_lo, k_hi, sweep_dir / "test_sets.png")
        lines += [f"## K = {k_hi} minus K = {k_lo} on each test set", "",
                  f"Negative: K = {k_hi} better for an error, worse for the IoU. Per-frame values averaged over "
                  "the seeds, paired sign-flip test over the routes of the shared frames.", "",
                  *md_table(k_rows), ""]  # fmt: skip
    if set_rows:
        written.append(write_csv(sweep_dir / f"test_sets_vs_{reference}.csv", set_rows))
        lines += [f"## Each test set minus `{reference}`, per model and K", "",
                  "The same checkpoints on the same frames; per-frame values averaged over the seeds, paired "
                  "sign-flip test over the routes.", "", *md_table(set_rows), ""]  # fmt: skip
    (sweep_dir / "test_sets.md").write_text("\n".join(lines))
    return [sweep_dir / "test_sets.md", *written]


def draw(rows: list[dict], k_lo: int, k_hi: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = list(dict.fromkeys(r["metric"] for r in rows))
    models = list(dict.fromkeys(r["model"] for r in rows))
    sets = list(dict.fromkeys(r["test_set"] for r in rows))
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2), squeeze=False)
    width = 0.8 / max(1, len(models))
    for ax, metric in zip(axes[0], metrics):
        for i, model in enumerate(models):
            got = {r["test_set"]: r for r in rows if r["metric"] == metric and r["model"] == model}
            xs = [j + i * width for j, s in enumerate(sets) if s in got]
            ax.bar(xs, [got[s]["difference"] for s in sets if s in got], width, label=model)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xticks(
            [j + 0.4 - width / 2 for j in range(len(sets))], sets, rotation=45, ha="right", fontsize=8
        )
        ax.set_title(f"{metric}: K={k_hi} - K={k_lo}", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


@hydra_main("study.test_sets", schema=EvalSetsConfig)
def main(cfg: EvalSetsConfig) -> int:
    sweep_dir = Path(cfg.sweep_dir)
    sets = parse_sets(cfg.sets)
    if len(cfg.seq) != 2:
        raise InputError(f"seq={list(cfg.seq)}: expected the two K to compare, LOW,HIGH (e.g. seq=1,3)")
    k_lo, k_hi = cfg.seq
    reference = cfg.reference or next(iter(sets))
    if reference not in sets:
        raise InputError(f"reference={reference}: not one of the test sets {list(sets)}")
    if not sweep_dir.is_dir():
        raise InputError(f"sweep_dir={sweep_dir}: no such folder")
    cells = finished_cells(sweep_dir)
    from tqdm import tqdm

    for cell in tqdm(cells, desc="cells", unit="cell"):
        for name, test_set in sets.items():
            evaluate_cell(cell, name, test_set)
    metrics, names = tuple(cfg.metrics), list(sets)
    found = collect(sweep_dir, names, metrics)
    k_rows = compare_k(found, names, metrics, k_lo, k_hi, cfg.n_perm)
    set_rows = compare_sets(found, names, metrics, reference, cfg.n_perm)
    if not k_rows:
        print(f"{sweep_dir}: no model has finished cells at both K={k_lo} and K={k_hi}")
    if not k_rows and not set_rows:
        return 1
    for path in write_outputs(sweep_dir, k_rows, set_rows, k_lo, k_hi, reference):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    main()

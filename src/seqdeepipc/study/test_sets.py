"""``python -m seqdeepipc.study.test_sets SWEEP_DIR NAME=ROOT [NAME=ROOT ...]``: a sweep's cells on other test sets.

Each finished cell's best checkpoint is tested (``python -m seqdeepipc.evaluate``) on the test routes of
every dataset ``ROOT``, into ``<cell>/test_sets/<NAME>/`` (skipped when already there). The point is an
evaluation ablation: the same worlds and walks written with different sensor-realism options
(``make data DATA=data/study-clean ROUTES=0,0,5 REALISM=none``) show which imperfection a longer
sequence copes with. Then, per model and test set, the K = ``k_hi`` cells are compared with the K =
``k_lo`` cells: the mean difference over the test frames both have (each K's per-frame values averaged
over its seeds first) and a paired sign-flip test. Test frames come from a few routes and are
correlated in time, so read the p-values as a screen, not as exact. The results go to
``<SWEEP_DIR>/test_sets.md``, ``test_sets.csv`` and ``test_sets.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from seqdeepipc.study import stats

RESULT = "result.json"
FRAMES = "test_frames.csv"
DEFAULT_METRICS = ("ctrl_mae", "ctrl_mae_x", "ctrl_mae_y", "ctrl_mae_theta", "wp_mae", "seg_iou")


def parse_sets(items: list[str]) -> dict[str, Path]:
    sets = {}
    for item in items:
        name, sep, root = item.partition("=")
        if not sep or not name.isidentifier():
            raise ValueError(f"test set {item!r}: expected NAME=DATASET_ROOT with NAME a plain word")
        if not (Path(root) / "test_routes").is_dir():
            raise FileNotFoundError(f"test set {name}: {root} has no test_routes/ folder")
        sets[name] = Path(root).resolve()
    if not sets:
        raise ValueError("no test set given: pass NAME=DATASET_ROOT")
    return sets


def finished_cells(sweep_dir: Path) -> list[Path]:
    return sorted(
        p
        for p in sweep_dir.iterdir()
        if (p / RESULT).is_file() and (p / "checkpoints" / "best.ckpt").is_file()
    )


def evaluate_cell(cell: Path, name: str, root: Path) -> Path:
    """Test ``cell``'s best checkpoint on ``root``'s test routes into ``cell/test_sets/name`` (once)."""
    out = cell / "test_sets" / name
    if (out / RESULT).is_file() and (out / FRAMES).is_file():
        return out
    cmd = [sys.executable, "-m", "seqdeepipc.evaluate", f"ckpt_path={cell / 'checkpoints' / 'best.ckpt'}",
           f"data.root={root}", "logger=none", f"hydra.run.dir={out}"]  # fmt: skip
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return out


def read_frames(path: Path, metrics: tuple[str, ...]) -> dict[tuple[str, str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    missing = [m for m in metrics if rows and m not in rows[0]]
    if missing:
        raise ValueError(
            f"{path}: no column(s) {missing}; test it again with this version (delete the folder)"
        )
    return {(r["route"], r["stem"]): np.array([float(r[m]) for m in metrics]) for r in rows}


def seed_mean(tables: list[dict]) -> dict:
    """Per-frame values averaged over the seeds that have the frame in all of them."""
    shared = set.intersection(*(set(t) for t in tables))
    return {key: np.mean([t[key] for t in tables], axis=0) for key in shared}


def compare_k(
    sweep_dir: Path, names: list[str], metrics: tuple[str, ...], k_lo: int, k_hi: int, n_perm: int
) -> list[dict]:
    """One row per (model, test set, metric): means at k_lo and k_hi, their difference, the paired p."""
    cells = defaultdict(list)  # (model, K, set) -> per-seed frame tables
    for cell in finished_cells(sweep_dir):
        result = json.loads((cell / RESULT).read_text())
        for name in names:
            frames = cell / "test_sets" / name / FRAMES
            if frames.is_file():
                cells[(result["model"], int(result["seq"]), name)].append(read_frames(frames, metrics))
    rows = []
    for model in sorted({m for m, _, _ in cells}):
        for name in names:
            lo, hi = cells.get((model, k_lo, name)), cells.get((model, k_hi, name))
            if not lo or not hi:
                continue
            a, b = seed_mean(hi), seed_mean(lo)
            keys = sorted(set(a) & set(b))
            for j, metric in enumerate(metrics):
                x = np.array([a[k][j] for k in keys])
                y = np.array([b[k][j] for k in keys])
                test = stats.paired_test(x, y, n_perm, rng=np.random.default_rng(j))
                rows.append({
                    "model": model, "test_set": name, "metric": metric, "frames": len(keys),
                    "seeds_lo": len(lo), "seeds_hi": len(hi), f"K{k_lo}": float(np.nanmean(y)),
                    f"K{k_hi}": float(np.nanmean(x)), "difference": test.mean_diff, "p": test.p_value,
                })  # fmt: skip
    return rows


def write_outputs(sweep_dir: Path, rows: list[dict], k_lo: int, k_hi: int) -> list[Path]:
    csv_path, md_path, png_path = (sweep_dir / f"test_sets.{ext}" for ext in ("csv", "md", "png"))
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"K = {k_hi} minus K = {k_lo} on each test set (negative = K = {k_hi} better for an error, worse for IoU); "
        "per-frame values averaged over the seeds, paired sign-flip test over the shared frames.",
        "",
        f"| model | test set | metric | frames | K={k_lo} | K={k_hi} | difference | p |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['model']} | {r['test_set']} | {r['metric']} | {r['frames']} | {r[f'K{k_lo}']:.4f} | "
                     f"{r[f'K{k_hi}']:.4f} | {r['difference']:+.4f} | {r['p']:.4f} |")  # fmt: skip
    md_path.write_text("\n".join(lines) + "\n")
    draw(rows, k_lo, k_hi, png_path)
    return [md_path, csv_path, png_path]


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m seqdeepipc.study.test_sets", description=__doc__)
    ap.add_argument("sweep_dir", type=Path, help="a sweep folder (logs/sweeps/<id>)")
    ap.add_argument("sets", nargs="+", metavar="NAME=ROOT", help="test sets: a name and a dataset root")
    ap.add_argument("--metrics", default=",".join(DEFAULT_METRICS), help="per-frame columns to compare")
    ap.add_argument("--k", default="1,3", help="the two sequence lengths to compare, LOW,HIGH (1,3)")
    ap.add_argument("--n-perm", type=int, default=10_000)
    a = ap.parse_args(argv)
    try:
        sets = parse_sets(a.sets)
        k_lo, k_hi = (int(v) for v in a.k.split(","))
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    cells = finished_cells(a.sweep_dir)
    from tqdm import tqdm

    for cell in tqdm(cells, desc="cells", unit="cell"):
        for name, root in sets.items():
            evaluate_cell(cell, name, root)
    rows = compare_k(a.sweep_dir, list(sets), tuple(a.metrics.split(",")), k_lo, k_hi, a.n_perm)
    if not rows:
        print(f"{a.sweep_dir}: no model has finished cells at both K={k_lo} and K={k_hi}")
        return 1
    for path in write_outputs(a.sweep_dir, rows, k_lo, k_hi):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Comparison tables from a sweep folder: statistics, bold best, missing cells, every output format."""

from __future__ import annotations

import json
import statistics

import yaml

from seqdeepipc import compare


def fake_sweep(tmp_path, skip=("huang", 2, 1)):
    """A 2-model × 2-K × 2-seed sweep folder with one job missing."""
    metrics_of = {
        "huang": lambda k, s: {"test/seg_iou": 0.80 + 0.01 * s, "test/ctrl_mae": 0.06 + 0.001 * k},
        "seq_deepipc": lambda k, s: {
            "test/seg_iou": 0.83 + 0.005 * k + 0.002 * s,
            "test/depth_mae": 0.09 - 0.002 * k,
            "test/wp_mae": 0.77 - 0.02 * k,
            "test/ctrl_mae": 0.063 - 0.005 * k - 0.001 * s,
        },
    }
    for model, fn in metrics_of.items():
        for k in (1, 2):
            for s in (0, 1):
                if (model, k, s) == skip:
                    continue
                job = tmp_path / f"{model}-K{k}-s{s}"
                job.mkdir(parents=True)
                tasks = ["seg", "control"] if model == "huang" else ["seg", "depth", "bev", "waypoints", "control"]
                record = {"model": model, "seq": k, "seed": s, "variant": "paper", "n_params": 12290648,
                          "state_dict_bytes": 49_818_499, "tasks": tasks, "metrics": fn(k, s)}  # fmt: skip
                (job / "result.json").write_text(json.dumps(record))
    multirun = {"hydra": {"overrides": {"task": ["model=huang,seq_deepipc", "seq=1,2", "seed=0,1", "profile=smoke"]}}}
    (tmp_path / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    return tmp_path


def test_summary_statistics_and_best(tmp_path):
    results = compare.load_sweep(fake_sweep(tmp_path))
    assert len(results) == 7
    rows = compare.summarize(results)
    assert [(r["model"], r["seq"]) for r in rows] == [("huang", 1), ("huang", 2), ("seq_deepipc", 1), ("seq_deepipc", 2)]
    sd2 = rows[3]["seg_iou"]
    expected = [0.83 + 0.01 + 0.002 * s for s in (0, 1)]
    assert abs(sd2["mean"] - statistics.fmean(expected)) < 1e-12
    assert abs(sd2["std"] - statistics.stdev(expected)) < 1e-12
    assert rows[1]["seg_iou"]["n"] == 1 and rows[1]["seg_iou"]["std"] == 0.0
    assert rows[0]["depth_mae"] is None  # huang has no depth head
    best = compare.best_rows(rows, compare.TABLE3)
    assert best["seg_iou"] == 3 and best["ctrl_mae"] == 3 and best["wp_mae"] == 3


def test_missing_cells_are_named(tmp_path):
    sweep = fake_sweep(tmp_path)
    grid = compare.expected_grid(sweep)
    assert len(grid) == 8
    assert compare.missing_cells(compare.load_sweep(sweep), grid) == [("huang", 2, 1)]


def test_written_tables(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    results = compare.load_sweep(sweep)
    paths = compare.write_tables(results, tmp_path / "out", compare.missing_cells(results, compare.expected_grid(sweep)))
    names = {p.name for p in paths}
    assert names == {"comparison.md", "table3.tex", "table3.csv", "table3.png"}
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "| Huang et al. | 1 |" in md and "| Seq-DeepIPC | 1 |" in md
    assert "**0.841 ± 0.001**" in md  # best seg IoU, seq_deepipc K=2
    assert "Missing (1 jobs did not finish):** huang K=2 seed=1" in md
    assert "| Seq-DeepIPC | 12,290,648 | 49.8 MB (47.5 MiB)" in md
    tex = (tmp_path / "out" / "table3.tex").read_text()
    assert r"\toprule" in tex and r"\bottomrule" in tex and r"\textbf{0.841 $\pm$ 0.001}" in tex
    lines = (tmp_path / "out" / "table3.csv").read_text().splitlines()
    assert lines[0].startswith("model,seq,seeds,seg_iou_mean,seg_iou_std,seg_iou_n")
    assert len(lines) == 5
    assert (tmp_path / "out" / "table3.png").stat().st_size > 1000

"""Comparison tables from a sweep folder: statistics, bold best, missing cells, every output format, and
the per-frame statistics (intervals, paired tests against a reference, Holm, markers, fallbacks)."""

from __future__ import annotations

import csv
import json
import math
import statistics

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_dir

from seqdeepipc import compare, stats
from seqdeepipc.config import CONF_DIR

ROUTES = ("r1", "r2")
N_FRAMES = 20  # frames per route; a K-frame window needs (K - 1) * 3 earlier frames
FAST = dict(n_boot=500, n_perm=999)


def frame_keys(k: int) -> list[tuple[str, str]]:
    return [(route, f"{i:05d}") for route in ROUTES for i in range((k - 1) * 3, N_FRAMES)]


def frame_offset(route: str, stem: str) -> float:
    """A per-frame deviation shared by every model: frames differ in difficulty, models in level."""
    return 0.01 * math.sin(int(stem) + 7 * ROUTES.index(route))


def write_frame_csv(path, keys, columns: dict[str, list[float]]) -> None:
    """test_frames.csv as lit.write_frame_csv writes it: frames, then ``avg`` and ``stddev`` rows."""
    names = list(columns)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["route", "stem", *names])
        for i, (route, stem) in enumerate(keys):
            writer.writerow(
                [route, stem, *("" if math.isnan(columns[n][i]) else columns[n][i] for n in names)]
            )
        writer.writerow(["avg", "", *(np.nanmean(columns[n]) for n in names)])
        writer.writerow(["stddev", "", *(np.nanstd(columns[n]) for n in names)])


def write_job(root, model, k, seed, metrics, frames=None, keys=None, tasks=("seg", "control")):
    job = root / f"{model}-K{k}-s{seed}"
    job.mkdir(parents=True)
    record = {"model": model, "seq": k, "seed": seed, "variant": "paper", "n_params": 12290648,
              "state_dict_bytes": 49_818_499, "tasks": list(tasks), "metrics": metrics}  # fmt: skip
    (job / "result.json").write_text(json.dumps(record))
    if frames is not None:
        write_frame_csv(job / compare.FRAME_CSV, keys, frames)
    return job


def fake_sweep(tmp_path, skip=("huang", 2, 1), frames=True):
    """A 2-model × 2-K × 2-seed sweep folder with one job missing; each job's per-frame CSV holds its
    metric plus the shared per-frame offset (so every per-frame difference between cells is constant)."""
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
                tasks = (
                    ["seg", "control"]
                    if model == "huang"
                    else ["seg", "depth", "bev", "waypoints", "control"]
                )
                metrics = fn(k, s)
                keys = frame_keys(k)
                columns = {
                    m.removeprefix("test/"): [v + frame_offset(*key) for key in keys]
                    for m, v in metrics.items()
                }
                write_job(tmp_path, model, k, s, metrics, columns if frames else None, keys, tasks)
    multirun = {
        "hydra": {"overrides": {"task": ["model=huang,seq_deepipc", "seq=1,2", "seed=0,1", "profile=smoke"]}}
    }
    (tmp_path / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    return tmp_path


def read_rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def stats_row(rows, metric, model, k) -> dict:
    (row,) = [r for r in rows if (r["metric"], r["model"], r["seq"]) == (metric, model, str(k))]
    return row


# --------------------------------------------------------------------------------- tables (unchanged)
def test_summary_statistics_and_best(tmp_path):
    results = compare.load_sweep(fake_sweep(tmp_path))
    assert len(results) == 7
    rows = compare.summarize(results)
    assert [(r["model"], r["seq"]) for r in rows] == [
        ("huang", 1),
        ("huang", 2),
        ("seq_deepipc", 1),
        ("seq_deepipc", 2),
    ]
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
    paths = compare.write_tables(
        results, tmp_path / "out", compare.missing_cells(results, compare.expected_grid(sweep))
    )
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


# ------------------------------------------------------------------------------------- per-frame CSVs
def test_frame_csv_is_read_without_summary_rows(tmp_path):
    keys = [("r1", "00000"), ("r1", "00001"), ("avg", "00002")]  # a route may be called avg: it has a stem
    write_frame_csv(tmp_path / "f.csv", keys, {"seg_iou": [0.5, math.nan, 0.7], "ctrl_mae": [0.1, 0.2, 0.3]})
    table = compare.read_frame_csv(tmp_path / "f.csv")
    assert table.keys == tuple(keys)
    np.testing.assert_allclose(table.values["seg_iou"], [0.5, math.nan, 0.7])
    np.testing.assert_allclose(table.values["ctrl_mae"], [0.1, 0.2, 0.3])


def test_frame_csv_errors_name_file_line_and_field(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("stem,seg_iou\n00000,0.5\n")
    with pytest.raises(ValueError, match=r"bad.csv: missing column 'route'"):
        compare.read_frame_csv(bad)
    bad.write_text("route,stem,seg_iou\nr1,00000,0.5\nr1,00001,high\n")
    with pytest.raises(ValueError, match=r"bad.csv, line 3, column 'seg_iou': expected a number, got 'high'"):
        compare.read_frame_csv(bad)
    bad.write_text("route,stem,seg_iou\nr1,00000,0.5\nr1,00000,0.6\n")
    with pytest.raises(ValueError, match=r"line 3: frame route='r1' stem='00000' repeats line 2"):
        compare.read_frame_csv(bad)


def test_load_frames_keys_by_cell(tmp_path):
    frames = compare.load_frames(fake_sweep(tmp_path))
    assert len(frames) == 7
    assert len(frames[("huang", 1, 0)].keys) == 2 * N_FRAMES and len(frames[("huang", 2, 0)].keys) == 2 * (
        N_FRAMES - 3
    )
    assert set(frames[("seq_deepipc", 2, 1)].values) == {"seg_iou", "depth_mae", "wp_mae", "ctrl_mae"}


def test_reference_option_is_parsed():
    assert compare.parse_reference("deepipc:2") == ("deepipc", 2)
    assert compare.parse_reference(("aim_mt", "1")) == ("aim_mt", 1)
    with pytest.raises(ValueError, match=r"reference='deepipc': expected model:K, e.g. seq_deepipc:3"):
        compare.parse_reference("deepipc")


# ---------------------------------------------------------------------------- markers, legend, stats.csv
def test_markers_legend_and_stats_csv(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    paths = compare.write_tables(results, tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST)
    assert {p.name for p in paths} == {"comparison.md", "table3.tex", "table3.csv", "table3.png", "stats.csv"}
    md = (tmp_path / "out" / "comparison.md").read_text()
    # every row differs from the reference by a constant per frame: all survive Holm
    assert "| Huang et al. | 1 | 0.805 ± 0.007 † | – | – | 0.061 ± 0.000 † |" in md
    assert "|  | 2 | 0.800 ± 0.000 † |" in md  # huang K=2: one seed
    assert "| Seq-DeepIPC | 1 | 0.836 ± 0.001 † | 0.088 ± 0.000 † | 0.750 ± 0.000 † |" in md
    assert "|  | 2 (ref) | **0.841 ± 0.001** | **0.086 ± 0.000** | **0.730 ± 0.000** |" in md
    assert (
        "†: differs from the reference row (Seq-DeepIPC K=2, marked ref) with Holm-adjusted p <= 0.05" in md
    )
    assert "Not tested" not in md  # no row has a pooled metric (seg_miou, latency) here
    tex = (tmp_path / "out" / "table3.tex").read_text()
    assert r"0.805 $\pm$ 0.007$^\dagger$" in tex and r"2 (ref) & \textbf{0.841 $\pm$ 0.001} &" in tex

    rows = read_rows(tmp_path / "out" / "stats.csv")
    assert len(rows) == 4 + 2 + 2 + 4  # seg_iou and ctrl_mae in 4 rows, depth and wp in 2
    p_min = 1 / (FAST["n_perm"] + 1)
    seg = stats_row(rows, "seg_iou", "huang", 1)
    assert int(seg["n_pairs"]) == 2 * (N_FRAMES - 3)  # K=1 frames ∩ K=2 frames
    assert float(seg["mean_diff"]) == pytest.approx(0.805 - 0.841)
    assert float(seg["p_value"]) == pytest.approx(p_min)
    assert float(seg["p_adjusted"]) == pytest.approx(3 * p_min)  # Holm: three equal p-values in the family
    assert seg["significant"] == "True" and seg["row_vs_ref"] == "worse" and seg["family_size"] == "3"
    depth = stats_row(rows, "depth_mae", "seq_deepipc", 1)
    assert depth["family_size"] == "1" and float(depth["p_adjusted"]) == pytest.approx(p_min)
    assert float(depth["mean_diff"]) == pytest.approx(0.002)
    ref = stats_row(rows, "seg_iou", "seq_deepipc", 2)
    assert ref["note"] == "reference" and ref["p_value"] == "" and ref["ci_method"] == "frames"
    assert stats_row(rows, "seg_iou", "huang", 2)["ci_method"] == "frames"


def test_intervals_in_table3_csv_hold_the_cell(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    compare.write_tables(results, tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST)
    table = {(r["model"], r["seq"]): r for r in read_rows(tmp_path / "out" / "table3.csv")}
    ref = table[("seq_deepipc", "2")]
    per_seed = [frames[("seq_deepipc", 2, s)].values["seg_iou"] for s in (0, 1)]
    estimate = np.mean([v.mean() for v in per_seed])
    assert float(ref["seg_iou_ci_low"]) < estimate < float(ref["seg_iou_ci_high"])
    # width of the frame bootstrap of the seed-averaged mean, against the analytic normal interval
    se = math.sqrt(sum(v.var(ddof=1) / v.size for v in per_seed)) / 2
    width = float(ref["seg_iou_ci_high"]) - float(ref["seg_iou_ci_low"])
    assert abs(width / (2 * 1.96 * se) - 1) < 0.2
    assert ref["latency_ms_ci_low"] == "" and table[("huang", "1")]["depth_mae_ci_low"] == ""
    stats_rows = read_rows(tmp_path / "out" / "stats.csv")
    assert stats_row(stats_rows, "seg_iou", "seq_deepipc", 2)["ci_low"] == ref["seg_iou_ci_low"]


def test_same_inputs_same_tables(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    for out in ("a", "b"):
        compare.write_tables(results, tmp_path / out, (), frames, reference="seq_deepipc:2", **FAST)
    for name in ("stats.csv", "table3.csv", "comparison.md"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()


def test_equal_rows_are_not_marked_and_three_seeds_resample_seeds(tmp_path):
    """Reference seq_deepipc K=3 (the default) with 3 seeds; deepipc equal on average, aim_mt shifted."""
    keys = frame_keys(3)
    base = np.array([frame_offset(*key) for key in keys])
    wiggle = 0.005 * (-1.0) ** np.arange(len(keys))  # sums to zero: no difference on average

    def job(model, seed, level, per_frame):
        # seg_miou pools the test set: its per-frame column is there but must not be used
        metrics = {"test/ctrl_mae": level, "test/seg_miou": 0.6 + 0.01 * seed}
        columns = {"ctrl_mae": list(per_frame), "seg_miou": [0.0] * len(keys)}
        write_job(tmp_path, model, 3, seed, metrics, columns, keys)

    for s in range(3):
        job("seq_deepipc", s, 0.05, 0.05 + 0.001 * s + base)
    job("deepipc", 0, 0.051, 0.051 + base + wiggle)
    job("aim_mt", 0, 0.07, 0.07 + base)
    analysis = compare.analyse(compare.load_sweep(tmp_path), compare.load_frames(tmp_path), **FAST)
    assert analysis.reference == ("seq_deepipc", 3) and analysis.tested
    equal = analysis.comparisons[("deepipc", 3, "ctrl_mae")]
    shifted = analysis.comparisons[("aim_mt", 3, "ctrl_mae")]
    assert equal.p_value == 1.0 and not equal.significant and equal.mean_diff == pytest.approx(0.0, abs=1e-12)
    p_min = 1 / (FAST["n_perm"] + 1)
    assert shifted.p_value == pytest.approx(p_min) and shifted.p_adjusted == pytest.approx(2 * p_min)
    assert shifted.significant and shifted.n_pairs == len(keys) and shifted.mean_diff == pytest.approx(0.019)
    assert analysis.intervals[("seq_deepipc", 3, "ctrl_mae")].method == "seeds+frames"
    rows = compare.summarize(compare.load_sweep(tmp_path))
    md = compare.markdown_table3(rows, analysis=analysis)
    assert (
        "| AIM-MT | 3 | – | – | – | 0.070 ± 0.000 † |" in md
        and "| DeepIPC | 3 | – | – | – | 0.051 ± 0.000 |" in md
    )
    assert "| Seq-DeepIPC | 3 (ref) | – | – | – | **0.050 ± 0.000** |" in md
    by_seeds = analysis.intervals[("seq_deepipc", 3, "seg_miou")]
    assert by_seeds.method == "seeds" and by_seeds.low >= 0.6 and by_seeds.high <= 0.62
    assert ("aim_mt", 3, "seg_miou") not in analysis.comparisons
    assert analysis.untested[("aim_mt", 3, "seg_miou")] == "seg_miou is not a mean of per-frame values"
    assert "Not tested (not per-frame means): Seg. mIoU ↑. Bootstrap 95% intervals" in compare.legend(
        analysis
    )


# ------------------------------------------------------------------------------------------- fallbacks
def test_no_frames_means_no_markers_and_a_note(tmp_path):
    results = compare.load_sweep(fake_sweep(tmp_path / "sweep", frames=False))
    paths = compare.write_tables(results, tmp_path / "out", reference="seq_deepipc:2", **FAST)
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "†" not in md and "(ref)" not in md and "stats.csv" not in {p.name for p in paths}
    assert "No significance markers: the results carry no per-frame test values (test_frames.csv" in md
    header = (tmp_path / "out" / "table3.csv").read_text().splitlines()[0]
    assert "seg_iou_n,seg_iou_ci_low,seg_iou_ci_high,depth_mae_mean" in header


def test_sweep_without_frame_csvs_still_writes_stats(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep", frames=False)
    frames = compare.load_frames(sweep)
    assert frames == {}
    compare.write_tables(
        compare.load_sweep(sweep), tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST
    )
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "†" not in md
    assert (
        "No significance markers: the reference seq_deepipc K=2 has no test_frames.csv for seed(s) 0, 1."
        in md
    )
    row = stats_row(read_rows(tmp_path / "out" / "stats.csv"), "seg_iou", "huang", 1)
    assert row["p_value"] == "" and row["note"] == "no test_frames.csv for seed(s) 0, 1"


def test_absent_reference_is_said(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")  # K = 1, 2 only: the default reference K=3 is not there
    compare.write_tables(compare.load_sweep(sweep), tmp_path / "out", (), compare.load_frames(sweep), **FAST)
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "†" not in md
    assert "No significance markers: the reference seq_deepipc K=3 is not among the results" in md
    row = stats_row(read_rows(tmp_path / "out" / "stats.csv"), "seg_iou", "huang", 1)
    assert row["note"] == "reference not among the results" and row["ci_method"] == "frames"


def test_a_cell_without_frames_is_left_unmarked(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    (sweep / "huang-K1-s0" / compare.FRAME_CSV).unlink()
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    compare.write_tables(results, tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST)
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "| Huang et al. | 1 | 0.805 ± 0.007 | – | – | 0.061 ± 0.000 |" in md  # untested
    assert "|  | 2 | 0.800 ± 0.000 † |" in md  # the others still are
    assert "Not tested (no markers): Huang et al. K=1: no test_frames.csv for seed(s) 0." in md
    rows = read_rows(tmp_path / "out" / "stats.csv")
    assert stats_row(rows, "seg_iou", "huang", 1)["note"] == "no test_frames.csv for seed(s) 0"
    assert stats_row(rows, "seg_iou", "huang", 2)["family_size"] == "2"  # the family shrinks by one


# ---------------------------------------------------------------------------------------- entry point
def test_entry_point_reads_the_new_options(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        defaults = compose(config_name="compare")
        cfg = compose(
            config_name="compare",
            overrides=[f"sweep_dir={sweep}", f"out_dir={tmp_path / 'out'}", "reference=seq_deepipc:2",
                       "n_boot=300", "n_perm=499", "seed=3"],
        )  # fmt: skip
    assert (defaults.reference, defaults.n_boot, defaults.n_perm) == ("seq_deepipc:3", 10000, 10000)
    assert (defaults.ci_level, defaults.alpha, defaults.seed) == (0.95, 0.05, 0)
    paths = compare.compare(cfg)
    assert "stats.csv" in {p.name for p in paths}
    rows = read_rows(tmp_path / "out" / "stats.csv")
    assert float(stats_row(rows, "seg_iou", "huang", 1)["p_value"]) == pytest.approx(1 / 500)
    assert "0.805 ± 0.007 †" in (tmp_path / "out" / "comparison.md").read_text()
    assert stats.MIN_SEEDS_TO_RESAMPLE == 3  # the rule the docs state

"""Comparison tables from a sweep folder and from hand-made MLflow runs: statistics, bold best, "–" cells,
missing cells, every output format, the entry point's sources, and the per-frame statistics (intervals,
paired tests against a reference, Holm, markers, fallbacks)."""

from __future__ import annotations

import csv
import json
import math
import statistics

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from seqdeepipc import compare
from seqdeepipc.compare import stats
from seqdeepipc.config import CONF_DIR

# 8 test routes: the paired test flips whole routes, and 8 routes allow p down to 2 / 2^8 (exact: 256 <= n_perm)
ROUTES = tuple(f"r{i}" for i in range(1, 9))
N_FRAMES = 20  # frames per route; a K-frame window needs (K - 1) * 3 earlier frames
FAST = dict(n_boot=500, n_perm=999)
P_MIN = 2 / 2 ** len(ROUTES)  # every route's difference of one sign: that pattern and its mirror


def frame_keys(k: int, routes=ROUTES) -> list[tuple[str, str]]:
    return [(route, f"{i:05d}") for route in routes for i in range((k - 1) * 3, N_FRAMES)]


def frame_offset(route: str, stem: str) -> float:
    """A per-frame deviation shared by every model: frames differ in difficulty, models in level."""
    return 0.01 * math.sin(int(stem) + 7 * int(route.removeprefix("r")))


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


def fake_sweep(tmp_path, skip=("huang", 2, 1), frames=True, routes=ROUTES):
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
                keys = frame_keys(k, routes)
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
    assert names == set(compare.OUTPUT_FILES) and "comparison.md" in names and "models.tex" in names
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "| Huang et al. | 1 |" in md and "| Seq-DeepIPC | 1 |" in md
    assert "**0.841 ± 0.001**" in md  # best seg IoU, seq_deepipc K=2
    assert "Missing (1 job did not finish):** huang K=2 seed=1\n" in md  # missing_cells gives no reason
    assert "Table 2" not in md
    models = (tmp_path / "out" / "models.md").read_text()
    assert models.startswith("## Table 2: models")
    assert (
        "| Seq-DeepIPC | 12,290,648 | 49.8 MB (47.5 MiB) | RGB-D, GNSS | Segmentation, Depth, BEV semantic"
        in models
    )
    huang = "| Huang et al. | 12,290,648 | 49.8 MB (47.5 MiB) | RGB-D, high-level command |"
    assert huang + " Segmentation, Controls |" in models
    models_tex = (tmp_path / "out" / "models.tex").read_text()
    assert (
        r"Huang et al. & 12{,}290{,}648 & 49.8 & RGB-D, high-level command & Segmentation, Controls \\"
        in models_tex
    )
    tex = (tmp_path / "out" / "comparison.tex").read_text()
    assert r"\toprule" in tex and r"\bottomrule" in tex and r"\textbf{0.841 $\pm$ 0.001}" in tex
    assert r"Huang et al. & 1 & 0.805 $\pm$ 0.007 & -- & -- &" in tex  # no depth, no waypoints: "--"
    lines = (tmp_path / "out" / "comparison.csv").read_text().splitlines()
    assert lines[0].startswith("model,seq,seeds,seg_iou_mean,seg_iou_std,seg_iou_n")
    assert len(lines) == 5
    assert (tmp_path / "out" / "comparison.png").stat().st_size > 1000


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
    assert len(frames[("huang", 1, 0)].keys) == len(ROUTES) * N_FRAMES
    assert len(frames[("huang", 2, 0)].keys) == len(ROUTES) * (N_FRAMES - 3)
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
    assert {p.name for p in paths} == set(compare.OUTPUT_FILES) | {"stats.csv"}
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
    tex = (tmp_path / "out" / "comparison.tex").read_text()
    assert r"0.805 $\pm$ 0.007$^\dagger$" in tex and r"2 (ref) & \textbf{0.841 $\pm$ 0.001} &" in tex

    rows = read_rows(tmp_path / "out" / "stats.csv")
    assert len(rows) == 4 + 2 + 2 + 4  # seg_iou and ctrl_mae in 4 rows, depth and wp in 2
    seg = stats_row(rows, "seg_iou", "huang", 1)
    assert int(seg["n_pairs"]) == len(ROUTES) * (N_FRAMES - 3)  # K=1 frames ∩ K=2 frames
    assert int(seg["n_routes"]) == len(ROUTES)  # the unit the test flips
    assert float(seg["mean_diff"]) == pytest.approx(0.805 - 0.841)
    assert float(seg["p_value"]) == pytest.approx(P_MIN)  # exact: all 2^8 sign patterns
    assert float(seg["p_adjusted"]) == pytest.approx(3 * P_MIN)  # Holm: three equal p-values in the family
    assert seg["significant"] == "True" and seg["row_vs_ref"] == "worse" and seg["family_size"] == "3"
    depth = stats_row(rows, "depth_mae", "seq_deepipc", 1)
    assert depth["family_size"] == "1" and float(depth["p_adjusted"]) == pytest.approx(P_MIN)
    assert float(depth["mean_diff"]) == pytest.approx(0.002)
    ref = stats_row(rows, "seg_iou", "seq_deepipc", 2)
    assert ref["note"] == "reference" and ref["p_value"] == "" and ref["ci_method"] == "routes"
    assert ref["n_routes"] == ""
    assert stats_row(rows, "seg_iou", "huang", 2)["ci_method"] == "routes"  # two seeds or one: routes
    assert "two-sided paired sign-flip permutation test over test routes" in md
    assert "Bootstrap 95% intervals in comparison.csv (resampled: routes); every test in stats.csv." in md
    assert "Too few test routes" not in md


def test_intervals_in_comparison_csv_hold_the_cell(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep")
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    compare.write_tables(results, tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST)
    table = {(r["model"], r["seq"]): r for r in read_rows(tmp_path / "out" / "comparison.csv")}
    ref = table[("seq_deepipc", "2")]
    per_seed = [frames[("seq_deepipc", 2, s)].values["seg_iou"] for s in (0, 1)]
    estimate = np.mean([v.mean() for v in per_seed])
    assert float(ref["seg_iou_ci_low"]) < estimate < float(ref["seg_iou_ci_high"])
    # width of the route bootstrap (2 seeds: routes only) of the seed-averaged route means, against the
    # normal interval of their mean (plug-in variance, as the bootstrap's)
    routes = [r for r, _ in frames[("seq_deepipc", 2, 0)].keys]
    route_means = np.mean([list(stats.route_means(v, routes).values()) for v in per_seed], axis=0)
    se = route_means.std() / math.sqrt(route_means.size)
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
    for name in ("stats.csv", "comparison.csv", "comparison.md", "models.md"):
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
    assert shifted.p_value == pytest.approx(P_MIN) and shifted.p_adjusted == pytest.approx(2 * P_MIN)
    assert shifted.significant and shifted.n_pairs == len(keys) and shifted.mean_diff == pytest.approx(0.019)
    assert shifted.n_routes == len(ROUTES)
    assert analysis.intervals[("seq_deepipc", 3, "ctrl_mae")].method == "seeds+routes"
    assert analysis.intervals[("aim_mt", 3, "ctrl_mae")].method == "routes"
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
    legend = compare.legend(analysis)
    assert "Not tested (not per-frame means): Seg. mIoU ↑. Bootstrap 95% intervals" in legend
    assert "intervals in comparison.csv (resampled: routes, seeds+routes, seeds);" in legend


def test_three_test_routes_cannot_mark_a_row_and_the_tables_say_so(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep", routes=("r1", "r2", "r3"))
    results, frames = compare.load_sweep(sweep), compare.load_frames(sweep)
    compare.write_tables(results, tmp_path / "out", (), frames, reference="seq_deepipc:2", **FAST)
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "†" not in md.split("\n\n†:")[0]  # the table: no marker, though every frame differs alike
    assert (
        "Too few test routes for a marker: a paired test over 3 route(s) cannot reach p <= 0.05 "
        "(the smallest p over R routes is 2 / 2^R: 0.25 with 3)." in md
    )
    seg = stats_row(read_rows(tmp_path / "out" / "stats.csv"), "seg_iou", "huang", 1)
    assert (seg["n_routes"], float(seg["p_value"]), seg["significant"]) == ("3", 0.25, "False")


# ------------------------------------------------------------------------------------------- fallbacks
def test_no_frames_means_no_markers_and_a_note(tmp_path):
    results = compare.load_sweep(fake_sweep(tmp_path / "sweep", frames=False))
    paths = compare.write_tables(results, tmp_path / "out", reference="seq_deepipc:2", **FAST)
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "†" not in md and "(ref)" not in md and "stats.csv" not in {p.name for p in paths}
    assert "No significance markers: the results carry no per-frame test values (no test_frames.csv" in md
    header = (tmp_path / "out" / "comparison.csv").read_text().splitlines()[0]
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
    assert row["note"] == "reference not among the results" and row["ci_method"] == "routes"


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
    assert (defaults.reference, defaults.n_boot, defaults.n_perm) == (None, 10000, 10000)
    assert compare.parse_reference(defaults.reference) == ("seq_deepipc", 3)  # the registry's proposed model
    assert (defaults.ci_level, defaults.alpha, defaults.seed) == (0.95, 0.05, 0)
    paths = compare.compare(cfg)
    assert "stats.csv" in {p.name for p in paths}
    rows = read_rows(tmp_path / "out" / "stats.csv")
    assert float(stats_row(rows, "seg_iou", "huang", 1)["p_value"]) == pytest.approx(P_MIN)  # 256 <= 499
    assert "0.805 ± 0.007 †" in (tmp_path / "out" / "comparison.md").read_text()
    assert stats.MIN_SEEDS_TO_RESAMPLE == 3  # the rule the docs state


def test_the_command_keeps_its_log_under_the_log_folder_not_in_the_working_directory():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="compare", return_hydra_config=True)
    run_dir = OmegaConf.to_container(cfg.hydra.run, resolve=False)["dir"]  # compare.log goes there
    assert run_dir.startswith("${paths.log_dir}/compare/_runs/")


# ------------------------------------------------------------------------------------ grid and cells
def test_grid_from_overrides_spans_sweeps_and_keeps_single_values():
    grid = compare.grid_from_overrides(["model=huang,aim_mt", "seq=range(1,3)", "profile=smoke"], ("x", 3, 7))
    assert grid == [("huang", 1, 7), ("huang", 2, 7), ("aim_mt", 1, 7), ("aim_mt", 2, 7)]
    assert compare.grid_from_overrides(["seed=choice(0,2)", "seq=2"], ("deepipc", 3, 0)) == [
        ("deepipc", 2, 0),
        ("deepipc", 2, 2),
    ]
    with pytest.raises(ValueError, match=r"override 'model=glob\(\*\)': cannot list its values"):
        compare.grid_from_overrides(["model=glob(*)"])
    with pytest.raises(ValueError, match=r"seq and seed must be integers"):
        compare.grid_from_overrides(["seq=a,b"])


def test_cells_tag_round_trip_and_errors():
    cells = [("huang", 1, 0), ("seq_deepipc", 3, 2)]
    assert compare.format_cells(cells) == "huang:1:0,seq_deepipc:3:2"
    assert compare.parse_cells(compare.format_cells(cells)) == cells
    assert compare.parse_cells("") == []
    with pytest.raises(ValueError, match=r"expected_cells tag: expected model:K:seed items, got 'huang:1'"):
        compare.parse_cells("huang:1")


def test_expected_grid_reads_the_base_config_of_multirun_yaml(tmp_path):
    saved = {"model": {"name": "aim_mt"}, "seq": 2, "seed": 4, "hydra": {"overrides": {"task": ["seed=0,1"]}}}
    (tmp_path / "multirun.yaml").write_text(yaml.safe_dump(saved))
    assert compare.expected_grid(tmp_path) == [("aim_mt", 2, 0), ("aim_mt", 2, 1)]
    (tmp_path / "multirun.yaml").write_text(yaml.safe_dump({"seq": 2}))
    with pytest.raises(ValueError, match=r"multirun.yaml: no hydra.overrides.task list"):
        compare.expected_grid(tmp_path)


# ------------------------------------------------------------------------------- hand-made MLflow runs
# huang K=1 (seeds 0, 1), seq_deepipc K=1 (seeds 0, 1; seed 0 also has an OLDER finished run with other
# numbers that must be ignored), huang K=2 seed 0 FAILED, seq_deepipc K=2 seed 0 never started, and one
# run outside the sweep (aim_mt K=1, no parent).
HAND = {
    ("huang", 1, 0): {"test/seg_iou": 0.70, "test/ctrl_mae": 0.10},
    ("huang", 1, 1): {"test/seg_iou": 0.74, "test/ctrl_mae": 0.14},
    ("seq_deepipc", 1, 0): {
        "test/seg_iou": 0.80,
        "test/depth_mae": 0.09,
        "test/wp_mae": 0.5,
        "test/ctrl_mae": 0.08,
    },
    ("seq_deepipc", 1, 1): {
        "test/seg_iou": 0.86,
        "test/depth_mae": 0.07,
        "test/wp_mae": 0.7,
        "test/ctrl_mae": 0.12,
    },
}
TASKS = {"huang": ["seg", "control"], "seq_deepipc": ["seg", "depth", "bev", "waypoints", "control"],
         "aim_mt": ["seg", "depth", "waypoints"]}  # fmt: skip
HAND_GRID = [("huang", 1, 0), ("huang", 1, 1), ("huang", 2, 0), ("seq_deepipc", 1, 0), ("seq_deepipc", 1, 1),
             ("seq_deepipc", 2, 0)]  # fmt: skip
FRAME_STEMS = [("r1", f"{i:05d}") for i in range(6)]


@pytest.fixture(scope="module")
def hand_store(tmp_path_factory):
    """A SQLite MLflow store holding the HAND runs: (uri, parent run id, {cell: run id}, sweep folder)."""
    from mlflow.tracking import MlflowClient

    root = tmp_path_factory.mktemp("hand")
    uri = f"sqlite:///{root}/mlflow.db"
    client = MlflowClient(uri)
    exp = client.create_experiment("study", artifact_location=(root / "artifacts").as_uri())
    sweep_dir = root / "sweep"
    sweep_dir.mkdir()
    parent = client.create_run(exp, start_time=1, run_name="sweep-s1", tags={
        "kind": "sweep", "sweep_id": "s1", "sweep_dir": str(sweep_dir),
        compare.CELLS_TAG: compare.format_cells(HAND_GRID)}).info.run_id  # fmt: skip
    ids = {}

    def child(cell, metrics, status, start, parent_id=parent):
        model, k, seed = cell
        tags = {"model": model, "seq": str(k), "seed": str(seed)}
        if parent_id:
            tags["mlflow.parentRunId"] = parent_id
        run_id = client.create_run(exp, start_time=start, tags=tags).info.run_id
        for key, value in {
            "model": model,
            "seq": k,
            "seed": seed,
            "variant": "paper",
            "n_params": 1000 + k,
        }.items():
            client.log_param(run_id, key, value)
        for key, value in metrics.items():
            client.log_metric(run_id, key, value)
        if status == "FINISHED":
            job = root / "jobs" / run_id
            job.mkdir(parents=True)
            record = {"state_dict_bytes": 4_000_000, "tasks": TASKS[model], "n_params": 1000 + k}
            (job / "result.json").write_text(json.dumps(record))
            columns = {m.removeprefix("test/"): [v + 0.01 * i for i in range(6)] for m, v in metrics.items()}
            write_frame_csv(job / compare.FRAME_CSV, FRAME_STEMS, columns)
            client.log_artifact(run_id, str(job / "result.json"))
            client.log_artifact(run_id, str(job / compare.FRAME_CSV))
        client.set_terminated(run_id, status)
        return run_id

    child(("seq_deepipc", 1, 0), {"test/seg_iou": 0.10}, "FINISHED", 2)  # older: superseded
    for i, (cell, metrics) in enumerate(HAND.items()):
        ids[cell] = child(cell, metrics, "FINISHED", 10 + i)
    ids[("huang", 2, 0)] = child(("huang", 2, 0), {}, "FAILED", 20)
    ids[("aim_mt", 1, 0)] = child(("aim_mt", 1, 0), {"test/seg_iou": 0.6}, "FINISHED", 21, parent_id=None)
    return uri, parent, ids, sweep_dir


def test_collect_mlflow_children_of_a_parent_run(hand_store):
    uri, parent, ids, sweep_dir = hand_store
    got = compare.collect_mlflow(uri, parent_run=parent)
    cells = sorted((r["model"], r["seq"], r["seed"]) for r in got.results)
    assert cells == sorted(HAND)  # aim_mt is not a child; the old seq_deepipc run is superseded
    by_cell = {(r["model"], r["seq"], r["seed"]): r for r in got.results}
    assert by_cell[("seq_deepipc", 1, 0)]["metrics"]["test/seg_iou"] == pytest.approx(0.80)
    assert by_cell[("seq_deepipc", 1, 0)]["mlflow_run_id"] == ids[("seq_deepipc", 1, 0)]
    assert by_cell[("huang", 1, 1)]["tasks"] == ["seg", "control"]
    assert (
        by_cell[("huang", 1, 1)]["state_dict_bytes"] == 4_000_000
        and by_cell[("huang", 1, 1)]["n_params"] == 1001
    )
    assert got.missing == [
        ("huang", 2, 0, f"run {ids[('huang', 2, 0)]} FAILED"),
        ("seq_deepipc", 2, 0, "no run"),
    ]
    assert got.notes == ["1 older finished run(s) of a cell already run were left out (newest kept)."]
    assert set(got.frames) == set(HAND) and got.frames[("huang", 1, 0)].keys == tuple(FRAME_STEMS)
    assert got.sweep_dir == sweep_dir and got.parent_run == parent


def test_tables_from_hand_made_runs(hand_store, tmp_path):
    """Mean, sample std, bold best, "–" for absent outputs, missing cells named, stats from MLflow frames."""
    uri, parent, ids, _ = hand_store
    got = compare.collect_mlflow(uri, parent_run=parent)
    rows = compare.summarize(got.results)
    huang = rows[0]
    assert (huang["model"], huang["seq"], huang["seeds"]) == ("huang", 1, [0, 1])
    assert huang["seg_iou"]["mean"] == pytest.approx(0.72)
    assert huang["seg_iou"]["std"] == pytest.approx(statistics.stdev([0.70, 0.74]))  # sample std (n - 1)
    assert huang["depth_mae"] is None and huang["wp_mae"] is None
    compare.write_tables(got.results, tmp_path, got.missing, got.frames, reference="seq_deepipc:1",
                         notes=got.notes, **FAST)  # fmt: skip
    md = (tmp_path / "comparison.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| Huang et al. | 1 |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2].startswith("0.720 ± 0.028") and cells[3] == "–" and cells[4] == "–"
    assert cells[5].startswith("0.120 ± 0.028") and "**" not in line
    ref = next(x for x in md.splitlines() if x.startswith("| Seq-DeepIPC | 1 (ref) |"))
    assert "**0.830 ± 0.042**" in ref and "**0.080 ± 0.014**" in ref and "**0.600 ± 0.141**" in ref
    assert "**0.100 ± 0.028**" in ref  # ctrl MAE: 0.10 < huang's 0.12
    assert (
        f"**Missing (2 jobs did not finish):** huang K=2 seed=0 (run {ids[('huang', 2, 0)]} FAILED); "
        "seq_deepipc K=2 seed=0 (no run)" in md
    )
    assert "1 older finished run(s) of a cell already run were left out (newest kept)." in md
    assert (
        "| Huang et al. | 1,001 | 4.0 MB (3.8 MiB) | RGB-D, high-level command | Segmentation, Controls |"
        in (tmp_path / "models.md").read_text()
    )
    seg = stats_row(read_rows(tmp_path / "stats.csv"), "seg_iou", "huang", 1)
    assert int(seg["n_pairs"]) == len(FRAME_STEMS) and float(seg["mean_diff"]) == pytest.approx(0.72 - 0.83)


def compose_compare(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="compare", overrides=list(overrides))


def test_compare_parent_run_alone_writes_to_the_sweep_folder_and_logs_to_the_parent(hand_store):
    from mlflow.tracking import MlflowClient

    uri, parent, _, sweep_dir = hand_store
    paths = compare.compare(
        compose_compare(f"parent_run={parent}", f"tracking_uri={uri}", "n_boot=200", "n_perm=199")
    )
    assert {p.parent for p in paths} == {sweep_dir}  # the parent's sweep_dir tag
    assert {p.name for p in paths} == set(compare.OUTPUT_FILES) | {"stats.csv"}
    client = MlflowClient(uri)
    run = client.get_run(parent)
    assert run.info.status == "FINISHED" and run.data.tags["comparison.missing"] == "2"
    logged = {a.path for a in client.list_artifacts(parent, "comparison")}
    assert logged == {f"comparison/{p.name}" for p in paths}
    # the old option name still works, and gives the same tables
    alias = compare.compare(compose_compare(f"parent_run_id={parent}", f"tracking_uri={uri}", "n_boot=200",
                                            "n_perm=199", f"out_dir={sweep_dir / 'again'}"))  # fmt: skip
    assert (sweep_dir / "again" / "comparison.md").read_text() == (sweep_dir / "comparison.md").read_text()
    assert len(alias) == len(paths)


def test_compare_experiment_reads_every_run(hand_store, tmp_path):
    uri, parent, ids, _ = hand_store
    cli = compare.cli_argv(["experiment=study"])
    assert cli == ["logger.experiment_name=study"]
    cfg = compose_compare(
        *cli, f"tracking_uri={uri}", f"paths.log_dir={tmp_path}", "n_boot=200", "n_perm=199"
    )
    compare.compare(cfg)
    out = tmp_path / "comparisons" / "study"  # no parent, no sweep folder: under the log dir
    md = (out / "comparison.md").read_text()
    assert "| AIM-MT | 1 |" in md and "| Huang et al. | 1 |" in md
    assert f"huang K=2 seed=0 (run {ids[('huang', 2, 0)]} FAILED)" in md and "(no run)" not in md
    assert "tasks" not in md and "| AIM-MT | 1,001 |" in (out / "models.md").read_text()
    filtered = compare.collect_mlflow(uri, experiment="study", filter_string="params.model = 'aim_mt'")
    assert [r["model"] for r in filtered.results] == ["aim_mt"] and filtered.missing == []


def test_compare_errors_name_the_option(hand_store, tmp_path):
    uri, *_ = hand_store
    with pytest.raises(ValueError, match=rf"parent_run=nope: no such run in {uri}"):
        compare.compare(compose_compare("parent_run=nope", f"tracking_uri={uri}"))
    with pytest.raises(
        ValueError, match=r"experiment='other': not in .* \(its experiments: \['Default', 'study'\]\)"
    ):
        compare.compare(compose_compare("logger.experiment_name=other", f"tracking_uri={uri}"))
    with pytest.raises(ValueError, match=r"compare: nothing to read: give sweep_dir=DIR, or parent_run=ID"):
        compare.compare(compose_compare("tracking_uri=null"))
    with pytest.raises(FileNotFoundError, match=r"sweep_dir=.*nowhere: no such folder"):
        compare.compare(compose_compare(f"sweep_dir={tmp_path / 'nowhere'}"))


def test_closed_loop_column_group_appears_only_when_measured(tmp_path):
    base = {"variant": "paper", "n_params": 1, "state_dict_bytes": 1, "tasks": ["seg"]}
    plain = [
        {**base, "model": "aim_mt", "seq": 1, "seed": s, "metrics": {"test/seg_iou": 0.5}} for s in (0, 1)
    ]
    compare.write_tables(plain, tmp_path / "a")
    assert "Closed loop" not in (tmp_path / "a" / "comparison.md").read_text()
    walked = [
        {**r, "metrics": {**r["metrics"], "test/cl_score": 40.0 + 20 * r["seed"], "test/cl_completion": 80.0}}
        for r in plain
    ]
    compare.write_tables(walked, tmp_path / "b")
    md = (tmp_path / "b" / "comparison.md").read_text()
    assert "## Closed loop in the synthetic world" in md
    assert "**50.000 ± 14.142**" in md and "**80.000 ± 0.000**" in md


# --------------------------------------------------------------------------------- camera gain
def blind_and_camera_sweep(tmp_path, camera_err: dict[str, float], blind_err: float = 0.5):
    """seq_deepipc and blind at K=1, 2 seeds; per-frame wp_mae = level + the shared offset, so the paired
    difference of a frame is exactly blind - camera; route r2 gets ``camera_err["r2"]``."""
    keys = frame_keys(1, routes=tuple(camera_err))
    for model in ("blind", "seq_deepipc"):
        for s in (0, 1):
            if model == "blind":
                per_frame = [blind_err + frame_offset(*key) for key in keys]
            else:
                per_frame = [camera_err[key[0]] + frame_offset(*key) for key in keys]
            metrics = {"test/wp_mae": float(np.mean(per_frame))}
            write_job(tmp_path, model, 1, s, metrics, {"wp_mae": per_frame}, keys, ("waypoints", "control"))
    return tmp_path


def test_camera_gain_is_blind_minus_model_with_a_route_bootstrap_interval(tmp_path):
    from seqdeepipc.compare.camera_gain import camera_gains, markdown_gains

    root = blind_and_camera_sweep(tmp_path, {"r1": 0.3, "r2": 0.4})
    gains = camera_gains(compare.load_sweep(root), compare.load_frames(root), n_boot=500)
    g = gains[("seq_deepipc", 1, "wp_mae")]
    assert g.mean == pytest.approx(0.5 - 0.35, abs=1e-12)  # both routes have N_FRAMES frames
    assert (g.n_routes, g.n_frames) == (2, 2 * N_FRAMES)
    # resampling the two route means (0.2, 0.1): the interval lies within [0.1, 0.2] and spans the mean
    assert 0.1 - 1e-12 <= g.low <= g.mean <= g.high <= 0.2 + 1e-12
    assert ("blind", 1, "wp_mae") not in gains and ("seq_deepipc", 1, "ctrl_mae") not in gains
    text = markdown_gains(gains)
    assert "| Seq-DeepIPC | 1 | +0.150 [" in text and "] ✓ |" in text


def test_camera_gain_without_frames_is_the_difference_of_seed_means_and_absent_without_a_blind_run(tmp_path):
    from seqdeepipc.compare.camera_gain import camera_gains

    root = blind_and_camera_sweep(tmp_path, {"r1": 0.6, "r2": 0.6})
    g = camera_gains(compare.load_sweep(root), None)[("seq_deepipc", 1, "wp_mae")]
    assert g.mean == pytest.approx(-0.1, abs=1e-3) and math.isnan(g.low)  # the camera model is worse
    assert camera_gains(compare.load_sweep(fake_sweep(tmp_path / "no_blind")), None) == {}


def test_write_tables_adds_the_camera_gain_section_and_csv_when_a_blind_model_ran(tmp_path):
    root = blind_and_camera_sweep(tmp_path / "s", {"r1": 0.3, "r2": 0.4})
    paths = compare.write_tables(
        compare.load_sweep(root), tmp_path / "out", frames=compare.load_frames(root), **FAST
    )
    assert (
        "## Camera gain (no-camera error − model error; 95% interval over test routes)"
        in (tmp_path / "out" / "comparison.md").read_text()
    )
    (row,) = read_rows(tmp_path / "out" / "camera_gain.csv")
    assert (row["model"], row["seq"], row["metric"]) == ("seq_deepipc", "1", "wp_mae")
    assert float(row["gain"]) == pytest.approx(0.15) and tmp_path / "out" / "camera_gain.csv" in paths

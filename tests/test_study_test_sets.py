"""study.test_sets: the K comparison of a sweep's cells on other test sets (evaluations faked on disk)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from seqdeepipc import cli
from seqdeepipc.compare.collect import SUMMARY_ROUTES
from seqdeepipc.study.test_sets import DEFAULT_METRICS, EvalSetsConfig, main, paired, parse_sets, read_frames

# 8 routes of 5 frames: the paired test flips whole routes (8 allow p down to 2 / 2^8)
FRAMES = [(f"r{k // 5:02d}", f"{k:06d}") for k in range(5, 45)]


def _cell(sweep: Path, model: str, k: int, seed: int, sets: dict[str, np.ndarray]) -> None:
    cell = sweep / f"{model}-K{k}-s{seed}"
    (cell / "checkpoints").mkdir(parents=True)
    (cell / "checkpoints" / "best.ckpt").write_bytes(b"")
    (cell / "result.json").write_text(json.dumps({"model": model, "seq": k, "seed": seed, "metrics": {}}))
    for name, values in sets.items():
        out = cell / "test_sets" / name
        out.mkdir(parents=True)
        (out / "result.json").write_text("{}")
        with (out / "test_frames.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["route", "stem", *DEFAULT_METRICS])
            frames = FRAMES[2:] if k == 3 else FRAMES  # K=3 windows start later: only shared frames pair up
            for (route, stem), v in zip(frames, values[-len(frames) :]):
                w.writerow([route, stem, *([v] * len(DEFAULT_METRICS))])
            for summary in SUMMARY_ROUTES:  # as NavModule.write_frame_csv ends it: not frames
                w.writerow([summary, "", *([values.std()] * len(DEFAULT_METRICS))])


def test_the_k_difference_per_test_set_is_the_seed_mean_difference_on_shared_frames(tmp_path):
    rng = np.random.default_rng(0)
    sweep = tmp_path / "sweep"
    roots = {}
    for name in ("clean", "real"):
        (tmp_path / name / "test_routes").mkdir(parents=True)
        roots[name] = tmp_path / name
    values = {}
    for k in (1, 3):
        for seed in (0, 1):
            v = {
                n: rng.normal(0.1 + (0.02 if (k, n) == (1, "real") else 0.0), 0.01, len(FRAMES))
                for n in roots
            }
            values[(k, seed)] = v
            _cell(sweep, "seq_deepipc", k, seed, v)
    sets = {n: str(p) for n, p in roots.items()}  # clean first
    assert main(EvalSetsConfig(sweep_dir=str(sweep), sets=sets, n_perm=2000)) == 0
    rows = list(csv.DictReader((sweep / "test_sets.csv").open()))
    real = next(r for r in rows if r["test_set"] == "real" and r["metric"] == "ctrl_mae")
    k3 = (values[(3, 0)]["real"][-38:] + values[(3, 1)]["real"][-38:]) / 2  # the 38 frames K=3 has
    k1 = (values[(1, 0)]["real"] + values[(1, 1)]["real"])[2:] / 2
    assert int(real["frames"]) == 38 and int(real["routes"]) == 8
    assert float(real["difference"]) == pytest.approx((k3 - k1).mean())
    assert float(real["p"]) < 0.01  # K=1 is 0.02 worse on the realistic set
    clean = next(r for r in rows if r["test_set"] == "clean" and r["metric"] == "ctrl_mae")
    assert abs(float(clean["difference"])) < 0.01
    md = (sweep / "test_sets.md").read_text()
    assert md.count("| seq_deepipc | clean |") == md.count("| seq_deepipc | real |") == len(DEFAULT_METRICS)
    assert (sweep / "test_sets.png").stat().st_size > 0
    # each set against the first (the reference): clean - real per K, on each K's own frames
    vs = list(csv.DictReader((sweep / "test_sets_vs_clean.csv").open()))
    assert {(r["K"], r["test_set"]) for r in vs} == {("1", "real"), ("3", "real")}
    k1 = next(r for r in vs if r["K"] == "1" and r["metric"] == "ctrl_mae")
    clean1 = (values[(1, 0)]["clean"] + values[(1, 1)]["clean"]) / 2
    real1 = (values[(1, 0)]["real"] + values[(1, 1)]["real"]) / 2
    assert int(k1["frames"]) == 40 and float(k1["difference"]) == pytest.approx((real1 - clean1).mean())
    assert float(k1["p"]) == pytest.approx(2 / 2**8)  # all 8 routes one sign: the smallest p
    assert md.count("| seq_deepipc | 1 | real |") == len(DEFAULT_METRICS)


def test_test_sets_are_named_roots_with_test_routes(tmp_path, capsys):
    with pytest.raises(ValueError, match="sets.data/study-clean: expected sets.NAME=DATASET_ROOT"):
        parse_sets({"data/study-clean": "x"})
    with pytest.raises(ValueError, match="no test set given: pass sets.NAME=DATASET_ROOT"):
        parse_sets({})
    with pytest.raises(FileNotFoundError, match="test set clean: .* has no test_routes/ folder"):
        parse_sets({"clean": str(tmp_path)})
    (tmp_path / "test_routes").mkdir()
    argv = [f"sweep_dir={tmp_path}", f"sets.clean={tmp_path}", f"sets.blank_camera={tmp_path}@blank_camera"]
    for bad, message in (
        (["seq=1,2,3"], "seq=[1, 2, 3]: expected the two K to compare"),
        (["reference=real"], "reference=real: not one of the test sets ['clean', 'blank_camera']"),
        ([f"sets.x={tmp_path}@nope"], "test set x: probe 'nope' is not one of"),
        (["n_perm=many"], "n_perm=many: Value 'many' of type 'str' could not be converted to Integer"),
    ):
        assert cli.run("study.test_sets", [*argv, *bad]) == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith("seqdeepipc.study.test_sets: error: ") and message in line, line


def test_a_metric_the_model_lacks_reads_as_nan_and_one_it_has_must_be_in_the_file(tmp_path):
    """The blind net has no segmentation: its frames carry no seg_iou, which is no sign of an old file."""
    path = tmp_path / "test_frames.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["route", "stem", "wp_mae", "ctrl_mae"])
        w.writerow(["r00", "000005", 0.5, 0.1])
    frames = read_frames(path, ("wp_mae", "seg_iou", "ctrl_mae"), has=("wp_mae", "ctrl_mae"))
    (values,) = frames.values()
    assert values[0] == 0.5 and np.isnan(values[1]) and values[2] == pytest.approx(0.1)
    with pytest.raises(ValueError, match=r"no column\(s\) \['seg_iou'\]; test it again with this version"):
        read_frames(path, ("wp_mae", "seg_iou"), has=("wp_mae", "seg_iou"))
    # and the comparison gives that metric no row, the others theirs
    rows = paired([frames], [frames], ("wp_mae", "seg_iou", "ctrl_mae"), n_perm=10)
    assert [r["metric"] for r in rows] == ["wp_mae", "ctrl_mae"] and rows[0]["difference"] == 0.0

"""``make gpu-check`` on a CPU: ``device=cpu tiny=true`` runs the script's whole logic at toy size (the
"device" is the CPU too, so the parity numbers are trivial; the plumbing, files and tables are not)."""

from __future__ import annotations

import json
import math

import pytest
import torch

from seqdeepipc import gpu_check
from seqdeepipc.gpu_check import compare_training, parse_args, to_markdown


@pytest.fixture(autouse=True)
def threads_restored():
    threads = torch.get_num_threads()
    yield
    assert torch.get_num_threads() == threads  # run() puts its thread count back


def test_the_fast_path_writes_json_and_markdown_with_every_phase(tmp_path):
    args = parse_args(["device=cpu", "tiny=true", "models=seq_deepipc", "seq=1", "precisions=32",
                       "steps=1", "train=false", "bench=false", "threads=1", f"out={tmp_path}"])  # fmt: skip
    assert (args.hw, args.batch, args.workers) == ((32, 64), 2, 0)  # tiny's defaults
    report = gpu_check.run(args)
    saved = json.loads((tmp_path / "gpu_check.json").read_text())
    assert saved["ok"] is True and report["ok"] is True
    fp32, fp32_cl = saved["first_step"]
    assert (fp32["precision"], fp32["channels_last"], fp32["max_rel_diff"]) == (
        "32",
        False,
        0.0,
    )  # bit for bit
    assert set(fp32["cpu"]) == {"seg", "depth", "waypoints", "control", "total"}
    assert fp32_cl["channels_last"] and fp32_cl["ok"] and fp32_cl["max_rel_diff"] <= gpu_check.FP32_RTOL
    assert fp32["weights_cpu"] == fp32["weights_device"] and fp32["weights_cpu"] != [1.0, 1.0, 1.0]
    rows = saved["throughput"]
    assert [(r["precision"], r["channels_last"]) for r in rows] == [("32", False), ("bf16-mixed", True)]
    assert all(r["finite"] and r["samples_per_s"] > 0 and r["peak_mib"] is None for r in rows)
    md = (tmp_path / "gpu_check.md").read_text()
    assert "| seq_deepipc | 1 | 32 | " in md and "| seq_deepipc | 1 | bf16-mixed | yes | " in md
    assert "not run (train=false)" in md and "not run (bench=false)" in md


def test_arguments_are_refused_by_name():
    with pytest.raises(
        ValueError, match=r"^model=x: no such key; the keys are out, device, models, seq, size"
    ):
        parse_args(["model=x"])
    with pytest.raises(
        ValueError, match=r"batch=two: Value 'two' of type 'str' could not be converted to Integer"
    ):
        parse_args(["batch=two"])
    with pytest.raises(ValueError, match=r"gpu_check: size='100x200': expected HxW with multiples of 32"):
        parse_args(["size=100x200"])
    with pytest.raises(
        ValueError, match=r"precisions=\['fp8'\]: expected some of \['32', 'bf16-mixed', '16-mixed'\]"
    ):
        parse_args(["device=cpu", "precisions=fp8"])
    with pytest.raises(ValueError, match=r"models=\['resnet'\]"):
        parse_args(["device=cpu", "models=resnet"])
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device=cuda but torch.cuda.is_available\(\) is False"):
            parse_args([])


def test_training_metrics_are_compared_with_the_stated_tolerance():
    cpu = {"metrics": {"test/seg_iou": 0.50, "test/wp_mae": 0.10}}
    close = {"metrics": {"test/seg_iou": 0.50 * (1 + gpu_check.TRAIN_RTOL * 0.9), "test/wp_mae": 0.115}}
    far = {"metrics": {"test/seg_iou": 0.50, "test/wp_mae": 0.10 + gpu_check.TRAIN_ATOL * 1.5}}
    assert compare_training(cpu, close)["ok"] is True
    result = compare_training(cpu, far)
    assert result["ok"] is False and result["metrics"]["test/seg_iou"]["ok"] is True
    assert result["metrics"]["test/wp_mae"]["bound"] == pytest.approx(
        gpu_check.TRAIN_ATOL
    )  # 0.02 > 15 % of 0.1
    assert compare_training(cpu, {"rc": 1}) == {
        "ok": False,
        "reason": "a training run failed (see its train.log)",
    }
    missing = compare_training(cpu, {"metrics": {"test/seg_iou": 0.5}})
    assert missing["ok"] is False and math.isnan(missing["metrics"]["test/wp_mae"]["device"])


def test_a_failed_gate_is_marked_in_the_table():
    row = {"model": "huang", "seq": 3, "precision": "32", "channels_last": False, "cpu": {"total": 1.0}, "device": {"total": 1.1},
           "max_rel_diff": 0.1, "tolerance": 1e-4, "ok": False}  # fmt: skip
    report = {"environment": {"device": "cuda", "gpu": "H100", "torch": "x"}, "seconds": 1.0, "ok": False,
              "first_step": [row], "throughput": [], "args": {"batch": 5, "size": [128, 256]},
              "training": {"skipped": True}, "export": {"ok": True, "reason": "not run"}, "bench": None}  # fmt: skip
    md = to_markdown(report)
    assert "Device: H100 (cuda)" in md and "all gates passed: **NO**" in md
    assert "| huang | 3 | 32 | no | 1 | 1.1 | 0.1 | 0.0001 | **NO** |" in md


@pytest.mark.slow
def test_the_whole_check_runs_on_the_cpu_at_toy_size(tmp_path):
    """Every phase: all models at K = 1 and 3, three trainings, the export and the benchmarks."""
    args = parse_args(["device=cpu", "tiny=true", "threads=1", f"out={tmp_path}"])
    report = gpu_check.run(args)
    assert len(report["first_step"]) == 4 * 2 * 5 and len(report["throughput"]) == 4 * 2 * 2
    assert all(r["ok"] for r in report["first_step"] + report["throughput"])
    # bf16 and fp16 autocast did change the numbers (fp32 NCHW is the CPU against itself: equal)
    nchw = [r for r in report["first_step"] if not r["channels_last"]]
    assert all((r["max_rel_diff"] == 0.0) == (r["precision"] == "32") for r in nchw)
    runs = report["training"]["runs"]
    assert [r["rc"] for r in runs] == [0, 0, 0] and all("metrics" in r for r in runs)
    assert all(c["ok"] for c in report["training"]["comparisons"].values()), report["training"]
    assert report["export"]["ok"] and report["export"]["cpu_parity_max_abs_diff"] <= 1e-5
    assert report["bench"]["ok"] and (tmp_path / "bench" / "results.md").is_file()
    assert report["ok"] and (tmp_path / "gpu_check.md").is_file()

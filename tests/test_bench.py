"""The speed benchmarks (seqdeepipc.bench / seqdeepipc.benchmarks): arguments, record schema and units
on a tiny configuration, the streaming path, FLOP and memory probes, and the targets section.
Nothing here asserts a timing."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import torch

from seqdeepipc import bench
from seqdeepipc.benchmarks import models
from seqdeepipc.benchmarks.args import VARIANTS, WHATS, parse_args
from seqdeepipc.benchmarks.common import PeakMemory, record, time_interleaved, torch_threads
from seqdeepipc.benchmarks.cost import count_flops
from seqdeepipc.benchmarks.inputs import frame_inputs, random_batch
from seqdeepipc.benchmarks.latency import StreamingStep, _decide_inputs
from seqdeepipc.benchmarks.report import evaluate_targets, summary_markdown, targets_markdown
from seqdeepipc.nets import list_models

TINY = (32, 64)
TINY_ARGS = [
    "size=32x64",
    "repeats=1",
    "min_time=0",
    "warmup=0",
    "train_repeats=1",
    "device=cpu",
    "threads=1",
    "matmul_n=128",  # a CPU without native bf16 takes minutes for the default 2048
]


@pytest.fixture(autouse=True)
def _one_thread_and_free_nets():
    # one intra-op thread: on a shared 2-core machine two threads mostly wait on each other
    with torch_threads(1):
        yield
    models.clear()


# ------------------------------------------------------------------------------------------- arguments
def test_defaults_cover_every_model_k_and_benchmark():
    args = parse_args([])
    assert args.models == list_models(study_only=True) and args.seq == [1, 3] and args.what == list(WHATS)
    assert args.hw == (128, 256) and args.batch_size == 5 and args.fusions == ["ema", "sum"]
    assert args.variants_for("cpu") == ["fp32"] and args.variants_for("cuda") == list(VARIANTS)
    assert args.device == (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])


def test_parse_lists_size_bools_and_quick():
    args = parse_args(["models=aim_mt,huang", "seq=1,2", "size=64x96", "variants=bf16", "profile=yes"])
    assert args.models == ["aim_mt", "huang"] and args.seq == [1, 2] and args.hw == (64, 96)
    assert args.variants_for("cpu") == ["bf16"] and args.profile is True
    quick = parse_args(["repeats=4", "quick=true"])  # an explicit value wins over quick, in any order
    assert quick.quick and quick.repeats == 4 and quick.train_repeats == 1 and quick.batches == 5


@pytest.mark.parametrize(
    "argv, message",
    [
        (["models=resnet"], "unknown models=resnet; expected some of " + ", ".join(list_models())),
        (["device=tpu"], "unknown device=tpu"),
        (["variants=fp16"], "unknown variants=fp16"),
        (["fusions=max"], "unknown fusions=max"),
        (["size=30x64"], "size=30x64: H and W must be positive multiples of 32"),
        (["size=big"], r"size='big': expected a size H x W \(rows x columns\), e.g. size=128x256"),
        (["quick=maybe"], r"quick=maybe: Value 'maybe' is not a valid bool"),
        (["speed=3"], r"speed=3: no such key; the keys are what, models, seq, device"),
        (["seq=0,1"], "every K must be >= 1"),
        (["repeats=0"], "repeats=0 must be >= 1"),
        (["min_time=-1"], "min_time=-1.0 must be >= 0"),
        (["matmul_n=0"], r"matmul_n=0 must be >= 1 \(or null for the device's default\)"),
        (["models="], "models= is empty"),
    ],
)
def test_parse_refuses_with_the_key_named(argv, message):
    with pytest.raises(ValueError, match=message):
        parse_args(argv)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_requested_without_a_gpu_is_refused():
    with pytest.raises(ValueError, match="device=cuda but torch.cuda.is_available"):
        parse_args(["device=cuda"])


def test_registry_matches_the_argument_names():
    assert tuple(bench.BENCHMARKS) == WHATS


# ------------------------------------------------------------------------------ every benchmark, tiny
UNITS = {
    "params": "params",
    "gflops": "GFLOP",
    "memory": "MiB",
    "eager": "ms",
    "torchscript": "ms",
    "streaming": "ms",
    "train": "samples/s",
    "train_share": "%",
    "matmul_peak": "GFLOP/s",
    "bev": "ms",
}


def test_model_benchmarks_write_records_with_their_units(tmp_path):
    out = tmp_path / "bench"
    what = "what=cost,eager,torchscript,streaming,train,matmul,bev"
    records = bench.main(["models=aim_mt", "seq=1", what, f"out={out}", "profile=true", *TINY_ARGS])
    assert {r["what"] for r in records} == set(UNITS)
    for r in records:
        assert list(r)[:8] == ["model", "seq", "what", "device", "median", "min", "max", "unit"]
        assert r["unit"] == UNITS[r["what"]], r
        assert r["min"] <= r["median"] <= r["max"] and r["device"] == "cpu"
        assert r["model"] in ("aim_mt", "-")
    by = {(r["what"], r.get("step"), r.get("mode"), r.get("phase")): r for r in records}
    assert by[("params", None, None, None)]["median"] == 27_967_063  # Table 2
    # one frame: a streaming step is the full forward
    assert (
        by[("gflops", "streaming", None, None)]["median"] == by[("gflops", "forward", None, None)]["median"]
    )
    assert {m for (w, _, m, _) in by if w == "streaming"} == {"eager", "torchscript"}
    assert {p for (w, _, _, p) in by if w == "memory"} == {"inference", "train"}
    assert by[("matmul_peak", None, None, None)]["n"] == 128  # matmul_n=
    train = by[("train", None, None, None)]
    assert (
        train["batch"] == 5
        and train["threads"] == 1
        and train["step_ms"] == pytest.approx(5000 / train["median"])
    )
    assert json.loads((out / "results.json").read_text()) == records
    md = (out / "results.md").read_text()
    assert "## Summary" in md and "## Targets" in md and "| cpu | aim_mt | 1 | 27.97 |" in md
    assert "torch threads 1" in md
    profiles = sorted(p.name for p in (out / "profiles").iterdir())
    assert "eager_aim_mt_K1_cpu_fp32.txt" in profiles and "train_aim_mt_K1_cpu_fp32.txt" in profiles
    assert "Self CPU" in (out / "profiles" / "eager_aim_mt_K1_cpu_fp32.txt").read_text()


def test_torchscript_alone_times_the_scripted_net(tmp_path):
    records = bench.main(["models=aim_mt", "seq=1,2", "what=torchscript", f"out={tmp_path}", *TINY_ARGS])
    assert [(r["what"], r["seq"], r["unit"]) for r in records] == [
        ("torchscript", 1, "ms"),
        ("torchscript", 2, "ms"),
    ]


def test_interleaved_timing_runs_in_rounds_until_repeats_and_min_time():
    calls = []
    runners = {"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}
    times = time_interleaved(runners, "cpu", warmup=1, repeats=3)
    assert calls == ["a", "b"] + ["a", "b"] * 3 and [len(t) for t in times.values()] == [3, 3]
    calls.clear()
    times = time_interleaved({"a": lambda: time.sleep(0.01)}, "cpu", warmup=0, repeats=1, min_seconds=0.05)
    assert 5 <= len(times["a"]) <= 6 and all(t >= 10.0 for t in times["a"])
    times = time_interleaved({"a": lambda: None}, "cpu", warmup=0, repeats=1, min_seconds=60, max_repeats=4)
    assert len(times["a"]) == 4


def test_bev_benchmark_projects_batch_times_k_frames(tmp_path):
    records = bench.main(["what=bev", "seq=1,3", "batch_size=2", f"out={tmp_path}", *TINY_ARGS])
    assert [(r["seq"], r["frames"], r["unit"], r["batch"]) for r in records] == [
        (1, 2, "ms", 2),
        (3, 6, "ms", 2),
    ]


@pytest.mark.slow  # about 45 s where the CPU lacks native bf16; test_gpu_paths covers bf16 autocast on the CPU
def test_bf16_autocast_variant_runs_on_cpu(tmp_path):
    records = bench.main(
        ["models=aim_mt", "seq=1", "what=eager,train", "variants=bf16", f"out={tmp_path}", *TINY_ARGS]
    )
    assert {(r["what"], r.get("variant")) for r in records} >= {("eager", "bf16"), ("train", "bf16")}
    assert next(r for r in records if r["what"] == "train_share")["unit"] == "%"


def test_synthetic_benchmark_at_a_given_size(tmp_path):
    records = bench.main(["what=synthetic", "frames=2", f"out={tmp_path}", *TINY_ARGS])
    (r,) = records
    assert (r["what"], r["unit"], r["image"], r["frames_per_route"], r["routes"]) == (
        "synthetic",
        "frames/s",
        "64x32",
        2,
        2,
    )


def test_closed_loop_benchmark_reports_steps_per_second(tmp_path):
    records = bench.main(["what=closed_loop", f"out={tmp_path}", *TINY_ARGS])
    (r,) = records
    assert (r["what"], r["unit"], r["policy"], r["image"]) == ("closed_loop", "steps/s", "oracle", "64x32")
    assert r["min"] > 0 and "closed_loop" in (tmp_path / "results.md").read_text()


# --------------------------------------------------------------------------------------------- streaming
def _window_forward(net, batch, k_last):
    """The full forward on the last ``k_last`` frames of ``batch`` (what streaming must reproduce)."""
    return net({key: (v[:, -k_last:] if v.dim() == 5 else v) for key, v in batch.items()})


@pytest.mark.parametrize("fusion", ["ema", "sum"])
def test_streaming_encodes_only_the_new_frame_and_matches_the_full_forward(fusion):
    net = models.get_net("seq_deepipc", TINY, "cpu", fusion).eval()
    calls = []
    encode = net.encode_frame

    def counting(rgb, points, depth):
        calls.append(rgb.shape)
        return encode(rgb, points, depth)

    net.encode_frame = counting
    stream = random_batch(1, 4, TINY, seed=4)
    step = StreamingStep(net, k=3)
    rest = _decide_inputs(net, stream)
    with torch.no_grad():
        for i in range(4):
            out = step(*frame_inputs(stream, i, net.reads_points, net.reads_depth), *rest)
        assert len(calls) == 4  # one encode per step, never K
        del net.encode_frame
        expected = _window_forward(net, stream, 3)
    assert set(out) == set(expected)
    for key in expected:
        torch.testing.assert_close(out[key], expected[key], rtol=1e-4, atol=1e-5)


def test_streaming_start_up_repeats_the_oldest_frame():
    net = models.get_net("aim_mt", TINY, "cpu").eval()
    one = random_batch(1, 1, TINY, seed=5)
    step = StreamingStep(net, k=3)
    with torch.no_grad():
        out = step(*frame_inputs(one, 0, False, False), *_decide_inputs(net, one))
        three = {**one, "rgb": one["rgb"].repeat(1, 3, 1, 1, 1)}
        torch.testing.assert_close(out["waypoints"], net(three)["waypoints"])
    with pytest.raises(ValueError, match="k must be >= 1"):
        StreamingStep(net, k=0)


def test_streaming_flops_do_not_grow_with_k(tmp_path):
    records = bench.main(["models=seq_deepipc", "seq=1,3", "what=cost", f"out={tmp_path}", *TINY_ARGS])
    flops = {(r["seq"], r["step"], r.get("fusion")): r["median"] for r in records if r["what"] == "gflops"}
    for fusion in ("ema", "sum"):
        assert flops[(3, "streaming", fusion)] == flops[(1, "streaming", fusion)]
    assert flops[(3, "forward", None)] > 2 * flops[(1, "forward", None)]
    assert flops[(1, "streaming", "ema")] == flops[(1, "forward", None)]


# ------------------------------------------------------------------------------------ FLOPs and memory
def test_grouped_conv_backward_flops_count_each_gradient_once():
    conv = torch.nn.Conv2d(8, 8, 3, padding=1, groups=8, bias=False)
    forward = 2 * (2 * 6 * 10) * 8 * 1 * 9  # 2 x N*H*W x C_out x C_in/groups x k*k
    x = torch.randn(2, 8, 6, 10, requires_grad=True)
    assert count_flops(lambda: conv(x)) == forward
    assert count_flops(lambda: conv(x).sum().backward()) == 3 * forward  # forward, grad input, grad weight
    assert count_flops(lambda: conv(x.detach()).sum().backward()) == 2 * forward  # no grad input


@pytest.mark.skipif(not Path("/proc/self/clear_refs").exists(), reason="needs Linux /proc")
def test_peak_memory_sees_a_block_allocation_after_an_earlier_peak():
    big = torch.ones(64 * 2**20 // 4)  # an earlier 64 MiB peak must not hide the next, smaller one
    del big
    with PeakMemory("cpu") as mem:
        block = torch.ones(32 * 2**20 // 4)
        del block
    if mem.mib is None:
        pytest.skip("the kernel refused to reset the peak RSS")
    assert 30 <= mem.mib < 64


# -------------------------------------------------------------------------------------------- targets
def _r(what, model, seq, median, lo, hi, unit="ms", **extra):
    return record(what, seq, [lo, median, hi], unit, model=model, **extra)


SYNTHETIC = [
    _r("streaming", "seq_deepipc", 1, 100.0, 95.0, 105.0, fusion="ema", mode="eager", variant="fp32"),
    _r("streaming", "seq_deepipc", 3, 110.0, 105.0, 115.0, fusion="ema", mode="eager", variant="fp32"),
    _r("streaming", "seq_deepipc", 1, 100.0, 99.0, 101.0, fusion="sum", mode="eager", variant="fp32"),
    _r("streaming", "seq_deepipc", 3, 130.0, 128.0, 132.0, fusion="sum", mode="eager", variant="fp32"),
    _r("eager", "deepipc", 1, 50.0, 49.0, 51.0, variant="fp32", fusion="ema"),
    _r("torchscript", "deepipc", 1, 45.0, 44.0, 46.0, variant="fp32", fusion="ema"),
    _r("train", "seq_deepipc", 1, 2.5, 2.45, 2.55, unit="samples/s", batch=5, variant="fp32", fusion="ema"),
    _r("data", "-", 1, 7.0, 6.5, 7.2, unit="samples/s", workers=2),
    _r("data", "-", 1, 100.0, 90.0, 110.0, unit="samples/s", workers=0),
    _r("bev", "-", 1, 10.0, 9.0, 11.0, batch=5),
]


def test_targets_met_and_missed_from_the_records():
    checks = {(c.target.split()[0], c.subject): c for c in evaluate_targets(SYNTHETIC)}
    ema = checks[("streaming", "seq_deepipc ema eager cpu")]
    assert ema.value == pytest.approx(1.1) and ema.status == "met (within noise)"  # 115/95 > 1.2
    sum_ = checks[("streaming", "seq_deepipc sum eager cpu")]
    assert sum_.value == pytest.approx(1.3) and sum_.status == "missed"  # even 128/101 > 1.2
    deepipc = checks[("streaming", "deepipc")]
    assert deepipc.status == "not measured" and deepipc.value is None
    ts = checks[("TorchScript", "deepipc K=1 forward cpu")]
    assert ts.value == pytest.approx(0.9) and ts.status == "met"
    loader = checks[("loader", "seq_deepipc K=1 cpu")]  # the workers=2 record, not workers=0; 7.2/2.45 < 3
    assert loader.value == pytest.approx(2.8) and loader.status == "missed"
    bev = checks[("BEV", "K=1 cpu")]  # 10 ms of a 5 / 2.5 samples/s = 2000 ms step
    assert bev.value == pytest.approx(0.5) and bev.status == "met" and bev.limit == "< 5 %"
    assert len(checks) == 6


def test_targets_markdown_rows_and_tally():
    md = targets_markdown(evaluate_targets(SYNTHETIC))
    assert (
        "| streaming K=3 <= 1.2 x K=1 | seq_deepipc ema eager cpu | 1.10x | <= 1.2x | met (within noise) "
        "| K=3 110.0 ms / K=1 100.0 ms |" in md
    )
    assert "| BEV projection < 5 % of a seq_deepipc training step | K=1 cpu | 0.50 % | < 5 % | met |" in md
    assert "3 met, 2 missed, 1 not measured." in md


def test_targets_without_records_are_not_measured():
    statuses = {c.target.split()[0]: c.status for c in evaluate_targets([])}
    assert statuses == {
        "streaming": "not measured",
        "TorchScript": "not measured",
        "loader": "not measured",
        "BEV": "not measured",
    }


def test_summary_row_per_model_and_k():
    records = [
        record("params", None, [12_290_648], "params", model="seq_deepipc"),
        _r("eager", "seq_deepipc", 3, 80.0, 70.0, 90.0, variant="fp32", fusion="ema"),
        _r("streaming", "seq_deepipc", 3, 30.0, 29.0, 31.0, variant="fp32", fusion="ema", mode="eager"),
        _r("streaming", "seq_deepipc", 3, 99.0, 99.0, 99.0, variant="fp32", fusion="sum", mode="eager"),
    ]
    (row,) = [line for line in summary_markdown(records).splitlines() if line.startswith("| cpu")]
    assert row == "| cpu | seq_deepipc | 3 | 12.29 | - | - | - | - | 80.0 | - | 30.0 / - | - | - |"


# ------------------------------------------------------------------------------- full vs drive artifact
def test_parse_heads_with_optimisations_and_refusals():
    assert parse_args([]).heads == ["full"]
    args = parse_args(["heads=full,drive,drive+freeze+channels_last"])
    assert args.heads == ["full", "drive", "drive+freeze+channels_last"]
    for argv, message in (
        (["heads=half"], "unknown heads=half"),
        (["heads=drive+fast"], r"heads=drive\+fast: optimize must list"),
        (["heads=drive,drive"], "names an artifact twice"),
        (["heads="], "heads= is empty"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_args(argv)


def test_full_and_drive_artifacts_timed_in_the_same_rounds(tmp_path):
    """heads=full,drive: every scripted record names its heads, and each drive latency has a per-round
    ratio to the full one's (the forward at every K and the scripted streaming step)."""
    out = tmp_path / "bench"
    argv = ["models=aim_mt", "seq=1,3", "what=torchscript,streaming", "heads=full,drive", f"out={out}"]
    records = bench.main(argv + TINY_ARGS)
    timed = [r for r in records if r["what"] in ("torchscript", "streaming")]
    assert {(r["what"], r.get("mode"), r["seq"], r["heads"]) for r in timed} == {
        ("torchscript", None, 1, "full"),
        ("torchscript", None, 3, "full"),
        ("torchscript", None, 1, "drive"),
        ("torchscript", None, 3, "drive"),
        ("streaming", "eager", 1, "full"),
        ("streaming", "eager", 3, "full"),
        ("streaming", "torchscript", 1, "full"),
        ("streaming", "torchscript", 3, "full"),
        ("streaming", "torchscript", 1, "drive"),
        ("streaming", "torchscript", 3, "drive"),
    }
    assert all(r["optimize"] == "none" for r in timed)
    ratios = [r for r in records if r["what"] == "ratio_to_full"]
    assert sorted((r["of"], r["seq"]) for r in ratios) == [
        ("streaming", 1), ("streaming", 3), ("torchscript", 1), ("torchscript", 3),
    ]  # fmt: skip
    for r in ratios:
        assert r["unit"] == "x" and r["heads"] == "drive" and r["min"] <= r["median"] <= r["max"]
        drive = next(
            t for t in timed if t["what"] == r["of"] and t["seq"] == r["seq"] and t["heads"] == "drive"
        )
        assert r["ms"] == drive["median"]
    md = (out / "results.md").read_text()
    assert (
        "## Artifacts against the full one" in md and "| aim_mt | 1 | torchscript | - | cpu | drive |" in md
    )
    # the summary and the TorchScript <= eager target read the full artifact only
    (row,) = [line for line in md.splitlines() if line.startswith("| cpu | aim_mt | 1 |")]
    full_ts = next(t for t in timed if t["what"] == "torchscript" and t["seq"] == 1 and t["heads"] == "full")
    assert f"| {full_ts['median']:.1f} |" in row


def test_drive_target_from_the_per_round_ratios():
    def ratio(median, lo, hi, optimize="none", seq=1, model="seq_deepipc"):
        return _r("ratio_to_full", model, seq, median, lo, hi, unit="x", of="torchscript", mode="torchscript",
                  heads="drive", optimize=optimize, variant="fp32", fusion="ema", ms=70.0, full_ms=100.0)  # fmt: skip

    records = [
        ratio(0.70, 0.65, 0.72),
        ratio(0.72, 0.60, 0.80, optimize="freeze"),
        ratio(0.80, 0.78, 0.82, optimize="fold+channels_last"),
        ratio(0.50, 0.40, 0.60, seq=3),  # K=3: not the target's
        ratio(0.50, 0.40, 0.60, model="aim_mt"),  # not the proposed model
    ]
    checks = [c for c in evaluate_targets(records) if c.target.startswith("drive artifact")]
    assert [(c.subject, c.status) for c in checks] == [
        ("seq_deepipc torchscript ema cpu drive", "met"),
        ("seq_deepipc torchscript ema cpu drive+freeze", "met (within noise)"),
        ("seq_deepipc torchscript ema cpu drive+fold+channels_last", "missed"),
    ]
    assert checks[0].value == pytest.approx(0.70) and checks[0].limit == "<= 0.75x"
    assert "per-round ratio 0.65..0.72" in checks[0].numbers
    assert not [c for c in evaluate_targets(SYNTHETIC) if c.target.startswith("drive artifact")]


def test_the_page_cache_warm_up_reads_the_training_split_at_the_size_once(tmp_path):
    from seqdeepipc.benchmarks.fit import warm_page_cache

    packed = tmp_path / ".seqdeepipc_cache" / "packed"
    (packed / "32x64-nan-f32-aa" / "train").mkdir(parents=True)
    (packed / "32x64-nan-f32-aa" / "train" / "r00.rgb.npy").write_bytes(b"x" * 1000)
    (packed / "32x64-nan-f32-aa" / "manifest.json").write_bytes(b"{}")
    (packed / "32x64-nan-f32-aa" / "val").mkdir()
    (packed / "32x64-nan-f32-aa" / "val" / "r00.rgb.npy").write_bytes(b"v" * 300)  # not what a fit reads
    (packed / "64x128-nan-f32-bb" / "train").mkdir(parents=True)
    (packed / "64x128-nan-f32-bb" / "train" / "r00.rgb.npy").write_bytes(b"y" * 5000)  # another size
    assert warm_page_cache(tmp_path, (32, 64), chunk=64) == 1000
    assert warm_page_cache(tmp_path / "nothing packed", (32, 64)) == 0

"""The prepared GPU check: ``make gpu-check`` = ``python -m seqdeepipc.gpu_check [key=value ...]``.

One command on one GPU, no downloads (it writes its own synthetic data), about 6 of its 8 minutes:

1. **first step**: for each model at K = 1 and 3, one training step (the per-batch path of
   ``NavModule.training_step`` on a one-batch epoch: losses, MGN total, scaled backward, MGN's weight step,
   AdamW) from the same initial weights and batch on the CPU in fp32 and on the device in ``32``,
   ``bf16-mixed`` (each NCHW and channels_last) and ``16-mixed`` (fp16 autocast + GradScaler). Gates:
   fp32 losses equal within 1e-4 relative (TF32 off for this step), bf16 / fp16 losses finite and within
   5 % of the CPU's.
2. **throughput**: 50 more steps per model and K on the device, in fp32 and in ``trainer=gpu``'s setting
   (bf16-mixed + channels_last): samples/s and peak memory; the last losses must be finite.
3. **training**: ``profile=quick`` Seq-DeepIPC K = 3 for a few epochs, on the CPU and on the device with
   ``trainer=gpu`` (and with its fp32 variant), same seed and data; every test metric within
   ``TRAIN_RTOL`` relative or ``TRAIN_ATOL`` absolute of the CPU run's (runs are seeded, but two devices'
   rounding differs and the trajectories drift apart; the tolerance is that of such drift, not of a
   seed change).
4. **export** of the device-trained best checkpoint: TorchScript with the export's own CPU parity check
   (1e-5), then the scripted file run on the device against the eager CPU network.
5. **benchmarks**: ``python -m seqdeepipc.bench device=cuda ...`` (time-capped, into ``OUT/bench``).

Writes ``OUT/gpu_check.json`` and ``OUT/gpu_check.md``; the exit status is 0 when every gate passes.

The keys, their types and defaults: :class:`GpuCheckConfig` (``--help`` prints them; lists comma-separated
or ``[a,b]``); a null size, batch, steps, epochs or workers takes :data:`FULL`'s value, or :data:`TINY`'s
with ``tiny=true``. ``device=cpu tiny=true`` runs the whole logic at toy size on a CPU (the "device" is then the CPU too:
trivial equality, but every phase, file and table is exercised), which is how the tests run it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from seqdeepipc.benchmarks.inputs import random_batch
from seqdeepipc.config import ALLOWED_SEQ, hydra_main, parse_size, typed_config
from seqdeepipc.errors import InputError
from seqdeepipc.nets.registry import list_models, proposed_model
from seqdeepipc.training.losses import LOSS_TASKS, task_losses
from seqdeepipc.training.weighting import PAPER_GROUPS, MGNAsCoded

PRECISIONS = ("32", "bf16-mixed", "16-mixed")
FP32_RTOL = 1e-4  # first-step fp32 losses, device vs CPU
MIXED_RTOL = 0.05  # first-step bf16 / fp16 losses vs the CPU's fp32
TRAIN_RTOL, TRAIN_ATOL = 0.15, 0.02  # quick-training test metrics, device vs CPU
EXPORT_ATOL = 1e-3  # scripted graph on the device vs eager CPU, per continuous output
BEV_MISMATCH = 1e-3  # share of BEV cells allowed to differ (a near-tied argmax may flip)
LR = WEIGHT_DECAY = 1e-4  # variant=paper's protocol
TRAIN_METRICS = ("test/seg_iou", "test/seg_miou", "test/depth_mae", "test/wp_mae", "test/ctrl_mae")
BENCH_WHAT = "cost,eager,torchscript,streaming,train,matmul,bev,fit"


@dataclass
class GpuCheckConfig:
    out: str = "logs/gpu_check"  # gpu_check.json, gpu_check.md, the phases' logs and bench/
    device: str = "cuda"  # cuda, or cpu (with tiny=true: the whole logic at toy size, how the tests run it)
    models: list[str] | None = None  # null = the registry's study models
    seq: list[int] = field(default_factory=lambda: [1, 3])  # the K of the first step and throughput phases
    size: str | None = None  # input H x W (multiples of 32); null = FULL's / TINY's
    batch: int | None = None  # the batch size; null = FULL's / TINY's
    steps: int | None = None  # throughput steps per model and K; null = FULL's / TINY's
    epochs: int | None = None  # epochs of the training phase; null = FULL's / TINY's
    precisions: list[str] = field(default_factory=lambda: list(PRECISIONS))  # of the first step
    train: bool = True  # phases 3 and 4 (training on CPU and device, export of the device-trained checkpoint)
    bench: bool = True  # phase 5 (python -m seqdeepipc.bench device=<device>, time-capped into <out>/bench)
    budget: float = 480.0  # seconds for the whole check; the benchmarks get what is left
    workers: int | None = None  # data generation and loading workers; null = FULL's / TINY's
    threads: int = 0  # torch CPU threads here and in the training runs; 0 = torch's default
    tiny: bool = False  # toy sizes (explicit values still win)

    @property
    def out_dir(self) -> Path:
        return Path(self.out)

    @property
    def hw(self) -> tuple[int, int]:
        """The input (H, W)."""
        return parse_size(self.size)


# a null key's value: the full-size check's, or tiny=true's toy one
FULL = {"size": "128x256", "batch": 5, "steps": 50, "epochs": 3, "workers": 8}
TINY = {"size": "32x64", "batch": 2, "steps": 2, "epochs": 1, "workers": 0}


def parse_args(argv: list[str]) -> GpuCheckConfig:
    """The command line's ``key=value`` arguments as the settings the phases run with (:func:`settled`)."""
    return settled(typed_config("gpu_check", GpuCheckConfig, argv))


def settled(cfg: GpuCheckConfig) -> GpuCheckConfig:
    """``cfg`` with every null filled (the study's models, :data:`FULL` or :data:`TINY`) and checked; a
    bad value is refused by its key."""
    filled = {key: value for key, value in (TINY if cfg.tiny else FULL).items() if getattr(cfg, key) is None}
    args = replace(
        cfg, models=list_models(study_only=True) if cfg.models is None else list(cfg.models), **filled
    )
    h, w = args.hw
    if h % 32 or w % 32:
        raise InputError(f"gpu_check: size={args.size!r}: expected HxW with multiples of 32 (e.g. 128x256)")
    if args.device not in ("cuda", "cpu"):
        raise InputError(f"gpu_check: device={args.device!r}: expected cuda or cpu")
    if args.device == "cuda" and not torch.cuda.is_available():
        raise InputError(
            "gpu_check: device=cuda but torch.cuda.is_available() is False; device=cpu tiny=true tests the plumbing"
        )
    unknown = [m for m in args.models if m not in list_models()]
    if unknown or not args.models:
        raise InputError(f"gpu_check: models={args.models}: expected some of {list_models()}")
    if not args.seq or any(k not in ALLOWED_SEQ for k in args.seq):
        raise InputError(f"gpu_check: seq={args.seq}: expected some of 1, 2, 3")
    if not args.precisions or any(p not in PRECISIONS for p in args.precisions):
        raise InputError(f"gpu_check: precisions={args.precisions}: expected some of {list(PRECISIONS)}")
    for key in ("batch", "steps", "epochs"):
        if getattr(args, key) < 1:
            raise InputError(f"gpu_check: {key}={getattr(args, key)}: expected >= 1")
    return args


# --------------------------------------------------------------------------------------- one step
def autocast(device: str, precision: str) -> contextlib.AbstractContextManager:
    if precision == "32":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if precision == "bf16-mixed" else torch.float16
    return torch.autocast(device_type=device, dtype=dtype)


@contextlib.contextmanager
def true_fp32():
    """TF32 off for matmuls and convolutions (on CUDA they round to 10 mantissa bits by default)."""
    saved = (torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
    saved_precision = torch.get_float32_matmul_precision()
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    torch.set_float32_matmul_precision("highest")
    try:
        yield
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
        torch.set_float32_matmul_precision(saved_precision)


def to_device(batch: dict[str, Tensor], device: str, channels_last: bool) -> dict[str, Tensor]:
    from seqdeepipc.training.lit import IMAGE_KEYS, frames_channels_last

    out = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    if channels_last:
        out.update({k: frames_channels_last(out[k]) for k in IMAGE_KEYS if k in out})
    return out


class Trainee:
    """A net, the paper's MGN weighting and AdamW on one device in one precision: the per-batch path of
    ``NavModule.training_step``, with a GradScaler for ``16-mixed`` as Lightning's plugin uses it."""

    def __init__(
        self, net: torch.nn.Module, state: dict[str, Tensor], device: str, precision: str, channels_last: bool
    ) -> None:
        self.device, self.precision, self.channels_last = device, precision, channels_last
        net.load_state_dict(state)
        self.net = net.to(device).train()
        if channels_last:
            self.net.to(memory_format=torch.channels_last)
        self.tasks = [t for t in LOSS_TASKS if t in net.tasks]
        self.weighting = MGNAsCoded(self.tasks, groups=PAPER_GROUPS).to(device)
        self.optimizer = torch.optim.AdamW(self.net.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
        self.scaler = torch.amp.GradScaler(device) if precision == "16-mixed" else None

    def step(self, batch: dict[str, Tensor], last: bool = False) -> dict[str, Tensor]:
        """One step; ``last``: also MGN's reference losses and weight step (a one-batch epoch)."""
        self.optimizer.zero_grad(set_to_none=True)
        with autocast(self.device, self.precision):
            losses = task_losses(self.net(batch), batch, self.tasks)
            if last:
                self.weighting.on_first_batch(losses)
            total = self.weighting.total(losses)
            scale = float(self.scaler.get_scale()) if self.scaler is not None else 1.0
            (self.scaler.scale(total) if self.scaler is not None else total).backward(retain_graph=last)
            if last:
                shared = {
                    name: self.net.get_parameter(self.net.mgn_params[members[0]])
                    for name, members in self.weighting.members.items()
                }
                self.weighting.on_last_batch(losses, shared, total, lr=LR, grad_scale=scale)
        if self.scaler is not None:
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            self.optimizer.step()
        return {k: v.detach() for k, v in losses.items()} | {"total": total.detach()}


def rel_diff(got: float, want: float) -> float:
    if not (math.isfinite(got) and math.isfinite(want)):
        return math.inf
    return abs(got - want) / max(abs(want), 1e-12)


def _floats(losses: dict[str, Tensor]) -> dict[str, float]:
    return {k: float(v) for k, v in losses.items()}


def new_net(model: str, size: tuple[int, int]) -> torch.nn.Module:
    """An untrained net for inputs of ``size`` (BEV grid = image size), seeded: the same weights each call."""
    from seqdeepipc.benchmarks.models import net_options
    from seqdeepipc.nets import build_net

    torch.manual_seed(0)
    return build_net(model, **net_options(model, size, None))


def first_steps(args: GpuCheckConfig, model: str, k: int) -> list[dict[str, Any]]:
    """The first step on the CPU (fp32) and on the device in every precision, from the same weights."""
    state = {n: t.clone() for n, t in new_net(model, args.hw).state_dict().items()}
    batch = random_batch(args.batch, k, args.hw, targets=True, seed=k)
    cpu = Trainee(new_net(model, args.hw), state, "cpu", "32", False)
    reference = _floats(cpu.step(batch, last=True))
    rows = []
    # channels_last beside NCHW for the two precisions trainer=gpu offers with it
    variants = [(p, cl) for p in args.precisions for cl in ((False,) if p == "16-mixed" else (False, True))]
    for precision, channels_last in variants:
        trainee = Trainee(new_net(model, args.hw), state, args.device, precision, channels_last)
        with true_fp32() if precision == "32" else contextlib.nullcontext():
            got = _floats(trainee.step(to_device(batch, args.device, channels_last), last=True))
        worst = max(rel_diff(got[t], reference[t]) for t in reference)
        tol = FP32_RTOL if precision == "32" else MIXED_RTOL
        rows.append({
            "model": model, "seq": k, "precision": precision, "channels_last": channels_last,
            "cpu": reference, "device": got,
            "max_rel_diff": worst, "tolerance": tol, "ok": worst <= tol,
            # MGN's task weights after its step (informative: they move by lr x loss)
            "weights_cpu": cpu.weighting.weights().tolist(), "weights_device": trainee.weighting.weights().tolist(),
            "grad_scale": float(trainee.scaler.get_scale()) if trainee.scaler is not None else None,
        })  # fmt: skip
    return rows


def synchronize(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def throughput(
    args: GpuCheckConfig, model: str, k: int, precision: str, channels_last: bool
) -> dict[str, Any]:
    """``args.steps`` steps after one warm-up step: samples/s, peak memory (CUDA), finite last losses."""
    net = new_net(model, args.hw)
    trainee = Trainee(net, net.state_dict(), args.device, precision, channels_last)
    batch = to_device(random_batch(args.batch, k, args.hw, targets=True, seed=k), args.device, channels_last)
    trainee.step(batch)  # warm-up: cudnn autotuning, allocator growth
    if args.device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    synchronize(args.device)
    start = time.perf_counter()
    for _ in range(args.steps):
        losses = trainee.step(batch)
    synchronize(args.device)
    seconds = time.perf_counter() - start
    peak = torch.cuda.max_memory_allocated() / 2**20 if args.device == "cuda" else None
    finite = all(math.isfinite(v) for v in _floats(losses).values())
    return {
        "model": model, "seq": k, "precision": precision, "channels_last": channels_last,
        "steps": args.steps, "batch": args.batch, "samples_per_s": args.steps * args.batch / seconds,
        "ms_per_step": 1000.0 * seconds / args.steps, "peak_mib": peak, "finite": finite, "ok": finite,
    }  # fmt: skip


# --------------------------------------------------------------------------------------- training
def write_data(args: GpuCheckConfig) -> Path:
    """The synthetic dataset of the training phase (written once per output folder)."""
    from seqdeepipc.synthetic import generate

    root = args.out_dir / "data"
    if not (root / "dataset.yml").is_file():
        routes, frames, size = ((2, 1, 1), 45, (64, 32)) if args.tiny else ((4, 2, 2), 60, (256, 128))
        generate(
            root,
            routes=routes,
            frames=frames,
            size=size,
            seed=0,
            workers=max(1, args.workers),
            progress=False,
        )
    return root


def child_env(args: GpuCheckConfig) -> dict[str, str]:
    """The environment of the training and benchmark processes (``threads`` carried over)."""
    env = dict(os.environ)
    if args.threads > 0:
        env["OMP_NUM_THREADS"] = str(args.threads)
    return env


def train_command(args: GpuCheckConfig, root: Path, name: str, overrides: list[str]) -> list[str]:
    run_dir = args.out_dir / "runs" / name
    cmd = [
        sys.executable, "-m", "seqdeepipc.train", f"model={proposed_model()}", "seq=3", "seed=0", "profile=quick",
        f"trainer={'cpu' if name == 'cpu' else 'gpu'}", "logger=none", f"data.root={root}",
        f"paths.root_dir={args.out_dir.resolve()}", f"hydra.run.dir={run_dir.resolve()}",
        f"trainer.max_epochs={args.epochs}", f"data.num_workers={args.workers}", "++trainer.enable_progress_bar=false",
    ]  # fmt: skip
    if args.tiny:
        cmd += ["data.input_size=[32,64]", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
                "trainer.limit_test_batches=2"]  # fmt: skip
    return cmd + overrides


def run_training(
    args: GpuCheckConfig, root: Path, name: str, device: str, overrides: list[str]
) -> dict[str, Any]:
    cmd = train_command(args, root, name, overrides)
    run_dir = args.out_dir / "runs" / name
    run_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with open(run_dir / "train.log", "w") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env=child_env(args))
    out: dict[str, Any] = {"name": name, "device": device, "overrides": overrides, "rc": rc,
                           "seconds": time.perf_counter() - start, "log": str(run_dir / "train.log")}  # fmt: skip
    result = run_dir / "result.json"
    if rc == 0 and result.is_file():
        metrics = json.loads(result.read_text())["metrics"]
        out["metrics"] = {m: metrics[m] for m in TRAIN_METRICS if m in metrics}
        best = run_dir / "checkpoints" / "best.ckpt"
        out["best"] = str(best) if best.is_file() else None
    return out


def training_phase(args: GpuCheckConfig) -> tuple[dict[str, Any], str | None]:
    """The CPU run and the device runs (trainer=gpu as configured, and its fp32 variant); returns the
    report section and the device run's best checkpoint. With device=cpu the "device" runs are
    ``trainer=gpu trainer.accelerator=cpu``: the gpu config's bf16-mixed and channels_last on the CPU."""
    root = write_data(args)
    base = [] if args.device == "cuda" else ["trainer.accelerator=cpu", "float32_matmul_precision=null"]
    fp32 = ["trainer.precision=32", "channels_last=false"]
    fp32 += ["float32_matmul_precision=highest"] if args.device == "cuda" else []
    device_default = run_training(args, root, f"{args.device}-trainer_gpu", args.device, base)
    device_fp32 = run_training(args, root, f"{args.device}-trainer_gpu-fp32", args.device, base + fp32)
    # the quick profile's fast path (clip batches) everywhere; compiled on the device as well
    # (not at toy size on a CPU, the tests' mode: compiling takes minutes there)
    compiled = None
    if not args.tiny:
        compiled = run_training(
            args, root, f"{args.device}-trainer_gpu-compile", args.device, base + ["speed=compiled"]
        )
    cpu = run_training(args, root, "cpu", "cpu", [])
    section = {
        "runs": [cpu, device_default, device_fp32] + ([compiled] if compiled else []),
        "comparisons": {
            f"{args.device} trainer=gpu": compare_training(cpu, device_default),
            f"{args.device} trainer=gpu fp32": compare_training(cpu, device_fp32),
        },
    }
    if compiled:
        section["comparisons"][f"{args.device} trainer=gpu speed=compiled"] = compare_training(cpu, compiled)
    return section, device_default.get("best")


def compare_training(reference: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    """Every test metric of ``run`` within TRAIN_RTOL relative or TRAIN_ATOL absolute of the reference's."""
    if "metrics" not in reference or "metrics" not in run:
        return {"ok": False, "reason": "a training run failed (see its train.log)"}
    rows = {}
    for name, want in reference["metrics"].items():
        got = run["metrics"].get(name, math.nan)
        bound = max(TRAIN_ATOL, TRAIN_RTOL * abs(want))
        rows[name] = {"cpu": want, "device": got, "diff": abs(got - want), "bound": bound,
                      "ok": abs(got - want) <= bound}  # fmt: skip
    return {"ok": bool(rows) and all(r["ok"] for r in rows.values()), "metrics": rows}


# ----------------------------------------------------------------------------------------- export
def export_check(args: GpuCheckConfig, ckpt: str | None) -> dict[str, Any]:
    """Export the device-trained checkpoint (CPU parity inside) and run the scripted file on the device."""
    from seqdeepipc.export import compare_outputs, export, source_from_checkpoint
    from seqdeepipc.runtime.batch import parity_batch

    if not ckpt:
        return {"ok": False, "reason": "no best.ckpt from the device training run"}
    source = source_from_checkpoint(ckpt)
    result = export(source, args.out_dir / "export", formats=("torchscript",), log_to_mlflow=False)
    cpu_parity = result.manifest["parity"]["torchscript"]["max_abs_diff"]
    batch = parity_batch(result.manifest)
    with torch.no_grad():
        expected = source.net(batch)
        scripted = torch.jit.load(str(result.files["torchscript"]), map_location=args.device)
        with true_fp32(), torch.jit.optimized_execution(False):
            got = {k: v.cpu() for k, v in scripted({k: v.to(args.device) for k, v in batch.items()}).items()}
    bev = float((expected["bev"] != got["bev"]).float().mean()) if "bev" in expected else 0.0
    diffs = compare_outputs({k: v for k, v in expected.items() if k != "bev"},
                            {k: v for k, v in got.items() if k != "bev"})  # fmt: skip
    worst = max(diffs.values()) if diffs else 0.0
    return {
        "ok": worst <= EXPORT_ATOL and bev <= BEV_MISMATCH, "file": str(result.files["torchscript"]),
        "cpu_parity_max_abs_diff": cpu_parity, "device_vs_cpu_max_abs_diff": diffs, "bev_mismatch": bev,
        "tolerance": EXPORT_ATOL, "bev_tolerance": BEV_MISMATCH,
    }  # fmt: skip


# ------------------------------------------------------------------------------------------ bench
def run_bench(args: GpuCheckConfig, seconds_left: float) -> dict[str, Any]:
    out = args.out_dir / "bench"
    if args.tiny:
        what = ["what=cost", "models=" + args.models[0], "seq=1", f"size={args.size}"]
    else:
        what = [f"what={BENCH_WHAT}", "quick=true", "fit_paths=reference,fast,compiled"]
    cmd = [sys.executable, "-m", "seqdeepipc.bench", f"device={args.device}", f"out={out}", *what]
    if args.threads > 0:
        cmd.append(f"threads={args.threads}")
    timeout = max(30.0, seconds_left)
    start = time.perf_counter()
    try:
        with open(args.out_dir / "bench.log", "w") as log:
            rc = subprocess.run(
                cmd, stdout=log, stderr=subprocess.STDOUT, timeout=timeout, env=child_env(args)
            ).returncode
    except subprocess.TimeoutExpired:
        rc = None
    results = out / "results.json"
    records = json.loads(results.read_text()) if results.is_file() else []
    return {
        "cmd": " ".join(["python", *cmd[1:]]), "rc": rc, "timed_out": rc is None, "timeout_s": timeout,
        "seconds": time.perf_counter() - start, "records": len(records) if isinstance(records, list) else None,
        "results": str(out / "results.md"), "ok": rc == 0,
    }  # fmt: skip


# ------------------------------------------------------------------------------------------ report
def environment(args: GpuCheckConfig) -> dict[str, Any]:
    env = {"python": platform.python_version(), "torch": torch.__version__, "device": args.device,
           "cpu_threads": torch.get_num_threads(), "host": platform.node()}  # fmt: skip
    if args.device == "cuda":
        props = torch.cuda.get_device_properties(0)
        env.update(gpu=props.name, capability=f"{props.major}.{props.minor}",
                   memory_gib=round(props.total_memory / 2**30, 1), cuda=torch.version.cuda,
                   cudnn=torch.backends.cudnn.version(), bf16=torch.cuda.is_bf16_supported())  # fmt: skip
    return env


def _fmt(x: Any, digits: int = 4) -> str:
    """A table cell; a boolean is a gate (a failed one in bold)."""
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "**NO**"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def to_markdown(report: dict[str, Any]) -> str:
    env = report["environment"]
    lines = [
        "# GPU check",
        "",
        f"Device: {env.get('gpu', env['device'])} ({env['device']}); torch {env['torch']}; "
        f"{report['seconds']:.0f} s; all gates passed: {_fmt(report['ok'])}.",
        "",
        "## First training step (same weights and batch as the CPU's fp32 step)",
        "",
        "| model | K | precision | channels_last | CPU total | device total | max rel diff (tasks) | tolerance | ok |",
        "|---|---:|---|---|---:|---:|---:|---:|---|",
    ]
    for r in report["first_step"]:
        lines.append(
            f"| {r['model']} | {r['seq']} | {r['precision']} | {'yes' if r['channels_last'] else 'no'} | "
            f"{_fmt(r['cpu']['total'], 6)} | "
            f"{_fmt(r['device']['total'], 6)} | {_fmt(r['max_rel_diff'], 3)} | {r['tolerance']:g} | {_fmt(r['ok'])} |"
        )
    lines += ["", f"## Throughput ({report['throughput'][0]['steps'] if report['throughput'] else 0} steps after a warm-up, "
              f"batch {report['args']['batch']}, {report['args']['size']})", "",
              "| model | K | precision | channels_last | samples/s | ms/step | peak MiB | finite |",
              "|---|---:|---|---|---:|---:|---:|---|"]  # fmt: skip
    for r in report["throughput"]:
        lines.append(
            f"| {r['model']} | {r['seq']} | {r['precision']} | {'yes' if r['channels_last'] else 'no'} | "
            f"{r['samples_per_s']:.1f} | {r['ms_per_step']:.1f} | {_fmt(r['peak_mib'])} | {_fmt(r['finite'])} |"
        )
    training = report["training"]
    lines += ["", f"## Quick training, {proposed_model()} K=3 (tolerance: {TRAIN_RTOL:g} relative or {TRAIN_ATOL:g} "
              "absolute of the CPU run)", ""]  # fmt: skip
    for name, cmp in training.get("comparisons", {}).items():
        lines.append(
            f"**{name}** vs cpu: ok {_fmt(cmp['ok'])}" + (f" ({cmp['reason']})" if "reason" in cmp else "")
        )
        if "metrics" in cmp:
            lines += ["", "| metric | CPU | device | diff | bound | ok |", "|---|---:|---:|---:|---:|---|"]
            for m, r in cmp["metrics"].items():
                lines.append(f"| {m} | {_fmt(r['cpu'])} | {_fmt(r['device'])} | {_fmt(r['diff'], 3)} | "
                             f"{_fmt(r['bound'], 3)} | {_fmt(r['ok'])} |")  # fmt: skip
        lines.append("")
    runs = training.get("runs", [])
    if runs:
        lines += ["| run | overrides | rc | seconds |", "|---|---|---:|---:|"]
        lines += [
            f"| {r['name']} | {' '.join(r['overrides']) or '–'} | {r['rc']} | {r['seconds']:.0f} |"
            for r in runs
        ]
    exp = report["export"]
    lines += ["", "## Export of the device-trained checkpoint", ""]
    if "reason" in exp:
        lines.append(f"ok {_fmt(exp['ok'])}: {exp['reason']}")
    else:
        worst = max(exp["device_vs_cpu_max_abs_diff"].values(), default=0.0)
        lines.append(
            f"TorchScript vs eager on the CPU: max abs diff {_fmt(exp['cpu_parity_max_abs_diff'], 3)}; the scripted "
            f"file on the device vs eager CPU: {_fmt(worst, 3)} (tolerance {exp['tolerance']:g}), BEV cells "
            f"differing {_fmt(exp['bev_mismatch'], 3)} (tolerance {exp['bev_tolerance']:g}); ok {_fmt(exp['ok'])}."
        )
    bench = report["bench"]
    lines += ["", "## Benchmarks", ""]
    if bench is None:
        lines.append("not run (bench=false)")
    else:
        lines.append(f"`{bench['cmd']}`: rc {bench['rc']}, {bench['records']} records in "
                     f"{bench['seconds']:.0f} s{' (timed out)' if bench['timed_out'] else ''}; tables in "
                     f"`{bench['results']}`.")  # fmt: skip
    return "\n".join(lines) + "\n"


def run(args: GpuCheckConfig) -> dict[str, Any]:
    """Every phase in order; returns the report (also written to OUT/gpu_check.json and .md)."""
    threads = torch.get_num_threads()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        return _run(args)
    finally:
        torch.set_num_threads(threads)


def _run(args: GpuCheckConfig) -> dict[str, Any]:
    start = time.perf_counter()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"args": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()},
                              "environment": environment(args), "tolerances": {
                                  "fp32_rtol": FP32_RTOL, "mixed_rtol": MIXED_RTOL, "train_rtol": TRAIN_RTOL,
                                  "train_atol": TRAIN_ATOL, "export_atol": EXPORT_ATOL, "bev_mismatch": BEV_MISMATCH}}  # fmt: skip
    report["first_step"] = [row for m in args.models for k in args.seq for row in first_steps(args, m, k)]
    report["throughput"] = [
        throughput(args, m, k, precision, cl)
        for m in args.models
        for k in args.seq
        for precision, cl in (("32", False), ("bf16-mixed", True))
    ]
    if args.train:
        report["training"], best = training_phase(args)
        try:
            report["export"] = export_check(args, best)
        except Exception as err:  # reported, not raised: the remaining phases still run
            report["export"] = {"ok": False, "reason": f"{type(err).__name__}: {err}"}
    else:
        report["training"], report["export"] = (
            {"skipped": True},
            {"ok": True, "reason": "not run (train=false)"},
        )
    report["bench"] = run_bench(args, args.budget - (time.perf_counter() - start)) if args.bench else None
    gates = [r["ok"] for r in report["first_step"] + report["throughput"]]
    gates += [c["ok"] for c in report["training"].get("comparisons", {}).values()] + [report["export"]["ok"]]
    gates += [report["bench"]["ok"]] if report["bench"] is not None else []
    report["ok"] = all(gates)
    report["seconds"] = time.perf_counter() - start
    (args.out_dir / "gpu_check.json").write_text(json.dumps(report, indent=2, default=str))
    (args.out_dir / "gpu_check.md").write_text(to_markdown(report))
    return report


@hydra_main("gpu_check", schema=GpuCheckConfig)
def main(cfg: GpuCheckConfig) -> int:
    """``python -m seqdeepipc.gpu_check``: the check of the command line's settings; its exit status is
    :func:`check`'s."""
    return check(settled(cfg))


def check(args: GpuCheckConfig) -> int:
    """:func:`run`, the report printed; 0 when every gate passed."""
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    report = run(args)
    print(to_markdown(report))
    print(f"written: {args.out_dir / 'gpu_check.json'}, {args.out_dir / 'gpu_check.md'}")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    main()

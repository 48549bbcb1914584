"""The GPU training paths, tested on the CPU: what runs there goes through the same code.

- every tensor the nets, losses, metrics, weighting, control and LightningModule create names its device
  (a TorchFunctionMode records factory calls without ``device=`` made from those files);
- bf16 autocast (Lightning's ``bf16-mixed`` on the CPU is the same autocast path as on CUDA);
- ``16-mixed``'s loss scaling through MGN / GradNorm (the GradScaler works on the CPU too);
- ``channels_last`` (weights and image frames) and the switches ``trainer=gpu`` sets;
- a non-finite loss under mixed precision names the batch's routes and frames.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from lightning.pytorch import Callback
from lightning.pytorch.plugins.precision import MixedPrecision
from omegaconf import open_dict
from torch.overrides import TorchFunctionMode

import seqdeepipc
from helpers.model_params import model_params
from seqdeepipc.benchmarks.inputs import random_batch
from seqdeepipc.benchmarks.models import net_options
from seqdeepipc.config import CONF_DIR
from seqdeepipc.navigation.control import ControlPolicy
from seqdeepipc.nets import build_net
from seqdeepipc.nets.registry import list_models
from seqdeepipc.training.build import apply_backend_switches, build_module, build_trainer, config_flag
from seqdeepipc.training.lit import IMAGE_KEYS, frames_channels_last, grad_scale_of
from seqdeepipc.training.losses import LOSS_TASKS, task_losses
from seqdeepipc.training.metrics import METRICS, MetricSet
from seqdeepipc.training.weighting import PAPER_GROUPS, GradNorm, MGNAsCoded

MODELS = tuple(list_models())  # the registry: a new model is tested with no edit here
SIZE = (32, 64)
PACKAGE = Path(seqdeepipc.__file__).parent
# The files whose tensors must live on their inputs' device (the data loader's are CPU tensors by design).
WATCHED = (
    str(PACKAGE / "nets") + "/",
    *(
        str(PACKAGE / f)
        for f in (
            "training/losses.py",
            "training/metrics.py",
            "training/weighting.py",
            "navigation/control.py",
            "training/lit.py",
        )
    ),
)


def test_the_watched_files_exist():  # a moved module must not leave the device check watching nothing
    assert all(Path(p.rstrip("/")).exists() for p in WATCHED)


# trainer=gpu's settings on the CPU: bf16-mixed, channels_last, cudnn.benchmark, pinned memory
GPU_ON_CPU = ("trainer=gpu", "trainer.accelerator=cpu", "+trainer.fast_dev_run=true")
FACTORIES = {
    torch.tensor, torch.as_tensor, torch.scalar_tensor, torch.zeros, torch.ones, torch.empty, torch.full,
    torch.arange, torch.eye, torch.linspace, torch.logspace, torch.rand, torch.randn, torch.randint,
    torch.randperm,
}  # fmt: skip


class DevicelessFactories(TorchFunctionMode):
    """Records every tensor factory called without ``device=`` directly from a watched source file.

    On the CPU such a tensor works by accident; on CUDA it is a CPU tensor in a CUDA computation.
    """

    def __init__(self, watched: tuple[str, ...] = WATCHED) -> None:
        super().__init__()
        self.watched = watched
        self.calls: list[str] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES and kwargs.get("device") is None:
            caller = sys._getframe(1)  # the frame that called the factory (factories are builtins)
            if caller.f_code.co_filename.startswith(self.watched):
                self.calls.append(f"{Path(caller.f_code.co_filename).name}:{caller.f_lineno} {func.__name__}")
        return func(*args, **kwargs)


@pytest.fixture(autouse=True)
def restore_torch_flags():
    """Trainer(benchmark=..., deterministic=...) and the matmul switch are process-wide: put them back."""
    saved = (
        torch.backends.cudnn.benchmark,
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.get_float32_matmul_precision(),
        torch.get_num_threads(),
    )
    torch.set_num_threads(1)  # two shared cores: one thread is several times faster than two here
    yield
    torch.backends.cudnn.benchmark = saved[0]
    torch.use_deterministic_algorithms(saved[1], warn_only=saved[2])
    torch.set_float32_matmul_precision(saved[3])
    torch.set_num_threads(saved[4])


def make_net(model: str) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_net(model, **net_options(model, SIZE, None))


def make_batch(k: int = 2, seed: int = 0) -> dict:
    batch = random_batch(2, k, SIZE, targets=True, seed=seed)
    batch["meta"] = [{"route": "r0", "stem": "00001"}, {"route": "r1", "stem": "00007"}]
    return batch


# ------------------------------------------------------------------------------ device-less tensors
def _planted(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    return torch.zeros(3), torch.zeros(3, device=x.device), torch.zeros_like(x), torch.tensor([1.0])


def test_the_recorder_catches_a_factory_without_device():
    x = torch.ones(2)
    with DevicelessFactories((__file__,)) as rec:
        _planted(x)
    line = _planted.__code__.co_firstlineno + 1
    assert rec.calls == [f"test_gpu_paths.py:{line} zeros", f"test_gpu_paths.py:{line} tensor"]


@pytest.mark.parametrize("model", model_params())
def test_forward_loss_and_metrics_under_bf16_autocast_create_no_deviceless_tensor(model):
    net = make_net(model).train()
    batch = make_batch()
    tasks = [t for t in LOSS_TASKS if t in net.tasks]
    weighting = MGNAsCoded(tasks, groups=PAPER_GROUPS)
    metrics = MetricSet(net.tasks)
    policy = ControlPolicy(controller="blend" if "control" in net.tasks else "pid_only")
    with DevicelessFactories() as rec, torch.autocast("cpu", dtype=torch.bfloat16):
        outputs = net({k: v for k, v in batch.items() if k != "meta"})
        losses = task_losses(outputs, batch, tasks)
        total = weighting.total(losses)
        metrics.update(outputs, batch)
        frame = metrics.frame_values
        computed = metrics.compute()
        if "waypoints" in outputs:  # one frame at a time, as NavModule tests
            mlp = outputs["control"][:1] if "control" in outputs else None
            policy.step(outputs["waypoints"][:1], mlp, batch["speed"][:1, 0])
    assert rec.calls == []
    # autocast did run the convolutions (a net without a camera: its Linear heads) in bf16
    assert outputs["seg" if "seg" in outputs else "control"].dtype == torch.bfloat16
    assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in losses.values())
    assert torch.isfinite(total) and set(losses) == set(tasks)
    assert all(torch.isfinite(v).all() for v in frame.values() if v.numel())
    assert set(computed) == {m.name for m in metrics.specs}


# ----------------------------------------------------------------------------------- the Lightning path


def make_cfg(root: Path, out: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[f"data.root={root}", f"paths.root_dir={out.parent}", "profile=smoke", "logger=none",
                       "callbacks=none", *overrides],
            return_hydra_config=True,
        )  # fmt: skip
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    return cfg


def build(cfg, plugins=None):
    """Data module, NavModule and Trainer as ``seqdeepipc.train`` builds them (optionally a precision plugin)."""
    datamodule = instantiate(cfg.data)
    module = build_module(cfg, instantiate(cfg.model.net), Path(cfg.paths.output_dir))
    if plugins is None:
        trainer = build_trainer(cfg, None)
    else:
        apply_backend_switches(cfg)
        trainer = instantiate(cfg.trainer, callbacks=[], logger=False, plugins=plugins)
    return datamodule, module, trainer


def record_inputs(net: torch.nn.Module) -> list[dict]:
    """The batches the network's forward receives, from now on."""
    seen: list[dict] = []
    net.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    return seen


class SeenBatches(Callback):
    """Keeps what training_step receives (after the transfer hooks) and lets a test alter it first."""

    def __init__(self, alter=None) -> None:
        self.alter, self.batches = alter, []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self.alter is not None:
            self.alter(batch)
        self.batches.append(batch)


def is_channels_last(x: torch.Tensor) -> bool:
    return x.is_contiguous(memory_format=torch.channels_last)


@pytest.mark.parametrize(
    "model", [m if m == "seq_deepipc" else pytest.param(m, marks=pytest.mark.slow) for m in MODELS]
)
def test_trainer_gpu_config_trains_and_tests_under_bf16_mixed_on_the_cpu(synthetic_root, tmp_path, model):
    cfg = make_cfg(synthetic_root, tmp_path / "run", f"model={model}", "seq=2", *GPU_ON_CPU)
    datamodule, module, trainer = build(cfg)
    seen = record_inputs(module.net)
    with DevicelessFactories() as rec:  # the LightningModule's own steps included
        trainer.fit(module, datamodule=datamodule)
        trainer.test(module, datamodule=datamodule)
    assert rec.calls == []
    # the switches trainer=gpu sets were applied
    assert trainer.precision == "bf16-mixed" and torch.backends.cudnn.benchmark is True
    assert torch.get_float32_matmul_precision() == "high" and not torch.are_deterministic_algorithms_enabled()
    convs = [p for p in module.net.parameters() if p.dim() == 4]
    assert all(is_channels_last(p) for p in convs)  # still NHWC after the optimizer step
    assert not convs or any(not p.is_contiguous() for p in convs)  # (a 1 x 1 or depthwise kernel is both)
    batch = seen[0]  # the training step's (then the validation step's)
    frames = [batch[k][:, j] for k in ("rgb", "points") if k in batch for j in range(2)]
    assert all(is_channels_last(x) and not x.is_contiguous() for x in frames)
    # the first metric the net has (a net without a camera has no seg_iou)
    first = next(f"test/{m.name}" for m in METRICS if m.output in module.net.tasks)
    assert torch.isfinite(trainer.callback_metrics[first])
    # test figures from half-precision outputs (numpy has no bfloat16)
    assert list((tmp_path / "run" / "figures").glob("*.png"))


def test_a_nonfinite_loss_under_bf16_mixed_names_the_batch_routes_and_frames(synthetic_root, tmp_path):
    cfg = make_cfg(synthetic_root, tmp_path / "run", "model=aim_mt", "seq=1", *GPU_ON_CPU)
    datamodule, module, trainer = build(cfg)

    def poison(batch):
        batch["waypoints"][0, 0, 0] = float("nan")

    seen = SeenBatches(poison)
    trainer.callbacks.append(seen)
    with pytest.raises(ValueError, match=r"non-finite waypoints loss \(nan\); batch routes \[") as err:
        trainer.fit(module, datamodule=datamodule)
    meta = seen.batches[0]["meta"]
    assert all(f"{m['route']}/{m['stem']}" in str(err.value) for m in meta)
    assert all(f"'{m['route']}'" in str(err.value).split("; frames")[0] for m in meta)


class ScaledBf16(MixedPrecision):
    """Lightning's 16-mixed plugin (GradScaler, scaled backward, unscale, skip-on-inf, update) with bf16
    autocast: CPU fp16 convolutions take minutes; the scaling is what is under test here."""

    def __init__(self) -> None:
        super().__init__("16-mixed", "cpu")

    def autocast_context_manager(self):
        return torch.autocast("cpu", dtype=torch.bfloat16, cache_enabled=False)


# GradNorm's scaled step is also checked by hand below (test_scaled_last_batch_equals_the_unscaled_one)
@pytest.mark.slow  # two Lightning fits per weighting; the scaled step is also checked by hand below
@pytest.mark.parametrize("weighting", ["mgn", "gradnorm"])
def test_loss_scaling_leaves_the_mgn_and_gradnorm_epoch_unchanged(synthetic_root, tmp_path, weighting):
    """Two batches (the second is the epoch's last: MGN / GradNorm step) under bf16 autocast, with and without
    a GradScaler at 2^16: the same network and task weights, because lit.py passes the scale on."""
    overrides = [f"weighting={weighting}", "model=seq_deepipc", "seq=1", "trainer=cpu", "trainer.max_epochs=1",
                 "trainer.limit_train_batches=2", "trainer.limit_val_batches=0"]  # fmt: skip
    results = []
    for plugin in (MixedPrecision("bf16-mixed", "cpu"), ScaledBf16()):
        torch.manual_seed(0)
        cfg = make_cfg(synthetic_root, tmp_path / type(plugin).__name__, *overrides)
        datamodule, module, trainer = build(cfg, plugins=[plugin])
        trainer.fit(module, datamodule=datamodule)
        assert grad_scale_of(trainer) == (65536.0 if isinstance(plugin, ScaledBf16) else 1.0)
        assert trainer.callback_metrics["train/weight_step_skipped"] == 0.0
        results.append((module.net.state_dict(), module.weighting.weights(), dict(trainer.callback_metrics)))
    (net_a, w_a, logged_a), (net_b, w_b, logged_b) = results
    assert torch.allclose(w_a, w_b, rtol=1e-6, atol=0) and not torch.equal(w_a, module.weighting.w_init)
    for key in [k for k in logged_a if k.startswith("train/gnorm_")]:
        assert logged_b[key] == pytest.approx(float(logged_a[key]), rel=1e-4), key
    assert all(torch.allclose(net_a[k].float(), net_b[k].float(), rtol=1e-4, atol=1e-6) for k in net_a)


# --------------------------------------------------------------------------------- weighting, by hand
class Toy(torch.nn.Module):
    """Two tasks through one shared layer, each with its own head."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(1)
        self.shared = torch.nn.Linear(4, 4)
        self.head_a, self.head_b = torch.nn.Linear(4, 1), torch.nn.Linear(4, 1)

    def losses(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        h = torch.tanh(self.shared(x))
        return {"seg": self.head_a(h).square().mean(), "waypoints": (self.head_b(h) - 1.0).abs().mean()}


def last_batch(weighting, scale: float):
    """A last batch as lit.py runs it under a GradScaler of ``scale`` (1 = none), grads unscaled after."""
    model, x = Toy(), torch.linspace(-1.0, 1.0, 12).view(3, 4)
    losses = model.losses(x)
    weighting.on_first_batch({k: v * 1.5 for k, v in losses.items()})
    total = weighting.total(losses)
    (total * scale).backward(retain_graph=True)
    shared = {"seg": model.shared.weight, "waypoints": model.shared.weight}
    diagnostics = weighting.on_last_batch(losses, shared, total, lr=0.01, grad_scale=scale)
    grads = [p.grad / scale for p in model.parameters()]  # what GradScaler.unscale_ does
    return weighting.weights(), grads, diagnostics


@pytest.mark.parametrize(
    "make", [lambda: MGNAsCoded(["seg", "waypoints"]), lambda: GradNorm(["seg", "waypoints"])]
)
def test_scaled_last_batch_equals_the_unscaled_one(make):
    w1, g1, d1 = last_batch(make(), 1.0)
    w2, g2, d2 = last_batch(make(), 2.0**16)
    assert torch.allclose(w1, w2, rtol=1e-6) and not torch.equal(w1, torch.ones(2))
    assert all(torch.allclose(a, b, rtol=1e-5, atol=1e-9) for a, b in zip(g1, g2))
    for key in ("gnorm_seg", "gnorm_waypoints", "weight_grad_seg", "lgrad"):
        assert d2[key] == pytest.approx(d1[key], rel=1e-5), key
    assert d1["weight_step_skipped"] == d2["weight_step_skipped"] == 0.0


def test_an_overflowed_scaled_step_is_skipped_and_an_unscaled_one_refused():
    weighting = MGNAsCoded(["seg", "waypoints"])
    weights, _, diagnostics = last_batch(weighting, 1e38)  # the scaled gradient norms overflow float32
    assert diagnostics["weight_step_skipped"] == 1.0 and torch.equal(weights, torch.ones(2))
    model, x = Toy(), torch.ones(3, 4)
    losses = model.losses(x)
    losses["seg"] = losses["seg"] * float("inf")
    weighting.on_first_batch({k: torch.ones(()) for k in losses})
    total = weighting.total(losses)
    total.backward(retain_graph=True)
    with pytest.raises(ValueError, match="MGNAsCoded: non-finite task weights"):
        weighting.on_last_batch(losses, {"seg": model.shared.weight, "waypoints": model.shared.weight}, total)


# --------------------------------------------------------------------------------------- channels_last
@pytest.mark.parametrize(
    "model", [m if m == "seq_deepipc" else pytest.param(m, marks=pytest.mark.slow) for m in MODELS]
)
def test_channels_last_gives_the_same_fp32_losses(model):
    batch = make_batch(k=1, seed=3)
    x = {k: v for k, v in batch.items() if k != "meta"}
    net = make_net(model).eval()  # eval: batch norm by running stats, so only the layout differs
    tasks = [t for t in LOSS_TASKS if t in net.tasks]
    with torch.no_grad():
        nchw = {k: float(v) for k, v in task_losses(net(x), batch, tasks).items()}
        net = net.to(memory_format=torch.channels_last)
        x.update({k: frames_channels_last(x[k]) for k in IMAGE_KEYS})
        nhwc = {k: float(v) for k, v in task_losses(net(x), batch, tasks).items()}
    assert nchw.keys() == nhwc.keys() == set(tasks)
    assert all(nhwc[t] == pytest.approx(nchw[t], rel=1e-5) for t in tasks)
    convs = [p for p in net.parameters() if p.dim() == 4]  # none in a net without a camera
    assert all(is_channels_last(p) for p in convs)


def test_frames_channels_last_keeps_shape_and_values_and_makes_each_frame_nhwc():
    x = torch.arange(2 * 3 * 4 * 5 * 6, dtype=torch.float32).view(2, 3, 4, 5, 6)
    y = frames_channels_last(x)
    assert y.shape == x.shape and torch.equal(y, x)
    assert all(is_channels_last(y[:, k]) and not y[:, k].is_contiguous() for k in range(3))
    assert not is_channels_last(x[:, 0])


# ------------------------------------------------------------------------------------------- configs
def test_trainer_gpu_composes_its_switches_and_takes_overrides(tmp_path):
    cfg = make_cfg(tmp_path, tmp_path / "run", "trainer=gpu")
    assert cfg.trainer.accelerator == "gpu" and cfg.trainer.precision == "bf16-mixed"
    assert cfg.trainer.benchmark is True and cfg.trainer.deterministic is False
    assert (
        cfg.trainer._target_ == "lightning.pytorch.Trainer" and cfg.trainer.max_epochs == 1
    )  # default + smoke
    assert cfg.data.pin_memory is True and cfg.data.persistent_workers is True
    assert cfg.channels_last is True and cfg.float32_matmul_precision == "high"
    cfg = make_cfg(
        tmp_path, tmp_path / "run", "trainer=gpu", "trainer.precision=16-mixed", "channels_last=false"
    )
    assert cfg.trainer.precision == "16-mixed" and config_flag(cfg, "channels_last") is False
    default = make_cfg(tmp_path, tmp_path / "run")
    assert config_flag(default, "channels_last") is False and default.trainer.deterministic == "warn"


def test_backend_switches_refuse_bad_values_by_name(tmp_path):
    cfg = make_cfg(tmp_path, tmp_path / "run", "trainer=gpu", "channels_last=yes")
    with pytest.raises(ValueError, match=r"config channels_last='yes': expected true or false"):
        config_flag(cfg, "channels_last")
    cfg = make_cfg(tmp_path, tmp_path / "run", "trainer=gpu", "float32_matmul_precision=fast")
    with pytest.raises(ValueError, match=r"float32_matmul_precision='fast': expected one of \('highest'"):
        apply_backend_switches(cfg)


def test_the_default_trainer_is_deterministic_with_warnings_only(synthetic_root, tmp_path):
    cfg = make_cfg(synthetic_root, tmp_path / "run", "trainer=cpu")
    build_trainer(cfg, None)
    assert (
        torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
    )

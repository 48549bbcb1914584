"""One LightningModule for all four networks.

The tasks a network declares decide its losses and metrics: there are no per-model branches here.
Optimisation is manual because the authors' MGN steps the task weights on the last batch of every epoch
with a second backward pass; the fixed and GradNorm weightings use the same path.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Callable
from pathlib import Path

import lightning as L
import torch
from torch import Tensor, nn

from seqdeepipc.labels import CLASS_NAMES
from seqdeepipc.navigation.control import ControlPolicy
from seqdeepipc.nets.blocks import IMAGENET_MEAN, IMAGENET_STD
from seqdeepipc.nets.bundle import BUNDLE_KEY, BUNDLE_VERSION
from seqdeepipc.training.clips import check_perception_frames, clip_forward, clip_targets, is_clip_batch
from seqdeepipc.training.losses import LOSS_TASKS, task_losses
from seqdeepipc.training.metrics import METRIC_NAMES, MetricSet
from seqdeepipc.training.weighting import TaskWeighting


def tensors_of(batch: dict) -> dict[str, Tensor]:
    """The tensor part of a batch (what a scripted network accepts); ``meta`` stays behind."""
    return {k: v for k, v in batch.items() if isinstance(v, Tensor)}


# The per-frame image inputs (B x K x C x H x W) a network's convolutions read.
IMAGE_KEYS = ("rgb", "points", "depth")


def frames_channels_last(x: Tensor) -> Tensor:
    """A B x K x C x H x W tensor, same shape and values, stored frame-major (K, B, H, W, C) so that each
    frame ``x[:, k]`` the network slices out is a channels_last-contiguous B x C x H x W tensor."""
    return x.permute(1, 0, 3, 4, 2).contiguous().permute(1, 0, 4, 2, 3)


# AdamW's implementations (torch.optim.AdamW's switches): one update rule, different kernels
ADAMW_IMPLEMENTATIONS = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}


def grad_scale_of(trainer) -> float:
    """The loss scale of the trainer's GradScaler (``16-mixed``), 1.0 without one."""
    scaler = getattr(getattr(trainer, "precision_plugin", None), "scaler", None)
    if scaler is None or not scaler.is_enabled():
        return 1.0
    return float(scaler.get_scale())


class NavModule(L.LightningModule):
    """Trains, validates and tests any network of ``seqdeepipc.nets``.

    Args:
        net: a network from ``seqdeepipc.nets.build_net`` (declares ``tasks`` and ``mgn_params``).
        weighting: builds the task weighting from the list of loss tasks (a Hydra partial).
        protocol: the variant's training protocol and control switches (lr, weight_decay, lr_patience,
            lr_factor, min_lr, blend_policy, turn_sign, pid_reset_per_route).
        figures: how many qualitative test figures to draw.
        out_dir: where test artefacts (per-frame CSV, figures) go.
        channels_last: keep the network's 4-D weights and every batch's image frames in NHWC memory
            format (faster convolutions on tensor-core GPUs; the same numbers up to rounding).
        input_probe: rewrites the network's inputs before every forward (``training.probes``; the
            evaluation's ``probe=``), the labels untouched; None feeds the batch as it is.
        perception_frames: how a clip batch (``data.clip_windows`` > 1) scores segmentation and depth:
            ``"distinct"`` once per distinct frame, ``"per_window"`` once per window slot as the authors
            (``training.clips``). Batches of single windows are scored per slot either way.
        compile: run the network's ``forward``, ``encode_frame`` and ``decide`` through ``torch.compile``
            (compiled on first use; the network itself, its state dict and checkpoints stay as they are).
        adamw: AdamW's implementation, ``"default"`` (torch's choice for the device), ``"foreach"``
            (multi-tensor) or ``"fused"``: the same update, computed in fewer passes.
    """

    def __init__(
        self,
        net: nn.Module,
        weighting: Callable[..., TaskWeighting],
        protocol: dict,
        figures: int = 0,
        out_dir: str | None = None,
        channels_last: bool = False,
        input_probe: Callable[[dict[str, Tensor]], dict[str, Tensor]] | None = None,
        perception_frames: str = "distinct",
        compile: bool = False,
        adamw: str = "default",
    ) -> None:
        super().__init__()
        self.perception_frames = check_perception_frames(perception_frames)
        if adamw not in ADAMW_IMPLEMENTATIONS:
            raise ValueError(f"adamw must be one of {tuple(ADAMW_IMPLEMENTATIONS)}, got {adamw!r}")
        self.adamw_options = ADAMW_IMPLEMENTATIONS[adamw]
        self.input_probe = input_probe
        self.automatic_optimization = False
        self.channels_last = bool(channels_last)
        if self.channels_last:
            net = net.to(memory_format=torch.channels_last)
        self.net = net
        # what runs the network: the module itself (its hooks run) and its split, or their compiled
        # versions, kept in a tuple so that no compiled wrapper becomes a submodule of the state dict
        calls = (net, net.encode_frame, net.decide)
        self._calls = tuple(torch.compile(f) for f in calls) if compile else calls
        self.protocol = dict(protocol)
        self.loss_tasks = [t for t in LOSS_TASKS if t in net.tasks]
        self.weighting = weighting(tasks=self.loss_tasks)
        self._reset_epoch_losses()
        self.val_metrics = MetricSet(net.tasks)
        # the test scores the PID (+ MLP) control too, stepped frame by frame (needs waypoints)
        blended = ["control_blended"] if "waypoints" in net.tasks else []
        self.test_metrics = MetricSet([*net.tasks, *blended])
        self.figures = figures
        self.out_dir = Path(out_dir) if out_dir else None
        self.policy = ControlPolicy(
            variant=self.protocol["blend_policy"],
            control_dim=int(net.config.get("control_dim", 3)),
            turn_sign=float(self.protocol["turn_sign"]),
            controller="blend" if "control" in net.tasks else "pid_only",
        )
        self._val_sums: dict[str, float] = {}
        self._val_count = 0
        self._test_rows: list[dict] = []
        self._figure_samples: list[tuple[dict, dict, Tensor]] = []
        self._last_route: str | None = None

    # ----------------------------------------------------------------------------------------- training
    def forward(self, batch: dict) -> dict[str, Tensor]:
        inputs = tensors_of(batch)
        if self.input_probe is not None:
            inputs = self.input_probe(inputs)
        if self.channels_last:  # on the device already: the layout change runs there, not in the workers
            for key in IMAGE_KEYS:
                if key in inputs and inputs[key].dim() == 5:
                    inputs[key] = frames_channels_last(inputs[key])
        return self._calls[0](inputs)

    def _losses(self, batch: dict) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        if is_clip_batch(batch):
            return self._clip_losses(batch)
        outputs = self(batch)
        return outputs, task_losses(outputs, batch, self.loss_tasks)

    def _outputs(self, batch: dict) -> dict[str, Tensor]:
        """The batch's outputs; a batch that shares frames encodes each once (the same numbers in eval
        mode), unless a probe rewrites the window slots: then every slot is encoded as it is."""
        if is_clip_batch(batch) and self.input_probe is None:
            return self._clip_forward(batch)[0]
        return self(batch)

    def _clip_forward(self, batch: dict) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """(outputs per window, per-frame outputs of the distinct frames): ``training.clips``."""
        _, encode, decide = self._calls
        return clip_forward(self.net, tensors_of(batch), self.channels_last, encode=encode, decide=decide)

    def _clip_losses(self, batch: dict) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """A clip batch: each distinct frame encoded once (``training.clips``)."""
        if self.input_probe is not None:
            # a probe rewrites window slots, and one frame fills different slots of different windows
            raise ValueError("a probe= cannot run on clip batches: set data.clip_windows=1")
        outputs, encoded = self._clip_forward(batch)
        scored, targets = clip_targets(outputs, encoded, batch, self.perception_frames)
        return outputs, task_losses(scored, targets, self.loss_tasks)

    def on_train_epoch_start(self) -> None:
        self.weighting.on_epoch_start()
        self._reset_epoch_losses()

    def _reset_epoch_losses(self) -> None:
        self._epoch_loss_sums: dict[str, Tensor] = {}
        self._epoch_windows = 0

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        optimizer = self.optimizers()
        _, losses = self._losses(batch)
        last = batch_idx == self.trainer.num_training_batches - 1
        if batch_idx == 0:
            self.weighting.on_first_batch(losses)
        total = self.weighting.total(losses)
        optimizer.zero_grad()
        self.manual_backward(total, retain_graph=last and self.weighting.adaptive)
        if last and self.weighting.adaptive:
            # One shared parameter per weight: a group (paper: seg + depth = perception) uses its first task's.
            shared = {
                name: self.net.get_parameter(self.net.mgn_params[members[0]])
                for name, members in self.weighting.members.items()
            }
            # 16-mixed: manual_backward scaled the total; the weighting scales its own gradients alike
            diagnostics = self.weighting.on_last_batch(
                losses, shared, total, lr=self._lr(), grad_scale=grad_scale_of(self.trainer)
            )
            self.log_dict({f"train/{k}": float(v) for k, v in diagnostics.items()}, on_epoch=True)
        optimizer.step()
        bs = batch["rgb"].shape[0]
        self.log("train/total", total.detach(), on_step=True, on_epoch=True, prog_bar=True, batch_size=bs)
        # The per-task epoch means are summed here and logged once an epoch (self.log costs about 2 ms
        # a call on the CPU, a step's 4 to 6 tasks 1-2 % of a 64x128 step); the same windows-weighted mean.
        for task, loss in losses.items():
            self._epoch_loss_sums[task] = self._epoch_loss_sums.get(task, 0.0) + loss.detach() * bs
        self._epoch_windows += bs
        return total.detach()

    def on_train_epoch_end(self) -> None:
        for task, loss_sum in self._epoch_loss_sums.items():
            self.log(f"train/{task}", loss_sum / self._epoch_windows)
        # The weights in use this epoch are logged (authors' order), then renormalised for the next one.
        for name, w in zip(self.weighting.members, self.weighting.weights_at_epoch_start().tolist()):
            self.log(f"weight/{name}", w)
        self.weighting.on_epoch_end()
        self.log("lr", self._lr())

    def _lr(self) -> float:
        return float(self.optimizers().param_groups[0]["lr"])

    # --------------------------------------------------------------------------------------- validation
    def validation_step(self, batch: dict, batch_idx: int) -> None:
        outputs, losses = self._losses(batch)
        bs = batch["rgb"].shape[0]
        for task, loss in losses.items():
            self.log(f"val/{task}", loss, on_epoch=True, batch_size=bs)
        # The unweighted total drives the checkpoint, the LR schedule and early stopping (paper and code).
        self.log("val/total", sum(losses.values()), on_epoch=True, prog_bar=True, batch_size=bs)
        self.val_metrics.update(outputs, batch)

    def on_validation_epoch_end(self) -> None:
        self.log_dict({f"val/{k}": v for k, v in self.val_metrics.compute().items()})
        self.val_metrics.reset()
        if self.trainer.sanity_checking:
            return
        val_total = self.trainer.callback_metrics.get("val/total")
        scheduler = self.lr_schedulers()
        if scheduler is not None and val_total is not None:
            scheduler.step(float(val_total))

    # --------------------------------------------------------------------------------------------- test
    def on_test_epoch_start(self) -> None:
        self._test_rows, self._figure_samples, self._last_route = [], [], None
        self.policy.reset()

    def test_step(self, batch: dict, batch_idx: int) -> None:
        outputs = self._outputs(batch)
        blended = self._blended_control(outputs, batch)
        scored = outputs if blended is None else {**outputs, "control_blended": blended}
        self.test_metrics.update(scored, batch)
        # the per-frame values it accumulated, computed once and copied to the host once per batch
        frame = {k: v.detach().float().cpu().tolist() for k, v in self.test_metrics.frame_values.items()}
        for i, meta in enumerate(batch["meta"]):
            row = {"route": meta["route"], "stem": meta["stem"]}
            row.update({k: values[i] for k, values in frame.items()})
            self._test_rows.append(row)
        if len(self._figure_samples) < self.figures:
            keep = {k: (v[:1].detach().cpu() if isinstance(v, Tensor) else v[:1]) for k, v in batch.items()}
            # float32: under bf16 / fp16 autocast the outputs are half precision, which numpy cannot hold
            pred = {k: _float_cpu(v[:1]) for k, v in outputs.items()}
            self._figure_samples.append((keep, pred, None if blended is None else _float_cpu(blended[:1])))

    def _blended_control(self, outputs: dict[str, Tensor], batch: dict) -> Tensor | None:
        """PID (+ MLP) control, stepped frame by frame in test order; PID state reset per route if asked."""
        if "waypoints" not in outputs or "control" not in batch:
            return None
        # the controller steps frame by frame on the host: one copy per batch, not one per frame
        waypoints, speed = _float_cpu(outputs["waypoints"]), _float_cpu(batch["speed"])
        control = _float_cpu(outputs["control"]) if "control" in outputs else None
        rows = []
        for i, meta in enumerate(batch["meta"]):
            if self.protocol["pid_reset_per_route"] and meta["route"] != self._last_route:
                self.policy.reset()
            self._last_route = meta["route"]
            mlp = control[i : i + 1] if control is not None else None
            u, _ = self.policy.step(waypoints[i : i + 1], mlp, speed[i : i + 1, 0])
            rows.append(u)
        return torch.cat(rows, dim=0).to(outputs["waypoints"].device)

    def on_test_epoch_end(self) -> None:
        self.log_dict({f"test/{k}": v for k, v in self.test_metrics.compute().items()})
        self.test_metrics.reset()
        if self.out_dir is not None:
            self.write_frame_csv(self.out_dir / "test_frames.csv")
            if self._figure_samples:
                from seqdeepipc.data.figures import save_test_figures

                save_test_figures(self._figure_samples, self.out_dir / "figures", self.net)

    def write_frame_csv(self, path: Path) -> Path:
        """One row per test frame, then ``avg`` and ``stddev`` rows (population std, like the authors)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        columns = [c for c in METRIC_NAMES if self._test_rows and c in self._test_rows[0]]
        with open(path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["route", "stem", *columns])
            writer.writeheader()
            writer.writerows({k: r[k] for k in ["route", "stem", *columns]} for r in self._test_rows)
            for name, stat in (("avg", statistics.fmean), ("stddev", statistics.pstdev)):
                row = {"route": name, "stem": ""}
                row.update(
                    {c: stat([r[c] for r in self._test_rows if not math.isnan(r[c])]) for c in columns}
                )
                writer.writerow(row)
        return path

    # ------------------------------------------------------------------------------------- optimisation
    def configure_optimizers(self):
        p = self.protocol
        optimizer = torch.optim.AdamW(
            self.net.parameters(), lr=p["lr"], weight_decay=p["weight_decay"], **self.adamw_options
        )
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="min", factor=p["lr_factor"], patience=p["lr_patience"], min_lr=p["min_lr"]
        )
        # Stepped by hand on the unweighted validation total (manual optimisation), see on_validation_epoch_end.
        return {"optimizer": optimizer, "lr_scheduler": scheduler}

    # ------------------------------------------------------------------------------------ checkpointing
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # Self-describing: the network can be rebuilt from the checkpoint alone; RNG state makes resume exact.
        checkpoint[BUNDLE_KEY] = {  # read back by seqdeepipc.nets.bundle
            "version": BUNDLE_VERSION,
            "net_name": self.net.name,
            "net_config": dict(self.net.config),
            "protocol": self.protocol,
            "tasks": list(self.net.tasks),
            "normalisation": {
                "rgb_order": self.net.config.get("rgb_order", "rgb"),
                "rgb_scale": self.net.config.get("rgb_scale", "unit"),
                "mean": list(IMAGENET_MEAN),
                "std": list(IMAGENET_STD),
            },
            "classes": list(CLASS_NAMES),
            "metrics": {k: float(v) for k, v in self.trainer.callback_metrics.items() if v.numel() == 1},
            "rng": {"torch": torch.get_rng_state()},
            **getattr(self, "bundle_extra", {}),
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        info = checkpoint.get(BUNDLE_KEY)
        if info is None:
            raise ValueError(f"not a seqdeepipc checkpoint: the '{BUNDLE_KEY}' section is missing")
        if info["net_name"] != self.net.name:
            raise ValueError(
                f"checkpoint holds model {info['net_name']!r} but the config builds {self.net.name!r}; "
                f"pass model={info['net_name']}"
            )
        rng = info.get("rng", {}).get("torch")
        if rng is not None:
            torch.set_rng_state(rng)


def _float_cpu(x: Tensor) -> Tensor:
    x = x.detach().cpu()
    return x.float() if x.is_floating_point() else x

"""Offline test metrics: one spec per metric (``METRICS``), per-frame values, and their accumulation.

Every metric reads the net's ``outputs`` dict and the ``batch`` dict and looks at the LAST (current)
frame of a window only, as the authors' Seq-DeepIPC / AIM-MT / Huang ``test.py`` do. ``METRICS`` is the
one list: the LightningModule, the trivial baselines, compare's tables and the learning check read it.

Definitions (docs/authors_code.md#evaluation and the paper's "Evaluation Settings"):

- ``seg_iou``: the authors' IoU, ``|(p>0.5) & (t>0.5)| / |(p>0.5) | (t>0.5)|`` over the whole flattened
  20-channel one-hot tensor of a frame (one global binary IoU, class 0 included). Over a test set it is
  the mean of the per-frame values: the authors test with batch 1 and report the mean of their per-frame
  CSV rows.
- ``seg_miou``: the paper's text, ``IoU_c`` per class then the mean over classes. Prediction sets are taken
  per channel with ``p > 0.5`` (as the authors' IoU; ``mode="argmax"`` takes the argmax class instead).
  Intersections and unions are summed over the whole test set per class; a class absent from both
  prediction and truth (union 0) is left out of the mean. The paper's segmentation "consists of 19
  classes", so class 0 ("none") is excluded by default (``include_none``).
- ``depth_mae``: mean |pred - target| over the valid (non-NaN) pixels of a frame, in the batch's
  normalised depth units (range / 40, as the authors report); mean over frames.
- ``wp_mae``: the authors' ``F.l1_loss`` = mean over the N x 2 coordinates. ``wp_mae_paper``: the paper's
  ``(1/N) sum ||w_hat - w||_1``, exactly 2 x ``wp_mae``.
- ``ctrl_mae``: mean over the C control channels of |pred - target| (paper: (1/3)(|dx|+|dy|+|dθ|)), on the
  head output; ``ctrl_mae_x`` / ``_y`` / ``_theta`` each channel's term (per-frame CSV and logs only); ``ctrl_mae_blended`` the same on the PID (+ MLP) control the LightningModule adds to the
  outputs as ``control_blended``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric

THRESHOLD = 0.5
CLASS_IOU_MODES = ("threshold", "argmax")


# ------------------------------------------------------------------------------------ per-frame functions


def _last_frame(x: Tensor, name: str, dims: int) -> Tensor:
    if x.dim() != dims:
        raise ValueError(f"metrics: {name} must have {dims} dims (B x K x ...), got shape {tuple(x.shape)}")
    return x[:, -1]


def _one_hot(labels: Tensor, n_classes: int) -> Tensor:
    """B x H x W int64 -> B x C x H x W bool."""
    if labels.dtype != torch.int64:
        raise ValueError(f"metrics: batch['seg'] must hold int64 class ids, got {labels.dtype}")
    return F.one_hot(labels, n_classes).movedim(-1, 1).bool()


def global_iou(pred: Tensor, labels: Tensor) -> Tensor:
    """Authors' IoU per sample: pred B x C x H x W probabilities, labels B x H x W ids -> B."""
    p = pred > THRESHOLD
    t = _one_hot(labels, pred.shape[1])
    inter = (p & t).flatten(1).sum(1)
    union = (p | t).flatten(1).sum(1)
    iou = inter.double() / union.clamp_min(1).double()
    return torch.where(union > 0, iou, torch.ones_like(iou))


def class_iou_counts(pred: Tensor, labels: Tensor, mode: str = "threshold") -> tuple[Tensor, Tensor]:
    """Per-sample, per-class intersection and union counts (B x C int64) of pred B x C x H x W."""
    if mode not in CLASS_IOU_MODES:
        raise ValueError(f"ClassIoU mode must be one of {CLASS_IOU_MODES}, got {mode!r}")
    n_classes = pred.shape[1]
    p = pred > THRESHOLD if mode == "threshold" else _one_hot(pred.argmax(1), n_classes)
    t = _one_hot(labels, n_classes)
    return (p & t).flatten(2).sum(2), (p | t).flatten(2).sum(2)


def mean_class_iou(inter: Tensor, union: Tensor, first_class: int = 1) -> Tensor:
    """Mean over the classes ``first_class..C-1`` with a non-empty union (last dim = classes); NaN if none."""
    inter, union = inter[..., first_class:].double(), union[..., first_class:].double()
    present = union > 0
    iou = torch.where(present, inter / union.clamp_min(1), torch.zeros_like(inter))
    n = present.sum(-1)
    return torch.where(n > 0, iou.sum(-1) / n.clamp_min(1), torch.full_like(iou.sum(-1), float("nan")))


def masked_mae(pred: Tensor, target: Tensor) -> Tensor:
    """Per-sample mean |pred - target| over the non-NaN target elements; NaN where none is valid."""
    if pred.shape != target.shape:
        raise ValueError(f"metrics: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    valid = ~torch.isnan(target)
    err = torch.where(valid, (pred - target).abs(), torch.zeros_like(pred)).flatten(1).double().sum(1)
    n = valid.flatten(1).sum(1)
    return torch.where(n > 0, err / n.clamp_min(1), torch.full_like(err, float("nan")))


def waypoint_mae(pred: Tensor, target: Tensor, norm: str = "authors") -> Tensor:
    """Per-sample waypoint MAE of B x N x 2.

    ``"authors"``: mean over the N x 2 coordinates; ``"paper"``: (1/N) sum of per-waypoint L1 norms.
    """
    if pred.shape != target.shape or pred.dim() != 3:
        raise ValueError(
            f"metrics: waypoints must be B x N x 2, got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    err = (pred - target).abs().double()
    if norm == "authors":
        return err.flatten(1).mean(1)
    if norm == "paper":
        return err.sum(2).mean(1)
    raise ValueError(f"waypoint MAE norm must be 'authors' or 'paper', got {norm!r}")


def control_mae(pred: Tensor, target: Tensor) -> Tensor:
    """Per-sample mean over the C channels of |pred - target| (B x C -> B)."""
    if pred.shape != target.shape or pred.dim() != 2:
        raise ValueError(f"metrics: control must be B x C, got {tuple(pred.shape)} and {tuple(target.shape)}")
    return (pred - target).abs().double().mean(1)


def control_channel_mae(pred: Tensor, target: Tensor, channel: int) -> Tensor:
    """Per-sample |pred - target| of one control channel (B x C -> B)."""
    if pred.shape != target.shape or pred.dim() != 2 or not 0 <= channel < pred.shape[1]:
        raise ValueError(
            f"metrics: control channel {channel} of B x C, got {tuple(pred.shape)} and {tuple(target.shape)}"
        )
    return (pred[:, channel] - target[:, channel]).abs().double()


def _need(mapping: Mapping, key: str, where: str) -> Tensor:
    if key not in mapping:
        raise ValueError(f"metrics: {where}[{key!r}] is missing")
    return mapping[key]


# ------------------------------------------------------------------------------------------ the spec


def _seg_pair(outputs: Mapping, batch: Mapping) -> tuple[Tensor, Tensor]:
    return (
        _last_frame(outputs["seg"], "outputs['seg']", 5),
        _last_frame(batch["seg"], "batch['seg']", 4),
    )


def _class_iou_frames(outputs, batch, include_none=False, miou_mode="threshold") -> Tensor:
    inter, union = class_iou_counts(*_seg_pair(outputs, batch), miou_mode)
    return mean_class_iou(inter, union, 0 if include_none else 1)


def _depth_frames(outputs, batch, **_) -> Tensor:
    return masked_mae(
        _last_frame(outputs["depth"], "outputs['depth']", 5), _last_frame(batch["depth"], "batch['depth']", 5)
    )


@dataclass(frozen=True)
class MetricSpec:
    """One test metric, written once; lit, the trivial baselines, compare and the learning check read it.

    Attributes:
        name: the key after ``test/`` / ``val/`` and the per-frame CSV column.
        output: the outputs key it scores (``control_blended``: the PID + MLP control lit adds).
        target: the batch key it scores against.
        per_frame: (outputs, batch, include_none=, miou_mode=) -> length-B values of the last frame.
        higher_is_better: the direction.
        title: the comparison tables' column title; None = per-frame CSV and logs only.
        table3: one of the paper's Table 3 columns (else an extra column when it has a title).
        judged: the learning check requires it to beat the trivial baseline.
        pooled: the test value pools per-class counts over the test set (the paper's mIoU), so it is not
            the mean of the per-frame values and gets no per-frame statistics.
    """

    name: str
    output: str
    target: str
    per_frame: Callable[..., Tensor]
    higher_is_better: bool
    title: str | None = None
    table3: bool = False
    judged: bool = True
    pooled: bool = False

    @property
    def frame_mean(self) -> bool:
        """The test value is the mean of the per-frame values (compare's intervals and paired tests)."""
        return not self.pooled


METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("seg_iou", "seg", "seg", lambda o, b, **_: global_iou(*_seg_pair(o, b)), True, "Seg. IoU ↑",
               table3=True),
    MetricSpec("seg_miou", "seg", "seg", _class_iou_frames, True, "Seg. mIoU ↑", pooled=True),
    MetricSpec("depth_mae", "depth", "depth", _depth_frames, False, "Depth MAE ↓", table3=True),
    MetricSpec("wp_mae", "waypoints", "waypoints",
               lambda o, b, **_: waypoint_mae(o["waypoints"], b["waypoints"], "authors"), False, "WP MAE ↓",
               table3=True),
    MetricSpec("wp_mae_paper", "waypoints", "waypoints",
               lambda o, b, **_: waypoint_mae(o["waypoints"], b["waypoints"], "paper"), False, judged=False),
    MetricSpec("ctrl_mae", "control", "control", lambda o, b, **_: control_mae(o["control"], b["control"]),
               False, "Ctrl MAE ↓", table3=True),
    # the three channels of ctrl_mae on their own (the paper's dx, dy, dθ = the joystick's lx, ly, rx)
    *(MetricSpec(f"ctrl_mae_{name}", "control", "control",
                 lambda o, b, c=c, **_: control_channel_mae(o["control"], b["control"], c), False, judged=False)
      for c, name in enumerate(("x", "y", "theta"))),
    # the PID (+ MLP) control is not a learnt output: shown beside the PID on the true waypoints, not judged
    MetricSpec("ctrl_mae_blended", "control_blended", "control",
               lambda o, b, **_: control_mae(o["control_blended"], b["control"]), False, "Ctrl MAE blended ↓",
               judged=False),
)  # fmt: skip
METRIC_NAMES = tuple(m.name for m in METRICS)


def get_metric(name: str) -> MetricSpec:
    for spec in METRICS:
        if spec.name == name:
            return spec
    raise ValueError(f"unknown metric {name!r}; expected one of {list(METRIC_NAMES)}")


def metrics_for(outputs: Iterable[str]) -> list[MetricSpec]:
    """The metrics whose output is among ``outputs`` (a net's tasks, or an outputs dict's keys)."""
    present = set(outputs)
    return [m for m in METRICS if m.output in present]


# ------------------------------------------------------------------------------------------ entry points


def per_frame_metrics(
    outputs: Mapping[str, Tensor],
    batch: Mapping,
    include_none: bool = False,
    miou_mode: str = "threshold",
    specs: Iterable[MetricSpec] | None = None,
) -> dict[str, Tensor]:
    """Per-sample values (each a length-B float64 tensor) of every metric (of ``specs``, default all)
    whose output and target exist.

    ``depth_mae`` is NaN for a frame without a valid depth pixel; ``seg_miou`` is this frame's classes only.
    """
    chosen = metrics_for(outputs) if specs is None else [m for m in specs if m.output in outputs]
    with torch.no_grad():
        return {
            m.name: m.per_frame(outputs, batch, include_none=include_none, miou_mode=miou_mode).double()
            for m in chosen
            if m.target in batch
        }


class MetricSet(Metric):
    """The metrics a net's outputs allow (``METRICS``), accumulated over an epoch.

    ``update(outputs, batch)`` computes the per-frame values once and keeps them in ``frame_values``
    (the per-frame CSV rows use the same numbers); a frame-mean metric is the mean of its non-NaN values, the pooled mIoU
    sums per-class intersections and unions. ``outputs`` may carry ``control_blended``.

    Args:
        outputs: the output keys to score (a net's ``tasks``, plus ``control_blended`` when blended).
        n_classes: class channels of ``seg`` (20).
        include_none: count class 0 ("none") among the mIoU classes (default False: the paper's 19).
        mode: ``"threshold"`` (each channel ``p > 0.5``, default) or ``"argmax"`` for the mIoU.
    """

    full_state_update = False
    is_differentiable = False

    def __init__(
        self, outputs: Iterable[str], n_classes: int = 20, include_none: bool = False, mode: str = "threshold",
        **kwargs,
    ) -> None:  # fmt: skip
        super().__init__(**kwargs)
        if mode not in CLASS_IOU_MODES:
            raise ValueError(f"MetricSet mode must be one of {CLASS_IOU_MODES}, got {mode!r}")
        self.specs = metrics_for(outputs)
        self.means = [m for m in self.specs if m.frame_mean]
        self.n_classes, self.include_none, self.mode = int(n_classes), bool(include_none), mode
        n = len(self.means)
        self.add_state("value_sum", default=torch.zeros(n, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", default=torch.zeros(n, dtype=torch.int64), dist_reduce_fx="sum")
        zeros = torch.zeros(self.n_classes, dtype=torch.int64)
        self.add_state("intersection", default=zeros.clone(), dist_reduce_fx="sum")
        self.add_state("union", default=zeros.clone(), dist_reduce_fx="sum")
        self.frame_values: dict[str, Tensor] = {}

    def update(self, outputs: Mapping[str, Tensor], batch: Mapping) -> None:
        for m in self.specs:
            _need(outputs, m.output, "outputs")
            _need(batch, m.target, "batch")
        frame = per_frame_metrics(outputs, batch, self.include_none, self.mode, self.means)
        for i, m in enumerate(self.means):
            values = frame[m.name].detach().to(self.value_sum.device)
            ok = ~torch.isnan(values)
            self.value_sum[i] += torch.where(ok, values, torch.zeros_like(values)).sum()  # no mask: no sync
            self.frames[i] += ok.sum()
        if any(m.pooled for m in self.specs):
            pred, labels = _seg_pair(outputs, batch)
            if pred.shape[1] != self.n_classes:
                raise ValueError(
                    f"MetricSet: outputs['seg'] has {pred.shape[1]} classes, expected {self.n_classes}"
                )
            # the per-class counts once: summed for the test set, and each frame's own mIoU for its CSV row
            inter, union = class_iou_counts(pred.detach(), labels, self.mode)
            self.intersection += inter.sum(0)
            self.union += union.sum(0)
            first = 0 if self.include_none else 1
            frame.update({m.name: mean_class_iou(inter, union, first) for m in self.specs if m.pooled})
        self.frame_values = frame  # (torchmetrics drops update's return value)

    def per_class_iou(self) -> Tensor:
        """IoU_c for every class (C, float64); NaN for excluded classes and classes with an empty union."""
        iou = self.intersection.double() / self.union.clamp_min(1).double()
        iou[self.union == 0] = float("nan")
        iou[: 0 if self.include_none else 1] = float("nan")
        return iou

    def compute(self) -> dict[str, Tensor]:
        # accumulated in float64, reported in float32 (what loggers expect); NaN for a metric without frames
        out = {}
        for m in self.specs:
            if m.pooled:
                value = mean_class_iou(self.intersection, self.union, 0 if self.include_none else 1)
            else:
                i = self.means.index(m)
                n = self.frames[i]
                value = self.value_sum[i] / n if int(n) > 0 else torch.tensor(float("nan"), device=n.device)
            out[m.name] = value.float()
        return out

"""Offline test metrics, per frame and accumulated over a test epoch (torchmetrics).

Every metric reads the net's ``outputs`` dict and the ``batch`` dict and looks at the LAST (current)
frame of a window only, as the authors' Seq-DeepIPC / AIM-MT / Huang ``test.py`` do.

Definitions (docs/authors_code.md#evaluation and the paper's "Evaluation Settings"):

- ``seg_iou`` (:class:`GlobalIoU`): the authors' IoU, ``|(p>0.5) & (t>0.5)| / |(p>0.5) | (t>0.5)|`` over
  the whole flattened 20-channel one-hot tensor of a frame (one global binary IoU, class 0 included).
  Over a test set it is the mean of the per-frame values: the authors test with batch 1 and report the
  mean of their per-frame CSV rows.
- ``seg_miou`` (:class:`ClassIoU`): the paper's text, ``IoU_c`` per class then the mean over classes.
  Prediction sets are taken per channel with ``p > 0.5`` (as the authors' IoU; ``mode="argmax"`` takes
  the argmax class instead). Intersections and unions are summed over the whole test set per class; a
  class absent from both prediction and truth (union 0) is left out of the mean. The paper's segmentation
  "consists of 19 classes", so class 0 ("none") is excluded by default (``include_none``).
- ``depth_mae`` (:class:`MaskedMAE`): mean |pred - target| over the valid (non-NaN) pixels of a frame,
  in the batch's normalised depth units (range / 40, as the authors report); mean over frames.
- ``wp_mae``: the authors' ``F.l1_loss`` = mean over the N x 2 coordinates. ``wp_mae_paper``: the paper's
  ``(1/N) sum ||w_hat - w||_1``, exactly 2 x ``wp_mae``.
- ``ctrl_mae``: mean over the C control channels of |pred - target| (paper: (1/3)(|dx|+|dy|+|dθ|)), on the
  head output; the LightningModule adds ``ctrl_mae_blended`` with ``ControlMAE(pred_key=...)`` or its own
  per-frame values.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric, MetricCollection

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


def _need(mapping: Mapping, key: str, where: str) -> Tensor:
    if key not in mapping:
        raise ValueError(f"metrics: {where}[{key!r}] is missing")
    return mapping[key]


# ---------------------------------------------------------------------------------- torchmetrics classes


class PerFrameMean(Metric):
    """Mean over all frames of a per-frame value; frames whose value is NaN are not counted."""

    full_state_update = False
    is_differentiable = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("value_sum", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", default=torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")

    def per_frame(self, outputs: Mapping[str, Tensor], batch: Mapping) -> Tensor:
        raise NotImplementedError

    def update(self, outputs: Mapping[str, Tensor], batch: Mapping) -> None:
        values = self.per_frame(outputs, batch).detach()
        ok = ~torch.isnan(values)
        self.value_sum += values[ok].double().sum()
        self.frames += ok.sum()

    def compute(self) -> Tensor:
        # accumulated in float64, reported in float32 (what loggers expect)
        if int(self.frames) == 0:
            return torch.tensor(float("nan"), device=self.frames.device)
        return (self.value_sum / self.frames).float()


class GlobalIoU(PerFrameMean):
    """Authors' global binary IoU of the last frame's one-hot tensor, averaged over frames."""

    higher_is_better = True

    def per_frame(self, outputs, batch):
        pred = _last_frame(_need(outputs, "seg", "outputs"), "outputs['seg']", 5)
        labels = _last_frame(_need(batch, "seg", "batch"), "batch['seg']", 4)
        return global_iou(pred, labels)


class MaskedMAE(PerFrameMean):
    """Depth MAE of the last frame over the non-NaN target pixels (times ``scale``), averaged over frames."""

    higher_is_better = False

    def __init__(self, key: str = "depth", scale: float = 1.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.key, self.scale = key, float(scale)

    def per_frame(self, outputs, batch):
        pred = _last_frame(_need(outputs, self.key, "outputs"), f"outputs[{self.key!r}]", 5)
        target = _last_frame(_need(batch, self.key, "batch"), f"batch[{self.key!r}]", 5)
        return masked_mae(pred, target) * self.scale


class WaypointMAE(PerFrameMean):
    """Waypoint MAE, ``norm="authors"`` (``wp_mae``) or ``"paper"`` (``wp_mae_paper`` = 2 x authors)."""

    higher_is_better = False

    def __init__(self, norm: str = "authors", **kwargs) -> None:
        super().__init__(**kwargs)
        if norm not in ("authors", "paper"):
            raise ValueError(f"WaypointMAE norm must be 'authors' or 'paper', got {norm!r}")
        self.norm = norm

    def per_frame(self, outputs, batch):
        pred, target = _need(outputs, "waypoints", "outputs"), _need(batch, "waypoints", "batch")
        return waypoint_mae(pred, target, self.norm)


class ControlMAE(PerFrameMean):
    """Control MAE (mean over channels) of ``outputs[pred_key]`` against ``batch["control"]``.

    ``pred_key="control"`` scores the head output; pass e.g. ``pred_key="control_blended"`` and an outputs
    dict holding the caller's blended PID/MLP control to score that instead.
    """

    higher_is_better = False

    def __init__(self, pred_key: str = "control", **kwargs) -> None:
        super().__init__(**kwargs)
        self.pred_key = pred_key

    def per_frame(self, outputs, batch):
        return control_mae(_need(outputs, self.pred_key, "outputs"), _need(batch, "control", "batch"))


class ClassIoU(Metric):
    """The paper's mean IoU: per-class IoU from intersections and unions summed over the test set.

    Args:
        n_classes: number of class channels (20).
        include_none: count class 0 ("none") among the classes (default False: the paper's 19 classes).
        mode: ``"threshold"`` (each channel ``p > 0.5``, default) or ``"argmax"``.
    """

    full_state_update = False
    is_differentiable = False
    higher_is_better = True

    def __init__(self, n_classes: int = 20, include_none: bool = False, mode: str = "threshold", **kwargs):
        super().__init__(**kwargs)
        if mode not in CLASS_IOU_MODES:
            raise ValueError(f"ClassIoU mode must be one of {CLASS_IOU_MODES}, got {mode!r}")
        self.n_classes, self.mode = int(n_classes), mode
        self.first_class = 0 if include_none else 1
        zeros = torch.zeros(self.n_classes, dtype=torch.int64)
        self.add_state("intersection", default=zeros.clone(), dist_reduce_fx="sum")
        self.add_state("union", default=zeros.clone(), dist_reduce_fx="sum")

    def update(self, outputs: Mapping[str, Tensor], batch: Mapping) -> None:
        pred = _last_frame(_need(outputs, "seg", "outputs"), "outputs['seg']", 5).detach()
        labels = _last_frame(_need(batch, "seg", "batch"), "batch['seg']", 4)
        if pred.shape[1] != self.n_classes:
            raise ValueError(
                f"ClassIoU: outputs['seg'] has {pred.shape[1]} classes, expected {self.n_classes}"
            )
        inter, union = class_iou_counts(pred, labels, self.mode)
        self.intersection += inter.sum(0)
        self.union += union.sum(0)

    def per_class(self) -> Tensor:
        """IoU_c for every class (C, float64); NaN for excluded classes and classes with an empty union."""
        iou = self.intersection.double() / self.union.clamp_min(1).double()
        iou[self.union == 0] = float("nan")
        iou[: self.first_class] = float("nan")
        return iou

    def compute(self) -> Tensor:
        return mean_class_iou(self.intersection, self.union, self.first_class).float()


# ------------------------------------------------------------------------------------------ entry points


def per_frame_metrics(
    outputs: Mapping[str, Tensor], batch: Mapping, include_none: bool = False, miou_mode: str = "threshold"
) -> dict[str, Tensor]:
    """Per-sample metric values (each a length-B float64 tensor) for the outputs that have targets.

    Keys: ``seg_iou``, ``seg_miou`` (this frame's classes only), ``depth_mae``, ``wp_mae``,
    ``wp_mae_paper``, ``ctrl_mae``. ``depth_mae`` is NaN for a frame without a valid depth pixel.
    """
    out: dict[str, Tensor] = {}
    with torch.no_grad():
        if "seg" in outputs and "seg" in batch:
            pred = _last_frame(outputs["seg"], "outputs['seg']", 5)
            labels = _last_frame(batch["seg"], "batch['seg']", 4)
            out["seg_iou"] = global_iou(pred, labels)
            inter, union = class_iou_counts(pred, labels, miou_mode)
            out["seg_miou"] = mean_class_iou(inter, union, 0 if include_none else 1)
        if "depth" in outputs and "depth" in batch:
            out["depth_mae"] = masked_mae(
                _last_frame(outputs["depth"], "outputs['depth']", 5),
                _last_frame(batch["depth"], "batch['depth']", 5),
            )
        if "waypoints" in outputs and "waypoints" in batch:
            out["wp_mae"] = waypoint_mae(outputs["waypoints"], batch["waypoints"], "authors")
            out["wp_mae_paper"] = waypoint_mae(outputs["waypoints"], batch["waypoints"], "paper")
        if "control" in outputs and "control" in batch:
            out["ctrl_mae"] = control_mae(outputs["control"], batch["control"])
    return out


def metric_collection(
    tasks: Iterable[str], n_classes: int = 20, include_none: bool = False, miou_mode: str = "threshold"
) -> MetricCollection:
    """The metrics a net's tasks allow: ``seg_iou``/``seg_miou`` (seg), ``depth_mae`` (depth),
    ``wp_mae``/``wp_mae_paper`` (waypoints), ``ctrl_mae`` (control). Update with ``(outputs, batch)``."""
    tasks = set(tasks)
    metrics: dict[str, Metric] = {}
    if "seg" in tasks:
        metrics["seg_iou"] = GlobalIoU()
        metrics["seg_miou"] = ClassIoU(n_classes, include_none=include_none, mode=miou_mode)
    if "depth" in tasks:
        metrics["depth_mae"] = MaskedMAE()
    if "waypoints" in tasks:
        metrics["wp_mae"] = WaypointMAE("authors")
        metrics["wp_mae_paper"] = WaypointMAE("paper")
    if "control" in tasks:
        metrics["ctrl_mae"] = ControlMAE()
    # no compute groups: two metrics of one class could otherwise be merged after an equal first update
    return MetricCollection(metrics, compute_groups=False)

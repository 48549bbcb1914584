"""Task losses shared by every network (pure functions, no state).

One code path serves all nets: :func:`task_losses` computes a loss for each task a net declares and
that has one (``"bev"`` is not supervised). The formulas are those of the paper and of the authors'
Seq-DeepIPC ``train.py`` (the two agree):

- segmentation: BCE + Dice on the flattened tensor (paper eq. ``seg_loss``, authors' ``BCEDice``),
  averaged over the K frames;
- depth, waypoints, control: ``L1 mean + MSE mean`` (the paper's ``||.||_1 + ||.||_2^2`` as means,
  the authors' ``l1l2loss``); depth is averaged over the K frames.

Invalid depth (NaN in the target) is masked: under ``variant=authors`` the loader has already mapped
NaN to 0, so nothing is masked and the authors' behaviour follows from the data alone.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

LOSS_TASKS = ("seg", "depth", "waypoints", "control")
UNSUPERVISED_TASKS = ("bev",)
DICE_EPS = 1e-7


def bce_dice(pred: Tensor, target: Tensor) -> Tensor:
    """BCE (mean) + Dice over all elements at once: ``BCE + 1 - (2 sum(p t) + eps) / (sum p + sum t + eps)``.

    Args:
        pred: probabilities in [0, 1], any shape.
        target: same shape, one-hot (or soft) targets in [0, 1].
    """
    if pred.shape != target.shape:
        raise ValueError(f"bce_dice: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    # BCE is unsafe in half precision (autocast refuses it): compute in float32
    p = pred.float().reshape(-1)
    t = target.float().reshape(-1)
    bce = F.binary_cross_entropy(p, t)
    dice = 1.0 - (2.0 * (p * t).sum() + DICE_EPS) / (p.sum() + t.sum() + DICE_EPS)
    return bce + dice


def one_hot_frames(seg: Tensor, n_classes: int) -> Tensor:
    """``... x H x W`` int64 class ids -> ``... x C x H x W`` float one-hot.

    The range is checked on the CPU only: on an accelerator the check would wait for the device every
    step, and the loader has already refused label files with unknown ids (``data.route.read_seg``).
    """
    if seg.dtype != torch.int64:
        raise ValueError(f"seg labels must be int64 class ids, got dtype {seg.dtype}")
    if seg.device.type == "cpu":
        lo, hi = int(seg.min()), int(seg.max())
        if lo < 0 or hi >= n_classes:
            raise ValueError(f"seg labels must be in [0, {n_classes - 1}], got values in [{lo}, {hi}]")
    classes = torch.arange(n_classes, device=seg.device).view(n_classes, 1, 1)
    return (seg.unsqueeze(-3) == classes).float()


def seg_loss(pred: Tensor, seg: Tensor) -> Tensor:
    """Mean over the K frames of :func:`bce_dice` (each frame flattened over the batch, as the authors).

    Args:
        pred: B x K x C x H x W probabilities.
        seg: B x K x H x W int64 class ids in [0, C).
    """
    if (
        pred.dim() != 5
        or seg.dim() != 4
        or pred.shape[:2] != seg.shape[:2]
        or pred.shape[3:] != seg.shape[2:]
    ):
        raise ValueError(
            f"seg_loss: expected pred B x K x C x H x W and seg B x K x H x W, "
            f"got {tuple(pred.shape)} and {tuple(seg.shape)}"
        )
    target = one_hot_frames(seg, pred.shape[2])
    frames = [bce_dice(pred[:, k], target[:, k]) for k in range(pred.shape[1])]
    return torch.stack(frames).mean()


def l1_l2(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """``mean |pred - target| + mean (pred - target)^2``, over the elements where ``mask`` is True.

    Args:
        pred, target: same shape.
        mask: optional boolean tensor of that shape (True = valid). NaN in ``target`` is masked only
            when ``mask`` says so (see :func:`valid_mask`); an unmasked NaN yields a NaN loss.

    Returns 0 (still attached to ``pred``) when no element is valid.
    """
    if pred.shape != target.shape:
        raise ValueError(f"l1_l2: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    diff = pred - target
    if mask is None:
        return diff.abs().mean() + diff.square().mean()
    if mask.shape != pred.shape or mask.dtype != torch.bool:
        raise ValueError(
            f"l1_l2: mask must be bool of shape {tuple(pred.shape)}, got {mask.dtype} {tuple(mask.shape)}"
        )
    # where() before abs/square keeps NaN targets out of the values and out of the gradients
    diff = torch.where(mask, diff, torch.zeros_like(diff))
    count = mask.sum().clamp_min(1).to(diff.dtype)
    return (diff.abs().sum() + diff.square().sum()) / count


def valid_mask(target: Tensor) -> Tensor:
    """True where the target is a number (NaN marks invalid depth)."""
    return ~torch.isnan(target)


def depth_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Masked :func:`l1_l2` per frame, averaged over the frames that have a valid pixel.

    Args:
        pred, target: B x K x 1 x H x W; NaN in the target = invalid pixel.
    """
    if pred.shape != target.shape or pred.dim() != 5:
        raise ValueError(
            f"depth_loss: expected pred and target B x K x 1 x H x W, got {tuple(pred.shape)} and "
            f"{tuple(target.shape)}"
        )
    mask = valid_mask(target)
    frames = [l1_l2(pred[:, k], target[:, k], mask[:, k]) for k in range(pred.shape[1])]
    has_valid = mask.flatten(2).any(dim=2).any(dim=0)  # K
    if not bool(has_valid.any()):
        return torch.stack(frames).sum()  # 0, attached to pred
    return torch.stack(frames)[has_valid].mean()


def regression_loss(pred: Tensor, target: Tensor) -> Tensor:
    """L1 + L2 of the paper and the Seq-DeepIPC code: the waypoint (eq. ``wp_loss``, B x N x 2) and
    control (eq. ``ctrl_loss``, B x C) losses."""
    if pred.shape != target.shape:
        raise ValueError(f"regression loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    return l1_l2(pred, target)


def describe_batch(meta: Sequence[Mapping] | None) -> str:
    """``routes [...]; frames [route/stem, ...]`` for error messages (empty when no meta is given)."""
    if not meta:
        return ""
    routes = sorted({str(m.get("route", "?")) for m in meta})
    frames = [f"{m.get('route', '?')}/{m.get('stem', '?')}" for m in meta]
    return f"; batch routes {routes}; frames {frames}"


def task_losses(outputs: Mapping[str, Tensor], batch: Mapping, tasks: Iterable[str]) -> dict[str, Tensor]:
    """Loss per supervised task among ``tasks`` (``"bev"`` has none), in the order given.

    Args:
        outputs: the net's output dict (``seg``, ``depth``, ``waypoints``, ``control``, ...).
        batch: the batch dict (same keys as targets, plus optional ``meta``).
        tasks: the tasks the net declares.

    Raises:
        ValueError: unknown task, missing output/target, bad shapes, or a non-finite loss (the message
            names the task and, given ``batch["meta"]``, the routes and frames of the batch).
    """
    losses: dict[str, Tensor] = {}
    for task in tasks:
        if task in UNSUPERVISED_TASKS:
            continue
        if task not in LOSS_TASKS:
            raise ValueError(
                f"task_losses: unknown task {task!r}; expected one of {LOSS_TASKS + UNSUPERVISED_TASKS}"
            )
        if task not in outputs:
            raise ValueError(f"task_losses: the net declares task {task!r} but its outputs lack key {task!r}")
        if task not in batch:
            raise ValueError(f"task_losses: task {task!r} needs the target batch[{task!r}], which is missing")
        pred, target = outputs[task], batch[task]
        try:
            if task == "seg":
                losses[task] = seg_loss(pred, target)
            elif task == "depth":
                losses[task] = depth_loss(pred, target)
            else:  # waypoints, control
                losses[task] = regression_loss(pred, target)
        except ValueError as err:
            raise ValueError(f"task_losses: task {task!r}: {err}") from err
    check_finite(losses, batch.get("meta") if isinstance(batch, Mapping) else None)
    return losses


def check_finite(losses: Mapping[str, Tensor], meta: Sequence[Mapping] | None = None) -> None:
    """Raise ValueError naming the first non-finite loss and the batch's frames (one device sync)."""
    if not losses:
        return
    values = torch.stack([v.detach().float().reshape(()) for v in losses.values()])
    if bool(torch.isfinite(values).all()):
        return
    for task, value in zip(losses, values.tolist()):
        if not math.isfinite(value):
            raise ValueError(f"non-finite {task} loss ({value}){describe_batch(meta)}")

"""Task weighting for the multi-task loss: fixed weights, MGN exactly as the authors coded it, GradNorm.

All three share one interface, driven by a LightningModule with manual optimisation::

    on_epoch_start()
    batch 0:        on_first_batch(losses)              # adaptive: reference losses L_i(0)
    every batch:    total = total(losses); total.backward(retain_graph=<last batch and adaptive>)
    last batch:     on_last_batch(losses, shared_params, total, lr=<model lr>, grad_scale=<loss scale>)
                    model_optimizer.step()                             # adaptive: weight step above
    on_epoch_end()                                      # adaptive: w <- w * sum(w_init) / sum(w)

``losses`` maps task -> unweighted loss; ``shared_params`` maps task (or group) -> the shared parameter
tensor whose gradient norm balances that task (the net's ``mgn_params``, resolved by name).

``groups`` (all strategies) weights groups of tasks instead of single tasks: the paper weights
``L_percep = L_seg + L_depth`` with one ``alpha_percep``; the authors' code weights every task.

Mixed precision: under fp16 autocast with loss scaling (Lightning's ``16-mixed`` GradScaler) the model's
``total`` backward is scaled by ``grad_scale``. The gradient norms are then taken of ``grad_scale * L_i``
and divided back (so fp16 activation gradients do not underflow), MGN's second-order backward is scaled
the same way (the scaler unscales every model gradient before the step), and a step whose norms
overflowed is skipped, as the scaler skips the model step. ``grad_scale=1`` is the plain path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn

PAPER_GROUPS = {"percep": ["seg", "depth"], "waypoints": ["waypoints"], "control": ["control"]}
# initial weights: a list aligned with the weight names, a dict name -> value, or None (ones)
Weights = Sequence[float] | Mapping[str, float] | None
# weight name -> member tasks (PAPER_GROUPS), or None: one weight per task
Groups = Mapping[str, Sequence[str]] | None


def resolve_groups(tasks: Sequence[str], groups: Groups) -> dict[str, list[str]]:
    """Weight name -> member tasks. Members absent from ``tasks`` are dropped, then empty groups."""
    tasks = list(tasks)
    if not tasks:
        raise ValueError("task weighting: the list of loss tasks is empty")
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"task weighting: duplicate tasks in {tasks}")
    if groups is None:
        return {t: [t] for t in tasks}
    resolved = {g: [t for t in members if t in tasks] for g, members in groups.items()}
    resolved = {g: m for g, m in resolved.items() if m}
    placed = [t for m in resolved.values() for t in m]
    missing = [t for t in tasks if t not in placed]
    twice = sorted({t for t in placed if placed.count(t) > 1})
    if missing or twice:
        raise ValueError(
            f"task weighting: groups {dict(groups)} must put every loss task {tasks} in exactly one group; "
            f"missing {missing}, in several groups {twice}"
        )
    return resolved


class TaskWeighting(nn.Module):
    """Base class: holds the weights ``w`` (one per task or group) and computes ``sum_i w_i L_i``.

    Args:
        tasks: the loss tasks of the net, e.g. ``["seg", "depth", "waypoints", "control"]``.
        init: initial weights (list aligned with the weight names, dict name -> value, or None = ones).
        groups: optional weight name -> member tasks (see :data:`PAPER_GROUPS`); None = one per task.
    """

    adaptive: bool = False

    def __init__(self, tasks: Sequence[str], init: Weights = None, groups: Groups = None) -> None:
        super().__init__()
        self.members = resolve_groups(tasks, groups)
        self.tasks: list[str] = list(self.members)
        w0 = self._initial(init)
        if self.adaptive:
            self.w = nn.Parameter(w0.clone())
        else:
            self.register_buffer("w", w0.clone())
        self.register_buffer("w_init", w0.clone())
        self.register_buffer("epoch_weights", w0.clone())

    def _initial(self, init) -> Tensor:
        name = type(self).__name__
        if init is None:
            values = [1.0] * len(self.tasks)
        elif isinstance(init, Mapping):
            missing = [t for t in self.tasks if t not in init]
            if missing:
                raise ValueError(f"{name}: weights {dict(init)} give no value for {missing}")
            values = [float(init[t]) for t in self.tasks]
        else:
            values = [float(v) for v in init]
            if len(values) != len(self.tasks):
                raise ValueError(
                    f"{name}: {len(values)} weights given for the {len(self.tasks)} tasks {self.tasks}"
                )
        if any(not v > 0 for v in values):
            raise ValueError(f"{name}: weights must be > 0, got {values}")
        return torch.tensor(values, dtype=torch.float32)

    def weights(self) -> Tensor:
        """The current weights (a detached copy, aligned with ``tasks``)."""
        return self.w.detach().clone()

    def weights_at_epoch_start(self) -> Tensor:
        """The weights in use during the current epoch (the authors log these for an epoch)."""
        return self.epoch_weights.clone()

    def group_loss(self, losses: Mapping[str, Tensor], name: str) -> Tensor:
        """The (unweighted) loss of one weight: the sum of its member tasks' losses."""
        return sum(losses[t].reshape(()) for t in self.members[name])

    def stacked(self, losses: Mapping[str, Tensor]) -> Tensor:
        """One (group) loss per weight, in ``tasks`` order; every loss task must be present, no other."""
        expected = {t for m in self.members.values() for t in m}
        if set(losses) != expected:
            name = type(self).__name__
            raise ValueError(
                f"{name}: losses for {sorted(losses)} given, expected exactly {sorted(expected)}"
            )
        return torch.stack([self.group_loss(losses, g) for g in self.tasks])

    def total(self, losses: Mapping[str, Tensor]) -> Tensor:
        """``sum_i w_i L_i`` (the weights carry gradients only for the adaptive strategies)."""
        stacked = self.stacked(losses)
        return (self.w.to(stacked.dtype) * stacked).sum()

    def on_epoch_start(self) -> None:
        with torch.no_grad():
            self.epoch_weights.copy_(self.w)

    def on_first_batch(self, losses: Mapping[str, Tensor]) -> None:
        """Called with the losses of the first batch of every epoch."""

    def on_last_batch(
        self,
        losses: Mapping[str, Tensor],
        shared_params: Mapping[str, Tensor],
        total: Tensor | None = None,
        lr: float | None = None,
        grad_scale: float = 1.0,
    ) -> dict[str, float]:
        """Called on the last batch after ``(grad_scale * total).backward(retain_graph=True)``;
        returns diagnostics."""
        return {}

    def on_epoch_end(self) -> None:
        """Called after the last batch of every epoch."""

    def extra_repr(self) -> str:
        return f"members={self.members}, weights={[round(v, 6) for v in self.w.tolist()]}"


class FixedWeights(TaskWeighting):
    """Constant weights, e.g. ``[1, 1, 1]`` (what the authors' MGN amounts to) or Huang's ``[2, 10, 1]``."""

    def __init__(self, tasks: Sequence[str], weights: Weights = None, groups: Groups = None) -> None:
        super().__init__(tasks, weights, groups)


class AdaptiveWeighting(TaskWeighting):
    """Shared bookkeeping of MGN and GradNorm: reference losses, shared parameters, renormalisation."""

    adaptive = True

    def __init__(
        self,
        tasks: Sequence[str],
        init: Weights = None,
        groups: Groups = None,
        alpha: float = 1.5,
        lr: float = 1e-4,
    ) -> None:
        super().__init__(tasks, init, groups)
        self.alpha = float(alpha)
        self.lr = float(lr)
        self.register_buffer("loss0", torch.full((len(self.tasks),), float("nan")))

    def on_first_batch(self, losses: Mapping[str, Tensor]) -> None:
        # L_i(0) is re-taken at the start of every epoch (authors' MGN and compact-perception GradNorm)
        with torch.no_grad():
            self.loss0.copy_(self.stacked(losses).detach())

    def on_epoch_end(self) -> None:
        with torch.no_grad():
            self.w.mul_(self.w_init.sum() / self.w.sum())
        self.w.grad = None

    def shared_param(self, name: str, shared_params: Mapping[str, Tensor]) -> Tensor:
        """The parameter for a weight: ``shared_params[name]``, else that of its first member task."""
        for key in [name, *self.members[name]]:
            if key in shared_params:
                return shared_params[key]
        raise ValueError(
            f"{type(self).__name__}: no shared parameter for {name!r} (tasks {self.members[name]}); "
            f"the net's mgn_params must name one per task, got {sorted(shared_params)}"
        )

    def grad_norms(
        self,
        losses: Mapping[str, Tensor],
        shared_params: Mapping[str, Tensor],
        create_graph: bool,
        grad_scale: float = 1.0,
    ):
        """``||dL_i/d theta_i||_2`` per weight, from the UNWEIGHTED (group) losses.

        Differentiates each group loss itself, not a slice of a stack (which would hide an unused param).
        ``grad_scale``: differentiate ``grad_scale * L_i`` and divide the norm back (fp16 loss scaling).
        """
        norms = []
        for name in self.tasks:
            param = self.shared_param(name, shared_params)
            loss = self.group_loss(losses, name)
            if grad_scale != 1.0:
                loss = loss * grad_scale
            (grad,) = torch.autograd.grad(
                loss, param, retain_graph=True, create_graph=create_graph, allow_unused=True
            )
            if grad is None:
                raise ValueError(
                    f"{type(self).__name__}: the {name} loss does not depend on its shared parameter "
                    f"(shape {tuple(param.shape)}); check the net's mgn_params"
                )
            # the norm in float32: an fp16 gradient's squared sum overflows long before its entries do
            norm = grad.float().norm()
            norms.append(norm / grad_scale if grad_scale != 1.0 else norm)
        return torch.stack(norms)

    def loss_ratios(self, stacked: Tensor) -> Tensor:
        """``r_i = (L_i / L_i(0)) / mean_j (L_j / L_j(0))`` (detached)."""
        if bool(torch.isnan(self.loss0).any()):
            raise ValueError(f"{type(self).__name__}: on_first_batch was not called before on_last_batch")
        rel = stacked.detach() / self.loss0.clamp_min(torch.finfo(self.loss0.dtype).tiny)
        return rel / rel.mean()

    def _step(
        self,
        grad: Tensor,
        lr: float,
        diagnostics: dict[str, float],
        floor: float | None = None,
        grad_scale: float = 1.0,
        norms: Tensor | None = None,
    ) -> None:
        with torch.no_grad():
            new = self.w - lr * grad.to(self.w.dtype)
            if floor is not None:
                new = new.clamp_min(floor)
            finite = bool(torch.isfinite(new).all())
            if norms is not None and grad_scale != 1.0:  # overflowed scaled norms: skip, as the scaler does
                finite = finite and bool(torch.isfinite(norms).all())
            if not finite and grad_scale != 1.0:
                # loss scaling overflowed this step: the GradScaler skips the model step, so do the weights
                diagnostics["weight_step_skipped"] = 1.0
                self.w.grad = None
                return
            diagnostics["weight_step_skipped"] = 0.0
            if not finite:
                raise ValueError(
                    f"{type(self).__name__}: non-finite task weights {new.tolist()}; {diagnostics}"
                )
            self.w.copy_(new)
        self.w.grad = None

    def _diagnostics(self, lgrad: Tensor, norms: Tensor, targets: Tensor, ratios: Tensor, grad: Tensor, lr):
        out = {"lgrad": float(lgrad.detach()), "lr_weights": float(lr)}
        for i, name in enumerate(self.tasks):
            out[f"gnorm_{name}"] = float(norms[i].detach())
            out[f"gtarget_{name}"] = float(targets[i])
            out[f"loss_ratio_{name}"] = float(ratios[i])
            out[f"weight_grad_{name}"] = float(grad[i])
        return out


class MGNAsCoded(AdaptiveWeighting):
    """The authors' "modified gradient normalisation", exactly as coded (docs/authors_code.md#mgn-as-coded).

    On the last batch: ``G_i = ||dL_i/d theta_i||`` of the UNWEIGHTED losses (``create_graph=True``),
    ``G_bar = mean G``, ``r_i = (L_i/L_i(0)) / mean``, ``C_i = (G_bar r_i)^alpha`` detached,
    ``L_grad = sum |G_i - C_i|``; ``L_grad.backward()`` (which, as coded, also adds second-order gradients
    to the model's parameters before the model optimiser steps), then one plain SGD step of the weights
    with the model's current lr. G does not depend on w, so the weights' gradient is only
    ``d total / d w_i = L_i`` (last batch): ``w_i <- w_i - lr L_i``, renormalised after the epoch.

    Args:
        tasks, init, groups: see :class:`TaskWeighting` (init, groups, alpha and lr are keywords, passed on
            to :class:`AdaptiveWeighting`).
        alpha: 1.5 as coded.
        lr: used when the caller passes no ``lr`` (the authors sync it to the model's lr every epoch).
        second_order_into_model: ``L_grad.backward()`` into the model as coded (True) or not at all.
    """

    def __init__(self, tasks: Sequence[str], *, second_order_into_model: bool = True, **options) -> None:
        super().__init__(tasks, **options)
        self.second_order_into_model = bool(second_order_into_model)

    def grad_loss(
        self, losses: Mapping[str, Tensor], shared_params: Mapping[str, Tensor], grad_scale: float = 1.0
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(L_grad, G, C, r)`` as coded; L_grad keeps its graph into the model (not into w)."""
        stacked = self.stacked(losses)
        norms = self.grad_norms(losses, shared_params, create_graph=True, grad_scale=grad_scale)
        ratios = self.loss_ratios(stacked)
        targets = (norms.mean() * ratios).pow(self.alpha).detach()
        return (norms - targets).abs().sum(), norms, targets, ratios

    def on_last_batch(self, losses, shared_params, total=None, lr=None, grad_scale=1.0):
        lr = self.lr if lr is None else float(lr)
        grad_scale = float(grad_scale)
        if total is None:
            total = self.total(losses)
        # the weights' gradient of the last batch's total.backward() (optima_lw.zero_grad() came just before)
        try:
            (dw_total,) = torch.autograd.grad(total, self.w, retain_graph=True)
        except RuntimeError as err:
            raise ValueError(
                "MGNAsCoded: the last batch's graph is gone; call total.backward(retain_graph=True) on the "
                f"last batch, with total from this weighting's total() ({err})"
            ) from err
        lgrad, norms, targets, ratios = self.grad_loss(losses, shared_params, grad_scale)
        self.w.grad = None
        if self.second_order_into_model:
            # scaled like the total's backward: the GradScaler unscales the sum of both before the step
            (lgrad * grad_scale if grad_scale != 1.0 else lgrad).backward()
        dw_lgrad = self.w.grad / grad_scale if self.w.grad is not None else torch.zeros_like(dw_total)
        grad = dw_total + dw_lgrad
        diagnostics = self._diagnostics(lgrad, norms, targets, ratios, grad, lr)
        self._step(grad, lr, diagnostics, grad_scale=grad_scale, norms=norms)
        return diagnostics


class GradNorm(AdaptiveWeighting):
    """GradNorm as intended (compact-perception; Chen et al. 2018).

    See docs/authors_code.md#the-intended-gradnorm.

    ``G_i = w_i ||dL_i/d theta_i||`` (weighted), target ``C_i = G_bar r_i^alpha`` (detached),
    ``L_grad = sum |G_i - C_i|``; its gradient goes to the weights only (the model's gradients are left
    as ``total.backward()`` made them), one SGD step with ``lr`` (0.1), weights kept >= ``min_weight``,
    renormalised after the epoch. The step happens on the last batch of each epoch like MGN.

    Args:
        tasks, init, groups: see :class:`TaskWeighting` (init, groups and alpha are keywords, passed on to
            :class:`AdaptiveWeighting`).
        alpha: GradNorm's asymmetry, 1.5.
        lr: SGD lr of the weights (0.1 in compact-perception).
        follow_model_lr: use the caller's (model) lr instead of ``lr``.
        initial_loss: ``"epoch"`` re-takes L_i(0) at every epoch's first batch (compact-perception);
            ``"run"`` keeps the first epoch's (the GradNorm paper's L_i(0)).
        min_weight: floor after each step, so a weight cannot turn negative (not in the originals).
    """

    def __init__(
        self,
        tasks: Sequence[str],
        *,
        lr: float = 0.1,
        follow_model_lr: bool = False,
        initial_loss: str = "epoch",
        min_weight: float = 1e-3,
        **options,
    ) -> None:
        super().__init__(tasks, lr=lr, **options)
        if initial_loss not in ("epoch", "run"):
            raise ValueError(f"GradNorm: initial_loss must be 'epoch' or 'run', got {initial_loss!r}")
        self.follow_model_lr = bool(follow_model_lr)
        self.initial_loss = initial_loss
        self.min_weight = float(min_weight)

    def on_first_batch(self, losses):
        if self.initial_loss == "epoch" or bool(torch.isnan(self.loss0).any()):
            super().on_first_batch(losses)

    def grad_loss(
        self, losses: Mapping[str, Tensor], shared_params: Mapping[str, Tensor], grad_scale: float = 1.0
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(L_grad, G, C, r)``; L_grad depends on the model only through detached norms, so on w only."""
        stacked = self.stacked(losses)
        norms = self.grad_norms(losses, shared_params, create_graph=False, grad_scale=grad_scale).detach()
        weighted = self.w.to(norms.dtype) * norms
        ratios = self.loss_ratios(stacked)
        targets = (weighted.mean() * ratios.pow(self.alpha)).detach()
        return (weighted - targets).abs().sum(), weighted, targets, ratios

    def on_last_batch(self, losses, shared_params, total=None, lr=None, grad_scale=1.0):
        lr = float(lr) if (self.follow_model_lr and lr is not None) else self.lr
        grad_scale = float(grad_scale)
        lgrad, weighted, targets, ratios = self.grad_loss(losses, shared_params, grad_scale)
        (grad,) = torch.autograd.grad(lgrad, self.w)
        diagnostics = self._diagnostics(lgrad, weighted, targets, ratios, grad, lr)
        self._step(grad, lr, diagnostics, floor=self.min_weight, grad_scale=grad_scale, norms=weighted)
        return diagnostics

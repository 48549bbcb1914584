"""Trivial baselines for the learning check: what a model must beat to have learnt anything.

mean waypoints and mean control (over the training windows), the majority class everywhere, the mean
depth everywhere; scored on the test routes with the same metric classes as the networks. A reference
for models whose control sees only the command (Huang et al.): the mean control per command
(``test/ctrl_mae_command``).

The blended (PID + MLP) control is not a learnt output: the authors' PID is a speed/turn controller
with fixed gains, not a model of the operator's joystick. Its reference is the same PID on the TRUE
waypoints (``PidOnTrueWaypoints``), stepped in test order with the state reset per route.

What the camera is worth: ``BlindTrees``, gradient-boosted trees (scikit-learn's
HistGradientBoostingRegressor) on what a blind policy has, [rp1, rp2, speed, command], one per waypoint
coordinate and control channel. A camera model that does not beat them clearly drives from the route
points, not from what it sees.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from seqdeepipc.labels import N_CLASSES
from seqdeepipc.navigation.control import ControlPolicy
from seqdeepipc.navigation.geo import COMMAND_NAMES
from seqdeepipc.training.losses import LOSS_TASKS
from seqdeepipc.training.metrics import MetricSet

N_COMMANDS = len(COMMAND_NAMES)
BLIND_TASKS = ("waypoints", "control")


@torch.no_grad()
def fit_trivial(train_loader, also=()) -> dict[str, Tensor]:
    """Training-set statistics: mean waypoints (N×2), mean control (C), majority class, mean valid depth,
    and (when batches carry ``command``) the mean control per command (N_COMMANDS×C; a command never
    seen in training gets the overall mean). Each of ``also`` gets ``observe(batch)`` in the same pass."""
    wp_sum = ctrl_sum = cmd_sum = None
    cmd_n = torch.zeros(N_COMMANDS, dtype=torch.float64)
    n = 0
    class_counts = torch.zeros(N_CLASSES, dtype=torch.float64)
    depth_sum, depth_n = 0.0, 0
    for batch in train_loader:
        wp, ctrl = batch["waypoints"].double(), batch["control"].double()
        wp_sum = wp.sum(0) if wp_sum is None else wp_sum + wp.sum(0)
        ctrl_sum = ctrl.sum(0) if ctrl_sum is None else ctrl_sum + ctrl.sum(0)
        n += wp.shape[0]
        if "command" in batch:
            one_hot = torch.nn.functional.one_hot(batch["command"].long(), N_COMMANDS).double()
            cmd_sum = one_hot.T @ ctrl if cmd_sum is None else cmd_sum + one_hot.T @ ctrl
            cmd_n += one_hot.sum(0)
        class_counts += torch.bincount(batch["seg"][:, -1].reshape(-1), minlength=N_CLASSES).double()
        depth = batch["depth"][:, -1]
        valid = torch.isfinite(depth)
        depth_sum += float(depth[valid].double().sum())
        depth_n += int(valid.sum())
        for extra in also:
            extra.observe(batch)
    if n == 0:
        raise ValueError("trivial baselines: the training split has no windows")
    stats = {
        "waypoints": (wp_sum / n).float(),
        "control": (ctrl_sum / n).float(),
        "majority_class": class_counts.argmax(),
        "depth": torch.tensor(depth_sum / max(depth_n, 1), dtype=torch.float32),
    }
    if cmd_sum is not None:
        per_cmd = cmd_sum / cmd_n.clamp(min=1).unsqueeze(1)
        stats["control_per_command"] = torch.where(cmd_n.unsqueeze(1) > 0, per_cmd, ctrl_sum / n).float()
    return stats


def trivial_outputs(stats: dict[str, Tensor], batch: dict) -> dict[str, Tensor]:
    """The constant predictions, shaped like a network's outputs for this batch."""
    b, k, _, h, w = batch["rgb"].shape
    seg = torch.zeros(b, k, N_CLASSES, h, w)
    seg[:, :, int(stats["majority_class"])] = 1.0
    return {
        "seg": seg,
        "depth": stats["depth"].expand(b, k, 1, h, w).clone(),
        "waypoints": stats["waypoints"].expand(b, *stats["waypoints"].shape).clone(),
        "control": stats["control"].expand(b, *stats["control"].shape).clone(),
    }


class PidOnTrueWaypoints:
    """Control MAE of the authors' PID driven by the ground-truth waypoints (the blend's reference),
    stepped frame by frame in test order; ``update`` per batch, ``compute`` at the end."""

    def __init__(self, turn_sign: float, control_dim: int = 3, reset_per_route: bool = True) -> None:
        self.policy = ControlPolicy(control_dim=control_dim, controller="pid_only", turn_sign=turn_sign)
        self.reset_per_route = reset_per_route
        self.total, self.n, self.last_route = 0.0, 0, None

    @torch.no_grad()
    def update(self, batch: dict) -> None:
        for i, meta in enumerate(batch["meta"]):
            if self.reset_per_route and meta["route"] != self.last_route:
                self.policy.reset()
            self.last_route = meta["route"]
            u, _ = self.policy.step(batch["waypoints"][i : i + 1], None, batch["speed"][i : i + 1, 0])
            self.total += float((u - batch["control"][i : i + 1]).abs().mean())
            self.n += 1

    def compute(self) -> float:
        if self.n == 0:
            raise ValueError("trivial baselines: the test split has no windows")
        return self.total / self.n


class MeanControlPerCommand:
    """Control MAE of the training routes' mean control per command (``test/ctrl_mae_command``): what a
    control head that sees nothing of the route but the command can reach; ``update`` per batch."""

    def __init__(self, per_command: Tensor) -> None:
        self.per_command = per_command
        self.total, self.n = 0.0, 0

    @torch.no_grad()
    def update(self, batch: dict) -> None:
        pred = self.per_command[batch["command"].long()]
        self.total += float((pred - batch["control"]).abs().double().sum())
        self.n += batch["control"].numel()

    def compute(self) -> float:
        if self.n == 0:
            raise ValueError("trivial baselines: the test split has no windows")
        return self.total / self.n


COMMAND_COLUMN = 0  # blind_features' first column, a categorical feature for the trees


def blind_features(batch: dict) -> np.ndarray:
    """[command, rp1 x, rp1 y, rp2 x, rp2 y, speed (S)] per window (B x (5 + S)), float64."""
    rp = batch["route_points"].double().reshape(len(batch["route_points"]), -1)
    speed = batch["speed"].double().reshape(len(rp), -1)
    return torch.cat([batch["command"].double().reshape(-1, 1), rp, speed], 1).numpy()


class BlindTrees:
    """Gradient-boosted trees on [rp1, rp2, speed, command] (the command a categorical feature): one
    HistGradientBoostingRegressor per waypoint coordinate and control channel, scikit-learn's defaults
    (100 iterations, learning rate 0.1, 31 leaves) and a fixed ``seed``. ``observe`` training batches,
    ``fit``, then ``update`` test batches (scored with the networks' ``MetricSet``) and ``compute``."""

    def __init__(self, seed: int = 0, extra=None) -> None:
        self.seed = int(seed)
        self.extra = extra  # batch -> B x E more features after the route inputs (None: none)
        self._x: list[np.ndarray] = []
        self._y: list[np.ndarray] = []
        self.models: list = []
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.metrics = MetricSet(BLIND_TASKS)

    def features(self, batch: dict) -> np.ndarray:
        x = blind_features(batch)
        return x if self.extra is None else np.concatenate([x, self.extra(batch)], 1)

    def observe(self, batch: dict) -> None:
        self.shapes = {t: tuple(batch[t].shape[1:]) for t in BLIND_TASKS}
        self._x.append(self.features(batch))
        self._y.append(
            np.concatenate([batch[t].double().reshape(len(batch[t]), -1).numpy() for t in BLIND_TASKS], 1)
        )

    def fit(self) -> BlindTrees:
        from sklearn.ensemble import HistGradientBoostingRegressor

        if not self._x:
            raise ValueError("no-camera trees: the training split has no windows")
        x, y = np.concatenate(self._x), np.concatenate(self._y)
        self.models = [
            HistGradientBoostingRegressor(categorical_features=[COMMAND_COLUMN], random_state=self.seed).fit(
                x, y[:, j]
            )
            for j in range(y.shape[1])
        ]
        self._x, self._y = [], []
        return self

    def predict(self, batch: dict) -> dict[str, Tensor]:
        """The trees' waypoints (B x N x 2) and control (B x C) for a batch."""
        x = self.features(batch)
        y = torch.from_numpy(np.stack([m.predict(x) for m in self.models], 1)).float()
        out, at = {}, 0
        for t in BLIND_TASKS:
            size = int(np.prod(self.shapes[t]))
            out[t] = y[:, at : at + size].reshape(len(x), *self.shapes[t])
            at += size
        return out

    @torch.no_grad()
    def update(self, batch: dict) -> None:
        self.metrics.update(self.predict(batch), batch)

    def compute(self) -> dict[str, float]:
        return {f"test/{k}": float(v) for k, v in self.metrics.compute().items()}


@torch.no_grad()
def score_trivial(stats: dict[str, Tensor], test_loader, also=()) -> dict[str, float]:
    """The trivial predictions' test metrics; each of ``also`` gets ``update(batch)`` in the same pass."""
    metrics = MetricSet(LOSS_TASKS)
    for batch in test_loader:
        metrics.update(trivial_outputs(stats, batch), batch)
        for extra in also:
            extra.update(batch)
    return {f"test/{k}": float(v) for k, v in metrics.compute().items()}


def trivial_baselines(datamodule, turn_sign: float = -1.0, reset_per_route: bool = True) -> dict[str, float]:
    """Fit on the training routes, score on the test routes (one pass over them); ``test/ctrl_mae_blended``
    is the PID reference."""
    return reference_baselines(datamodule, turn_sign, reset_per_route, trees_seed=None)["trivial"]


def reference_baselines(
    datamodule, turn_sign: float = -1.0, reset_per_route: bool = True, trees_seed: int | None = 0
) -> dict[str, dict[str, float]]:
    """``{"trivial": trivial_baselines' scores, "no-camera trees": BlindTrees' test metrics}``, fitted in one
    pass over the training routes and scored in one pass over the test routes (``trees_seed=None``: no
    trees)."""
    datamodule.setup("fit")
    trees = [] if trees_seed is None else [BlindTrees(trees_seed)]
    stats = fit_trivial(datamodule.train_dataloader(), also=trees)
    for t in trees:
        t.fit()
    datamodule.setup("test")
    references = {
        "test/ctrl_mae_blended": PidOnTrueWaypoints(turn_sign, int(stats["control"].numel()), reset_per_route)
    }
    if "control_per_command" in stats:
        references["test/ctrl_mae_command"] = MeanControlPerCommand(stats["control_per_command"])
    scores = score_trivial(stats, datamodule.test_dataloader(), also=[*references.values(), *trees])
    out = {"trivial": scores | {key: ref.compute() for key, ref in references.items()}}
    if trees:
        out["no-camera trees"] = trees[0].compute()
    return out

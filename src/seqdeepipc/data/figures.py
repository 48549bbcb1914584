"""Qualitative figures like the paper's Fig. 5: RGB, predicted segmentation and depth, the BEV with
predicted and true waypoints and the route points, and control bars against the ground truth.

A window's panels (:func:`colorize`, :func:`bev_labels`, :func:`draw_plan`, :func:`draw_control`) are drawn
by the loader's viewer (:mod:`seqdeepipc.data.view`) and, with a network's predictions, by the
LightningModule's test figures (:func:`save_test_figures`). Networks are read by duck typing (a
``bev_projector`` attribute), so this module imports none."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from torch import Tensor  # noqa: E402

from seqdeepipc.labels import PALETTE  # noqa: E402
from seqdeepipc.navigation.geo import COMMAND_NAMES  # noqa: E402

CONTROL_NAMES = ("x (lateral)", "y (forward)", "θ (yaw)", "ry")


def colorize(labels: np.ndarray) -> np.ndarray:
    """H×W class ids -> H×W×3 uint8 with the Cityscapes palette (0 = none is black)."""
    return np.asarray(PALETTE, dtype=np.uint8)[labels.clip(0, len(PALETTE) - 1)]


def projector_extent(projector) -> tuple[float, float, float, float]:
    """(left, right, near, far) metres of a BevProjector's grid, for plotting in the robot frame."""
    return -float(projector.lateral_m), float(projector.lateral_m), 0.0, float(projector.forward_m)


def bev_extent(net) -> tuple[float, float, float, float]:
    """The network's BEV extent; nets without a BEV get the paper grid's (±16 m, 16 m) for the plan panel."""
    projector = getattr(net, "bev_projector", None)
    return projector_extent(projector) if projector is not None else (-16.0, 16.0, 0.0, 16.0)


def bev_labels(occupancy: np.ndarray) -> np.ndarray:
    """BEV occupancy ``... x C x Hb x Wb`` -> ``... x Hb x Wb`` class ids for display: the first
    occupied class of a cell (a cell may hold several), 0 = none where no point fell."""
    occupancy = np.asarray(occupancy)
    return np.where(occupancy.sum(-3) > 0, occupancy.argmax(-3), 0)


def draw_plan(
    ax: plt.Axes,
    labels: np.ndarray | None,
    extent: tuple[float, float, float, float],
    waypoints: np.ndarray,
    route_points: np.ndarray,
    waypoints_pred: np.ndarray | None = None,
    title: str = "BEV + plan",
) -> None:
    """The robot-frame plan (x right, y forward, metres): BEV class ids ``labels`` (row 0 farthest)
    under the true (and predicted) waypoints and the route points; ``extent`` = (left, right, near, far)."""
    left, right, near, far = extent
    if labels is not None:
        ax.imshow(colorize(labels), extent=(left, right, near, far), origin="upper")
    ax.plot(waypoints[:, 0], waypoints[:, 1], "o-", color="white", mec="black", label="waypoints (true)")
    if waypoints_pred is not None:
        ax.plot(waypoints_pred[:, 0], waypoints_pred[:, 1], "x-", color="cyan", label="waypoints (pred)")
    ax.plot(
        route_points[:, 0], route_points[:, 1], "*", color="yellow", ms=12, mec="black", label="route points"
    )
    ax.set_xlim(left, right)
    ax.set_ylim(near, far)
    ax.set_xlabel("x right (m)")
    ax.set_ylabel("y forward (m)")
    ax.set_title(title)
    ax.legend(fontsize=6, loc="lower left")


def draw_control(ax: plt.Axes, series: list[tuple[str, np.ndarray, str]], title: str = "control") -> None:
    """Horizontal bars, one group per control channel; ``series``: [(name, C values, colour)], truth first."""
    n = len(series[0][1])
    width = 0.8 / len(series)
    for i, (name, values, color) in enumerate(series):
        ax.barh(np.arange(n) + i * width, values, height=width, color=color, label=name)
    ax.set_yticks(np.arange(n) + 0.4 - width / 2, CONTROL_NAMES[:n])
    ax.axvline(0, color="grey", lw=0.5)
    ax.set_xlim(-1.1, 1.1)
    ax.set_title(title)
    ax.legend(fontsize=6)


def draw_frame(batch: dict, pred: dict[str, Tensor], blended: Tensor | None, net) -> plt.Figure:
    """One test frame (index 0 of the given batch slices) as a figure."""
    # the perception panels the net has (a net without a camera predicts none)
    panels = ["rgb"] + [t for t in ("seg", "depth") if t in pred] + ["plan", "control"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.0))
    ax = dict(zip(panels, axes))
    meta = batch["meta"][0]
    fig.suptitle(f"{meta['route']} / {meta['stem']}  command: {COMMAND_NAMES[int(batch['command'][0])]}")

    rgb = batch["rgb"][0, -1].permute(1, 2, 0).float().numpy().clip(0, 255).astype(np.uint8)
    ax["rgb"].imshow(rgb)
    ax["rgb"].set_title("RGB (current)")
    if "seg" in ax:
        ax["seg"].imshow(colorize(pred["seg"][0, -1].argmax(0).numpy()))
        ax["seg"].set_title("segmentation (pred)")
    if "depth" in ax:
        ax["depth"].imshow(pred["depth"][0, -1, 0].numpy(), cmap="magma", vmin=0, vmax=1)
        ax["depth"].set_title("depth (pred, /40 m)")

    labels = bev_labels(pred["bev"][0, -1].numpy()) if "bev" in pred else None
    draw_plan(
        ax["plan"],
        labels,
        bev_extent(net),
        batch["waypoints"][0].numpy(),
        batch["route_points"][0].numpy(),
        pred["waypoints"][0].numpy() if "waypoints" in pred else None,
        title="BEV + plan" if labels is not None else "plan",
    )

    series = [("true", batch["control"][0].numpy(), "black")]
    if "control" in pred:
        series.append(("MLP", pred["control"][0].numpy(), "tab:blue"))
    if blended is not None:
        series.append(("blended", blended[0].numpy(), "tab:orange"))
    draw_control(ax["control"], series)
    for a in axes[: len(panels) - 2]:
        a.axis("off")
    fig.tight_layout()
    return fig


def save_test_figures(samples: list[tuple[dict, dict, Tensor | None]], out_dir: Path, net) -> list[Path]:
    """Write one PNG per sample; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for batch, pred, blended in samples:
        meta = batch["meta"][0]
        fig = draw_frame(batch, pred, blended, net)
        path = out_dir / f"{meta['route']}_{meta['stem']}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths

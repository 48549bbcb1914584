"""Qualitative figures like the paper's Fig. 5: RGB, predicted segmentation and depth, the BEV with
predicted and true waypoints and the route points, and control bars against the ground truth."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from torch import Tensor  # noqa: E402

from .data.layout import PALETTE  # noqa: E402

CONTROL_NAMES = ("x (lateral)", "y (forward)", "θ (yaw)", "ry")
COMMAND_NAMES = ("straight", "left", "right")


def colorize(labels: np.ndarray) -> np.ndarray:
    """H×W class ids -> H×W×3 uint8 with the Cityscapes palette (0 = none is black)."""
    return np.asarray(PALETTE, dtype=np.uint8)[labels.clip(0, len(PALETTE) - 1)]


def bev_extent(net) -> tuple[float, float, float, float]:
    """(left, right, near, far) metres covered by the network's BEV grid, for plotting in metres."""
    bev = getattr(net, "bev", None)
    lateral = float(getattr(bev, "lateral_m", 16.0))
    forward = float(getattr(bev, "forward_m", 16.0))
    return -lateral, lateral, 0.0, forward


def draw_frame(batch: dict, pred: dict[str, Tensor], blended: Tensor | None, net) -> plt.Figure:
    """One test frame (index 0 of the given batch slices) as a figure."""
    panels = ["rgb", "seg"] + (["depth"] if "depth" in pred else []) + ["plan", "control"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.0))
    ax = dict(zip(panels, axes))
    meta = batch["meta"][0]
    fig.suptitle(f"{meta['route']} / {meta['stem']}  command: {COMMAND_NAMES[int(batch['command'][0])]}")

    rgb = batch["rgb"][0, -1].permute(1, 2, 0).float().numpy().clip(0, 255).astype(np.uint8)
    ax["rgb"].imshow(rgb)
    ax["rgb"].set_title("RGB (current)")
    seg = pred["seg"][0, -1].argmax(0).numpy() if "seg" in pred else batch["seg"][0, -1].numpy()
    ax["seg"].imshow(colorize(seg))
    ax["seg"].set_title("segmentation (pred)")
    if "depth" in ax:
        ax["depth"].imshow(pred["depth"][0, -1, 0].numpy(), cmap="magma", vmin=0, vmax=1)
        ax["depth"].set_title("depth (pred, /40 m)")

    plan = ax["plan"]
    left, right, near, far = bev_extent(net)
    if "bev" in pred:
        occupancy = pred["bev"][0, -1]
        labels = np.where(occupancy.sum(0).numpy() > 0, occupancy.argmax(0).numpy(), 0)
        plan.imshow(colorize(labels), extent=(left, right, near, far), origin="upper")
    wp_true = batch["waypoints"][0].numpy()
    plan.plot(wp_true[:, 0], wp_true[:, 1], "o-", color="white", mec="black", label="waypoints (true)")
    if "waypoints" in pred:
        wp = pred["waypoints"][0].numpy()
        plan.plot(wp[:, 0], wp[:, 1], "x-", color="cyan", label="waypoints (pred)")
    rp = batch["route_points"][0].numpy()
    plan.plot(rp[:, 0], rp[:, 1], "*", color="yellow", ms=12, mec="black", label="route points")
    plan.set_xlim(left, right)
    plan.set_ylim(near, far)
    plan.set_xlabel("x right (m)")
    plan.set_ylabel("y forward (m)")
    plan.set_title("BEV + plan")
    plan.legend(fontsize=6, loc="lower left")

    bars = ax["control"]
    truth = batch["control"][0].numpy()
    n = len(truth)
    series = [("true", truth, "black")]
    if "control" in pred:
        series.append(("MLP", pred["control"][0].numpy(), "tab:blue"))
    if blended is not None:
        series.append(("blended", blended[0].numpy(), "tab:orange"))
    width = 0.8 / len(series)
    for i, (name, values, color) in enumerate(series):
        bars.barh(np.arange(n) + i * width, values, height=width, color=color, label=name)
    bars.set_yticks(np.arange(n) + 0.4 - width / 2, CONTROL_NAMES[:n])
    bars.axvline(0, color="grey", lw=0.5)
    bars.set_xlim(-1.1, 1.1)
    bars.set_title("control")
    bars.legend(fontsize=6)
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

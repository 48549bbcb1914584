"""A drawn waypoint lands on the pixel its robot-frame coordinates give (the viewer's and the test
figures' plan panel)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from seqdeepipc.data.figures import draw_plan
from seqdeepipc.data.layout import PALETTE


def test_waypoint_lands_on_its_pixel(tmp_path):
    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    labels = np.ones((32, 64), dtype=np.int64)  # all road: a coloured background
    waypoint = np.array([[2.0, 5.0]])
    route_points = np.array([[-10.0, 14.0], [-10.0, 14.0]])
    draw_plan(ax, labels, (-16.0, 16.0, 0.0, 16.0), waypoint, route_points)
    ax.get_legend().remove()
    fig.canvas.draw()
    col, row_from_bottom = ax.transData.transform(waypoint[0])
    image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
    row, col = int(round(image.shape[0] - row_from_bottom)), int(round(col))
    assert tuple(image[row, col]) == (255, 255, 255)  # the white waypoint marker
    far_col, far_row_from_bottom = ax.transData.transform((12.0, 2.0))
    far = image[int(round(image.shape[0] - far_row_from_bottom)), int(round(far_col))]
    assert tuple(far) == PALETTE[1]  # road colour where nothing is drawn
    plt.close(fig)


def test_a_test_figure_shows_only_the_perception_the_net_predicts():
    import torch

    from seqdeepipc.data.figures import draw_frame
    from seqdeepipc.nets import build_net

    batch = {
        "meta": [{"route": "r0", "stem": "00003"}],
        "command": torch.tensor([1]),
        "rgb": torch.zeros(1, 2, 3, 8, 16, dtype=torch.uint8),
        "seg": torch.ones(1, 2, 8, 16, dtype=torch.int64),
        "waypoints": torch.rand(1, 5, 2),
        "route_points": torch.rand(1, 2, 2),
        "control": torch.rand(1, 3),
    }
    pred = {"waypoints": torch.rand(1, 5, 2), "control": torch.rand(1, 3)}  # a net without a camera's
    fig = draw_frame(batch, pred, None, build_net("blind"))
    assert [a.get_title() for a in fig.axes] == ["RGB (current)", "plan", "control"]
    plt.close(fig)
    pred["seg"] = torch.rand(1, 2, 20, 8, 16)
    fig = draw_frame(batch, pred, None, build_net("blind"))
    assert [a.get_title() for a in fig.axes][1] == "segmentation (pred)"
    plt.close(fig)

"""A drawn waypoint lands on the pixel its robot-frame coordinates give (the viewer's and the test
figures' plan panel)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from seqdeepipc.data.layout import PALETTE
from seqdeepipc.training.figures import draw_plan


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

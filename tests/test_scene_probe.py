"""The scene probe's features: the lane ahead and the obstacles in view, in the robot frame."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from seqdeepipc.data.synthetic import Route
from seqdeepipc.data.synthetic.robot import RobotState
from seqdeepipc.data.synthetic.scene import PERSON, PrimitiveBuilder
from seqdeepipc.study.scene_probe import LANE_AHEAD_M, SIGHT_M, frame_features


def _scene(obstacles):
    pb = PrimitiveBuilder()
    for x, y in obstacles:
        pb.cylinder(x, y, 0.0, 0.4, 0.2, PERSON, (0.5, 0.5, 0.5))
    prims = pb.build()
    world = SimpleNamespace(primitives_at=lambda clock: prims)
    return SimpleNamespace(route=Route(np.array([[0.0, 0.0], [30.0, 0.0]])), world=world)


def test_frame_features_give_the_lane_ahead_and_the_nearest_obstacles_in_view():
    # robot 0.5 m left of a straight lane, facing along it; obstacles: ahead-right in view, one behind,
    # one outside the 105 deg view, one beyond SIGHT_M
    scene = _scene([(6.0, -1.0), (-3.0, 0.5), (3.0, 8.0), (12.0, 0.5), (4.0, 0.5)])
    frame = SimpleNamespace(state=RobotState(x=2.0, y=0.5, yaw=0.0), walker_clock=0.0)
    f = frame_features(scene, frame, 105.0)
    # the project's robot frame (docs/frames.md): x right, y forward
    lane = f[: 2 * len(LANE_AHEAD_M)].reshape(-1, 2)
    np.testing.assert_allclose(lane[:, 0], 0.5, atol=1e-6)  # the lane is 0.5 m to the right
    np.testing.assert_allclose(lane[:, 1], LANE_AHEAD_M, atol=0.05)
    near = f[2 * len(LANE_AHEAD_M) :].reshape(-1, 2)
    np.testing.assert_allclose(near, [[0.0, 2.0], [1.5, 4.0]], atol=1e-6)  # nearest first
    empty = frame_features(_scene([(-3.0, 0.0)]), frame, 105.0)[2 * len(LANE_AHEAD_M) :]
    assert empty.tolist() == pytest.approx([0.0, SIGHT_M, 0.0, SIGHT_M])

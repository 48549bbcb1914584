"""The scene probe's features: the lane ahead and the obstacles in view, in the robot frame."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from seqdeepipc.study.scene_probe import (
    BEV_CELLS,
    EDGE_BANDS_M,
    EDGE_CLASSES,
    EDGE_IMAGE_ROWS,
    ENCODER_PCA,
    LANE_AHEAD_M,
    LANE_COLUMNS,
    LANE_FAR_COLUMNS,
    LANE_NEAR_COLUMNS,
    OBSTACLE_COLUMNS,
    SEG_CELLS,
    SIGHT_M,
    ImageRungs,
    edge_features,
    frame_features,
    lookup,
    reduce_encoder,
)
from seqdeepipc.synthetic import RoutePath
from seqdeepipc.synthetic.robot import RobotState
from seqdeepipc.synthetic.scene import PERSON, PrimitiveBuilder


def _scene(obstacles):
    pb = PrimitiveBuilder()
    for x, y in obstacles:
        pb.cylinder(x, y, 0.0, 0.4, 0.2, PERSON, (0.5, 0.5, 0.5))
    prims = pb.build()
    world = SimpleNamespace(primitives_at=lambda clock: prims)
    return SimpleNamespace(route=RoutePath(np.array([[0.0, 0.0], [30.0, 0.0]])), world=world)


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


def _batch(seg, points):
    b = len(seg)
    return {"seg": seg[:, None], "points": points[:, None], "rgb": torch.zeros(b, 1, 3, *seg.shape[1:])}


def test_image_rungs_give_the_labelled_classes_per_image_cell_and_per_bev_cell():
    h, w = 8, 16  # SEG_CELLS 4 x 8: 2 x 2 pixels a cell; the BEV at H x W cells is pooled 1:1 to 8 x 16
    assert (h, w) == (2 * SEG_CELLS[0], 2 * SEG_CELLS[1]) and (h, w) == BEV_CELLS
    seg = torch.full((2, h, w), 3, dtype=torch.int64)
    seg[:, :, w // 2 :] = 5  # right half class 5
    points = torch.zeros(2, 2, h, w)
    points[:, 0], points[:, 1] = 1.0, 3.0  # every pixel 1 m right, 3 m ahead
    points[1, :, :, w // 2 :] = float("nan")  # sample 1: the class-5 half has no valid points
    out = ImageRungs((h, w))(_batch(seg, points))
    cells = out["seg"].reshape(2, -1, *SEG_CELLS)
    assert cells.shape[1] == 20
    np.testing.assert_allclose(cells.sum(1), 1.0)
    np.testing.assert_allclose(cells[:, 3, :, :4], 1.0)
    np.testing.assert_allclose(cells[:, 5, :, 4:], 1.0)
    bev = out["bev"].reshape(2, -1, *BEV_CELLS)
    # the paper grid at 8 x 16 cells: 2 m x 2 m; forward 3 m -> i = 1 -> row 8 - 1 - 1 = 6; lateral 1 m
    # -> column floor((1 + 16) / 2) = 8
    assert bev[0, 3, 6, 8] == 1.0 and bev[0, 5, 6, 8] == 1.0 and bev[0].sum() == 2.0
    assert bev[1, 3, 6, 8] == 1.0 and bev[1].sum() == 1.0  # no points, no class 5
    assert "encoder" not in out


def test_the_encoder_rung_is_reduced_on_its_training_rows_only():
    rng = np.random.default_rng(0)
    train = {("train", "r", f"{i:06d}"): rng.normal(size=40) for i in range(50)}
    test = {("test", "r", f"{i:06d}"): rng.normal(size=40) + 5.0 for i in range(10)}
    reduced = reduce_encoder({**train, **test})
    assert len(reduced) == 60 and reduced[("test", "r", "000000")].shape == (ENCODER_PCA,)
    x_train = np.stack([reduced[k] for k in train])
    np.testing.assert_allclose(x_train.mean(0), 0.0, atol=1e-9)  # centred on the training rows
    assert np.abs(np.stack([reduced[k] for k in test]).mean()) > 0.1  # the test rows keep their shift


def test_lookup_takes_the_current_frames_row_and_columns():
    table = {("train", "r00", "000001"): np.arange(12.0), ("test", "r01", "000002"): -np.arange(12.0)}
    batch = {"meta": [{"split": "test", "route": "r01", "stem": "000002"}]}
    np.testing.assert_array_equal(lookup(table, LANE_COLUMNS)(batch), -np.arange(8.0)[None])
    np.testing.assert_array_equal(lookup(table, OBSTACLE_COLUMNS)(batch), -np.arange(8.0, 12.0)[None])
    # the lane at LANE_AHEAD_M[0] is (x, y) columns 0, 1; at LANE_AHEAD_M[2:], columns 4..7
    assert LANE_AHEAD_M[0] == 1.0 and LANE_AHEAD_M[2:] == (5.0, 8.0)
    np.testing.assert_array_equal(lookup(table, LANE_NEAR_COLUMNS)(batch), [[-0.0, -1.0]])
    np.testing.assert_array_equal(lookup(table, LANE_FAR_COLUMNS)(batch), -np.arange(4.0, 8.0)[None])


def test_the_encoder_rungs_pool_the_f8_map_and_keep_every_cell():
    class Frozen(torch.nn.Module):  # an "encoder" whose f8 is the input's 2 x 2 blocks, per channel
        def preprocess(self, x):
            return x

        def rgb_encoder(self, x):
            return [None] * 8 + [F.avg_pool2d(x, 4)]

    seg = torch.zeros((1, 8, 8), dtype=torch.int64)
    batch = _batch(seg, torch.zeros(1, 2, 8, 8))
    batch["rgb"] = torch.arange(3 * 64.0).reshape(1, 1, 3, 8, 8)
    out = ImageRungs((8, 8), Frozen())(batch)
    f8 = F.avg_pool2d(batch["rgb"][:, -1], 4)
    np.testing.assert_allclose(out["encoder"], f8.mean((2, 3)).numpy())
    np.testing.assert_allclose(out["encoder_cells"], f8.flatten(1).numpy())
    assert out["encoder_cells"].shape == (1, 3 * 2 * 2)


@pytest.mark.parametrize(
    ("rungs", "encoder", "message"),
    [
        (
            ("lane", "nope"),
            "",
            "scene probe: rungs=nope: expected some of encoder, encoder_cells, encoder_lane, seg",
        ),
        (
            ("encoder_cells",),
            "",
            "scene probe: the encoder rungs need encoder=<a make-pretrain weights file>",
        ),
    ],
)
def test_run_refuses_unknown_rungs_and_encoder_rungs_without_weights(rungs, encoder, message):
    from seqdeepipc.errors import InputError
    from seqdeepipc.study.scene_probe import run

    with pytest.raises(InputError, match=re.escape(message)):
        run([], encoder, rungs)


def test_decode_lane_fits_on_training_rows_and_scores_r2_on_the_test_rows():
    from seqdeepipc.study.scene_probe import decode_lane

    rng = np.random.default_rng(1)
    mix = rng.normal(size=(2 * len(LANE_AHEAD_M), 30))
    cells, scene = {}, {}
    for split, n in (("train", 200), ("test", 50)):
        for i in range(n):
            lane = rng.normal(size=2 * len(LANE_AHEAD_M))
            key = (split, "r", f"{i:06d}")
            cells[key] = lane @ mix + 0.01 * rng.normal(size=30)  # the lane, mixed linearly into 30 features
            scene[key] = np.concatenate([lane, rng.normal(size=4)])  # + obstacle columns the read ignores
    decoded, r2 = decode_lane(cells, scene)
    assert r2 > 0.99
    key = ("test", "r", "000003")
    np.testing.assert_allclose(decoded[key], scene[key][LANE_COLUMNS], atol=0.05)
    noise = {k: rng.normal(size=30) for k in cells}  # features that hold no lane: R^2 near 0 or below
    assert decode_lane(noise, scene)[1] < 0.1


def test_edge_features_give_where_a_class_starts_ends_and_lies_along_each_row():
    occ = torch.zeros(1, 3, 11, dtype=torch.bool)
    occ[0, 0, 2:5] = True  # columns 2..4 of 0..10: first 0.2, last 0.4, mean 0.3, extent 0.2
    occ[0, 1, [0, 10]] = True  # both ends: mean 0.5, first 0, last 1
    out = edge_features(occ)
    assert out.shape == (1, 3, 4)
    np.testing.assert_allclose(out[0, 0], [0.3, 0.2, 0.4, 0.2], atol=1e-12)
    np.testing.assert_allclose(out[0, 1], [0.5, 0.0, 1.0, 1.0], atol=1e-12)
    assert out[0, 2].tolist() == [-1.0] * 4  # an empty row


def test_the_edge_rungs_read_the_labelled_walkway_in_the_image_and_in_its_bev():
    h, w = 16, 32  # the paper grid at 16 x 32 cells: 1 m x 1 m
    road, sidewalk = EDGE_CLASSES[:2]
    seg = torch.full((1, h, w), road, dtype=torch.int64)
    seg[:, :, 8:16] = sidewalk  # a sidewalk over image columns 8..15
    points = torch.full((1, 2, h, w), float("nan"))
    points[0, 0, -1, :], points[0, 1, -1, :] = 0.5, 3.5  # bottom row: every pixel 0.5 m right, 3.5 m ahead
    out = ImageRungs((h, w))(_batch(seg, points))
    image = out["seg_edges"].reshape(len(EDGE_CLASSES), EDGE_IMAGE_ROWS, 4)
    cols = np.linspace(0.0, 1.0, w)
    np.testing.assert_allclose(image[1], [[cols[8:16].mean(), cols[8], cols[15], cols[15] - cols[8]]] * 8)
    assert (image[2:] == -1.0).all()  # no terrain, no person
    bev = out["bev_edges"].reshape(len(EDGE_CLASSES), len(EDGE_BANDS_M), 4)
    # every point lands in column floor((0.5 + 16) / 1) = 16 at 3.5 m: the (3, 4) m band, road and sidewalk
    band = [i for i, (near, far) in enumerate(EDGE_BANDS_M) if near <= 3.5 < far]
    assert band == [1]
    for c in (0, 1):
        np.testing.assert_allclose(bev[c, 1], [16 / 31, 16 / 31, 16 / 31, 0.0])
        assert (bev[c, [0, 2, 3]] == -1.0).all()

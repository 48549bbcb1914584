"""The reader of a perfect segmentation: its maps, its net and its refusals."""

from __future__ import annotations

import re

import pytest
import torch

from seqdeepipc.labels import N_CLASSES
from seqdeepipc.nets.bev import BevProjector
from seqdeepipc.study.label_reader import (
    GROUPS,
    HIDDEN,
    N_COMMANDS,
    WIDTHS,
    LabelReader,
    collect,
    group_maps,
    run,
    score,
    train_reader,
)


def test_the_groups_split_every_class_once():
    ids = [i for group in GROUPS.values() for i in group]
    assert sorted(ids) == list(range(N_CLASSES))


def test_group_maps_mark_each_group_in_the_image_and_in_the_bev():
    h, w = 16, 32  # the paper grid at 16 x 32: 1 m cells
    seg = torch.full((1, h, w), 2, dtype=torch.int64)  # sidewalk
    seg[:, :, :4] = 12  # a person on the left
    points = torch.full((1, 2, h, w), float("nan"))
    points[0, 0, -1, 0], points[0, 1, -1, 0] = -3.5, 2.5  # one person pixel 3.5 m left, 2.5 m ahead
    points[0, 0, -1, 20], points[0, 1, -1, 20] = 0.5, 4.5  # one sidewalk pixel
    image = group_maps(seg, points, "image")
    names = list(GROUPS)
    assert image.shape == (1, len(GROUPS), h, w) and image.dtype == torch.uint8
    assert (
        image[0, names.index("sidewalk"), :, 4:].all() and not image[0, names.index("sidewalk"), :, :4].any()
    )
    assert image[0, names.index("obstacle"), :, :4].all() and image[0].sum() == h * w
    bev = group_maps(seg, points, "bev", BevProjector(grid="paper", n_classes=N_CLASSES, rows=h, cols=w))
    # person: forward 2.5 m -> row 16 - 1 - 2 = 13, lateral -3.5 -> column floor(12.5) = 12
    # sidewalk: forward 4.5 m -> row 11, lateral 0.5 -> column 16
    assert bev[0, names.index("obstacle"), 13, 12] == 1 and bev[0, names.index("sidewalk"), 11, 16] == 1
    assert bev.sum() == 2


def test_the_reader_counts_and_shapes():
    net = LabelReader(len(GROUPS), n_waypoints=5, control_dim=3, coords=True)
    c_in, convs = len(GROUPS) + 2, 0
    for width in WIDTHS:
        convs += c_in * width * 9 + width + 2 * width  # conv weight + bias, BatchNorm weight + bias
        c_in = width
    head_in = WIDTHS[-1] + 4 + 1 + N_COMMANDS
    head = head_in * HIDDEN + HIDDEN + HIDDEN * HIDDEN + HIDDEN + HIDDEN * 13 + 13
    assert sum(p.numel() for p in net.parameters()) == convs + head
    out = net(
        torch.zeros(2, len(GROUPS), 64, 128), torch.zeros(2, 2, 2), torch.zeros(2, 1), torch.tensor([0, 2])
    )
    assert out["waypoints"].shape == (2, 5, 2) and out["control"].shape == (2, 3)
    blind = LabelReader(0, n_waypoints=5, control_dim=3, coords=True)
    assert not blind.coords and len(blind.encoder) == 0
    assert (
        sum(p.numel() for p in blind.parameters()) == (4 + 1 + N_COMMANDS) * HIDDEN + head - head_in * HIDDEN
    )


def test_the_coordinates_are_x_then_y_in_minus_one_to_one_after_the_map():
    seen = []
    for coords in (False, True):
        net = LabelReader(1, n_waypoints=1, control_dim=1, coords=coords)
        net.encoder[0].register_forward_pre_hook(lambda module, args: seen.append(args[0]))
        net(
            torch.full((2, 1, 4, 8), 7.0),
            torch.zeros(2, 2, 2),
            torch.zeros(2, 1),
            torch.zeros(2, dtype=torch.long),
        )
    plain, with_coords = seen
    assert plain.shape == (2, 1, 4, 8) and with_coords.shape == (2, 3, 4, 8)
    assert (with_coords[:, 0] == 7.0).all()
    assert torch.equal(with_coords[0, 1, 2], torch.linspace(-1.0, 1.0, 8))  # x along a row: left -1, right 1
    assert torch.equal(with_coords[1, 2, :, 5], torch.linspace(-1.0, 1.0, 4))  # y down a column: top -1


def test_a_short_training_learns_a_signal_that_only_the_map_shows():
    # the target's lateral waypoint is where a blob sits in the map; the blind reader cannot know it
    g = torch.Generator().manual_seed(0)
    n, h, w = 400, 8, 16
    cols = torch.randint(0, w, (n,), generator=g)
    maps = torch.zeros(n, 1, h, w, dtype=torch.uint8)
    maps[torch.arange(n), 0, :, cols] = 1
    data = {
        "maps": maps,
        "route_points": torch.zeros(n, 2, 2),
        "speed": torch.zeros(n, 1),
        "command": torch.zeros(n, dtype=torch.long),
        "waypoints": (cols.float() / (w - 1) * 2 - 1).view(n, 1, 1).expand(n, 1, 2).clone(),
        "control": torch.zeros(n, 3),
    }
    seen = score(train_reader(data, coords=True, steps=120, batch=16, lr=3e-3, seed=0), data)
    blind_data = {**data, "maps": torch.zeros(n, 0, 1, 1, dtype=torch.uint8)}
    blind = score(train_reader(blind_data, coords=True, steps=120, batch=16, lr=3e-3, seed=0), blind_data)
    assert blind["test/wp_mae"] > 0.4  # the mean of a uniform [-1, 1] target misses it by 0.5
    assert seen["test/wp_mae"] < 0.5 * blind["test/wp_mae"]


def test_collect_keeps_every_window_and_no_map_for_the_blind_view():
    def batch(b):
        return {
            "seg": torch.full((b, 1, 4, 8), 2, dtype=torch.int64),
            "points": torch.zeros(b, 1, 2, 4, 8),
            "route_points": torch.ones(b, 2, 2),
            "speed": torch.ones(b, 1),
            "command": torch.ones(b, dtype=torch.long),
            "waypoints": torch.ones(b, 5, 2),
            "control": torch.ones(b, 3),
        }

    loader = [batch(3), batch(2)]
    image = collect(loader, "image")
    assert image["maps"].shape == (5, len(GROUPS), 4, 8) and image["waypoints"].shape == (5, 5, 2)
    blind = collect(loader, "none")
    assert blind["maps"].shape == (5, 0, 1, 1) and blind["command"].dtype == torch.long


@pytest.mark.parametrize(
    ("view", "steps", "message"),
    [
        ("bevv", 10, "label reader: view=bevv: expected one of bev, image, none"),
        ("bev", 0, "label reader: steps=0 batch=5: both must be >= 1"),
    ],
)
def test_run_refuses_an_unknown_view_and_an_empty_budget(view, steps, message):
    from seqdeepipc.errors import InputError

    with pytest.raises(InputError, match=re.escape(message)):
        run([], view, False, steps, 5, 1e-3, [0])

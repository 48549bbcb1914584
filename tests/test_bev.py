"""BEV projection: cell formulas of the three grids, aggregation, invalid points, batching, EMA."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from seqdeepipc.nets.bev import BevProjector, ema_fuse

C = 20


def project(grid: str, pts: list[tuple[float, float, int]], **kw) -> torch.Tensor:
    """Project one sample whose pixels are the given (lateral, forward, class) triples (1 x N image)."""
    n = len(pts)
    seg = torch.zeros(1, kw.get("n_classes", C), 1, n)
    points = torch.zeros(1, 2, 1, n)
    for k, (lat, fwd, cls) in enumerate(pts):
        seg[0, cls, 0, k] = 1.0
        points[0, 0, 0, k] = lat
        points[0, 1, 0, k] = fwd
    return BevProjector(grid, **kw)(seg, points)[0]


def cells(bev: torch.Tensor) -> set[tuple[int, int, int]]:
    return {tuple(int(v) for v in idx) for idx in bev.nonzero()}


# ---------------------------------------------------------------- paper grid: floor indexing


def paper_cell(lat: float, fwd: float) -> tuple[int, int] | None:
    """Independent reading of eq. bev_index: x forward in (0, 16], y lateral in [-16, 16], 0.125 m cells."""
    if not (0.0 < fwd <= 16.0 and -16.0 <= lat <= 16.0):
        return None
    i = min(math.floor(fwd / 0.125), 127)
    j = min(math.floor((lat + 16.0) / 0.125), 255)
    return 127 - i, j


@pytest.mark.parametrize(
    "lat, fwd, expected",
    [
        (0.0, 16.0, (0, 128)),  # forward exactly 16 is inside (0, 16]: farthest row
        (0.0, 0.0, None),  # forward 0 is outside (0, 16]
        (0.0, -1.0, None),
        (0.0, 16.01, None),
        (-16.0, 5.0, (127 - 40, 0)),  # lateral -16 -> col 0
        (16.0, 5.0, (127 - 40, 255)),  # closed right edge -> last col
        (16.01, 5.0, None),
        (-16.01, 5.0, None),
        (0.0, 0.1, (127, 128)),  # nearest row is the bottom one
        (0.0, 0.125, (126, 128)),  # floor: cell boundaries belong to the upper cell
        (-0.001, 1.0, (127 - 8, 127)),  # just left of centre
        (3.0, 1.0, (127 - 8, 152)),  # right of the robot is right in the image
        (-3.0, 1.0, (127 - 8, 104)),
    ],
)
def test_paper_grid_cells(lat, fwd, expected):
    assert paper_cell(lat, fwd) == expected  # the hand table agrees with the formula
    bev = project("paper", [(lat, fwd, 3)])
    assert bev.shape == (C, 128, 256)
    got = cells(bev)
    assert got == (set() if expected is None else {(3, *expected)})


# ---------------------------------------------------------------- authors / xr14 grids: rounding


@pytest.mark.parametrize(
    "lat, fwd, expected",
    [
        (0.0, 0.0, (127, 128)),  # NaN->0 in the loader: ego cell, col round(127.5) = 128
        (-8.0, 16.0, (0, 0)),
        (8.0, 16.0, (0, 255)),
        (8.02, 1.0, (119, 255)),  # col 255.32 rounds into the grid; row 119.06
        (8.04, 1.0, None),  # 255.64 -> 256 is out
        (0.0, -0.06, (127, 128)),  # row 127.48 -> 127: slightly behind still counts
        (0.0, -0.07, None),  # row 127.56 -> 128 is out
        (0.0, 8.0, (64, 128)),  # row 63.5 -> 64 (even)
    ],
)
def test_authors_grid_cells(lat, fwd, expected):
    got = cells(project("authors", [(lat, fwd, 5)]))
    assert got == (set() if expected is None else {(5, *expected)})


@pytest.mark.parametrize(
    "lat, col",
    [(-8.0, 0), (-7.0, 0), (-5.0, 2), (-3.0, 2), (-1.0, 4), (1.0, 4), (3.0, 6), (8.0, 8)],
)
def test_authors_rounding_is_half_to_even(lat, col):
    # 9 columns over +-8 m: col = (lat + 8) / 2, so odd lat gives exact .5 ties
    got = cells(project("authors", [(lat, 16.0, 1)], rows=2, cols=9))
    assert got == {(1, 0, col)}


@pytest.mark.parametrize(
    "lat, fwd, expected",
    [
        (0.0, 0.0, (255, 256)),  # 255.5 -> 256
        (-24.0, 24.0, (0, 0)),
        (24.0, 24.0, (0, 511)),
        (0.0, 4.0, (212, 256)),  # 212.5 -> 212 (half up would give 213)
        (0.0, 20.0, (42, 256)),  # 42.5 -> 42
        (0.0, 24.5, None),
        (24.1, 10.0, None),
    ],
)
def test_xr14_grid_cells(lat, fwd, expected):
    bev = project("xr14", [(lat, fwd, 7)])
    assert bev.shape == (C, 256, 512)
    assert cells(bev) == (set() if expected is None else {(7, *expected)})


def reference_cells(grid, lat, fwd, label, rows, cols, fwd_m, lat_m):
    """Per-point numpy reference (float64, np.round = half to even)."""
    out = set()
    for x, z, c in zip(lat.tolist(), fwd.tolist(), label.tolist()):
        if not (np.isfinite(x) and np.isfinite(z)):
            continue
        if grid == "paper":
            if not (0 < z <= fwd_m and -lat_m <= x <= lat_m):
                continue
            i = min(math.floor(z / (fwd_m / rows)), rows - 1)
            j = min(math.floor((x + lat_m) / (2 * lat_m / cols)), cols - 1)
            r = rows - 1 - i
        else:
            j = int(np.round((x + lat_m) * (cols - 1) / (2 * lat_m)))
            r = int(np.round(z * (1 - rows) / fwd_m + (rows - 1)))
            if not (0 <= j <= cols - 1 and 0 <= r <= rows - 1):
                continue
        out.add((c, r, j))
    return out


@pytest.mark.parametrize(
    "grid, rows, cols, fwd_m, lat_m",
    [("paper", 128, 256, 16.0, 16.0), ("authors", 128, 256, 16.0, 8.0), ("xr14", 256, 512, 24.0, 24.0)],
)
def test_random_points_match_per_point_reference(grid, rows, cols, fwd_m, lat_m):
    g = torch.Generator().manual_seed(0)
    n = 4000
    # a 1/64 m lattice keeps every formula exact in float32, so ties are real ties in both computations
    lat = torch.randint(-64 * 30, 64 * 30, (n,), generator=g).float() / 64
    fwd = torch.randint(-64 * 2, 64 * 30, (n,), generator=g).float() / 64
    lat[::97] = float("nan")
    fwd[::89] = float("inf")
    label = torch.randint(0, C, (n,), generator=g)
    seg = torch.nn.functional.one_hot(label, C).T.reshape(1, C, 40, 100).float()
    points = torch.stack([lat, fwd]).reshape(1, 2, 40, 100)
    bev = BevProjector(grid)(seg, points)[0]
    expected = reference_cells(grid, lat.numpy(), fwd.numpy(), label.numpy(), rows, cols, fwd_m, lat_m)
    assert len(expected) > 500
    assert cells(bev) == expected
    assert bev.sum().item() == len(expected)


# ---------------------------------------------------------------- aggregation and invalid points


@pytest.mark.parametrize("grid", ["paper", "authors", "xr14"])
def test_several_classes_in_one_cell(grid):
    bev = project(grid, [(1.0, 5.0, 2), (1.0, 5.0, 9), (1.0, 5.0, 9), (1.0, 5.0, 0)])
    got = cells(bev)
    assert {c for c, _, _ in got} == {0, 2, 9}
    assert len({(r, j) for _, r, j in got}) == 1
    assert bev.max().item() == 1.0  # occupancy, not counts


@pytest.mark.parametrize("grid", ["paper", "authors", "xr14"])
def test_non_finite_points_are_dropped(grid):
    bad = [float("nan"), float("inf"), float("-inf")]
    pts = [(v, 5.0, 4) for v in bad] + [(1.0, v, 4) for v in bad]
    assert project(grid, pts).sum().item() == 0.0
    assert cells(project(grid, pts + [(1.0, 5.0, 6)])) == cells(project(grid, [(1.0, 5.0, 6)]))


@pytest.mark.parametrize("grid", ["paper", "authors"])
def test_batch_independence(grid):
    g = torch.Generator().manual_seed(1)
    seg = torch.rand(3, C, 6, 10, generator=g)
    points = torch.rand(3, 2, 6, 10, generator=g) * 10 - torch.tensor([5.0, 0.0]).view(1, 2, 1, 1)
    points[1] = float("nan")  # sample 1 has no valid point: nothing may land there
    proj = BevProjector(grid)
    bev = proj(seg, points)
    assert bev[1].sum().item() == 0.0
    for b in range(3):
        assert torch.equal(bev[b], proj(seg[b : b + 1], points[b : b + 1])[0])
    assert bev[0].sum().item() > 0 and bev[2].sum().item() > 0


def test_dtype_shape_and_no_grad():
    seg = torch.rand(2, C, 4, 8, requires_grad=True)
    points = torch.rand(2, 2, 4, 8) * 5
    bev = BevProjector()(seg, points)
    assert bev.shape == (2, C, 128, 256)
    assert bev.dtype == torch.float32
    assert not bev.requires_grad
    assert BevProjector()(seg.detach().double(), points).dtype == torch.float64
    small = BevProjector("paper", n_classes=3, rows=4, cols=8, forward_m=2.0, lateral_m=2.0)
    assert small(torch.rand(1, 3, 2, 2), torch.ones(1, 2, 2, 2)).shape == (1, 3, 4, 8)


def test_presets():
    a, x, p = BevProjector("authors"), BevProjector("xr14"), BevProjector()
    assert (a.rows, a.cols, a.forward_m, a.lateral_m) == (128, 256, 16.0, 8.0)
    assert (x.rows, x.cols, x.forward_m, x.lateral_m) == (256, 512, 24.0, 24.0)
    assert (p.rows, p.cols, p.forward_m, p.lateral_m) == (128, 256, 16.0, 16.0)


@pytest.mark.parametrize("grid", ["paper", "authors", "xr14"])
def test_scripted_equals_eager(grid):
    g = torch.Generator().manual_seed(2)
    seg = torch.rand(2, C, 16, 24, generator=g)
    points = torch.randn(2, 2, 16, 24, generator=g) * 8
    points[0, 0, 3, 4] = float("nan")
    eager = BevProjector(grid)
    scripted = torch.jit.script(eager)
    assert torch.equal(scripted(seg, points), eager(seg, points))


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="grid must be one of"):
        BevProjector("bogus")
    proj = BevProjector()
    with pytest.raises(ValueError, match="seg has 5 channels, expected n_classes=20"):
        proj(torch.rand(1, 5, 2, 2), torch.rand(1, 2, 2, 2))
    with pytest.raises(ValueError, match=r"points must be B x 2 x H x W = \[1, 2, 2, 2\]"):
        proj(torch.rand(1, C, 2, 2), torch.rand(1, 3, 2, 2))
    with pytest.raises(ValueError, match="seg must be B x C x H x W"):
        proj(torch.rand(C, 2, 2), torch.rand(1, 2, 2, 2))


# ---------------------------------------------------------------- EMA fusion


def test_ema_fuse_by_hand():
    m1, m2, m3 = 1.0, 0.0, 1.0
    frames = torch.tensor([m1, m2, m3]).view(1, 3, 1, 1, 1).expand(2, 3, 2, 3, 4).contiguous()
    a = 0.25
    assert torch.allclose(ema_fuse(frames[:, :1], a), torch.full((2, 2, 3, 4), m1))
    assert torch.allclose(ema_fuse(frames[:, :2], a), torch.full((2, 2, 3, 4), a * m2 + (1 - a) * m1))
    k3 = a * m3 + (1 - a) * (a * m2 + (1 - a) * m1)  # 0.25 + 0.75 * 0.75 = 0.8125
    assert k3 == pytest.approx(0.8125)
    assert torch.allclose(ema_fuse(frames, a), torch.full((2, 2, 3, 4), k3))
    assert torch.equal(ema_fuse(frames, 1.0), frames[:, -1])  # alpha 1: current frame only
    scripted = torch.jit.script(ema_fuse)
    assert torch.equal(scripted(frames, a), ema_fuse(frames, a))


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.5])
def test_ema_fuse_rejects_alpha_outside_unit_interval(alpha):
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\]"):
        ema_fuse(torch.zeros(1, 2, 1, 1, 1), alpha)

"""Window sampling (authors' bounds), targets of windows and the index cache."""

from __future__ import annotations

import json
import math
import os
import warnings

import numpy as np
import pytest

from helpers import fake_data
from helpers.fake_data import LON0, north
from seqdeepipc.data import layout
from seqdeepipc.data.route import Route
from seqdeepipc.data.windows import (
    CACHE_DIR_NAME,
    SkippedRouteWarning,
    WindowDataset,
    WindowParams,
    build_index,
    load_index,
    window_starts,
)
from seqdeepipc.navigation import geo


# ---------------------------------------------------------------------------------------------
# indices, hand-computed from the authors' loop range(5, N - (K-1)*3 - 5*5)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "k, n, expected",
    [
        (1, 30, []),
        (1, 31, [5]),
        (1, 35, [5, 6, 7, 8, 9]),
        (2, 33, []),
        (2, 34, [5]),
        (2, 40, [5, 6, 7, 8, 9, 10, 11]),
        (3, 36, []),
        (3, 37, [5]),
        (3, 40, [5, 6, 7, 8]),
        (3, 10, []),
    ],
)
def test_window_starts_match_hand_computed_authors_bounds(k, n, expected):
    assert list(window_starts(n, seq_len=k)) == expected
    assert list(WindowParams(seq_len=k).starts(n)) == expected


def test_last_window_uses_the_last_frame_exactly():
    p = WindowParams(seq_len=3)
    last = p.starts(37)[-1]
    assert p.input_frames(last) == [5, 8, 11]
    assert p.current_frame(last) == 11
    assert p.waypoint_frames(last) == [16, 21, 26, 31, 36]  # 36 = N - 1: the exclusive bound wastes nothing
    assert p.min_frames == 37


def test_small_gaps_indices(small_params):
    # range(1, 8 - (3-1)*1 - 2*1) = range(1, 4)
    p = small_params(seq_len=3)
    assert list(p.starts(8)) == [1, 2, 3]
    assert p.input_frames(3) == [3, 4, 5] and p.waypoint_frames(3) == [6, 7]


@pytest.mark.parametrize("k, expected", [(1, [5, 6, 7, 8, 9]), (2, [5, 6]), (3, [])])
def test_dataset_windows_of_a_route(root, write_route, k, expected):
    write_route("train", "r0", 35)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkippedRouteWarning)
        ds = WindowDataset(root, "train", WindowParams(seq_len=k), input_size=(2, 4))
    assert ds.index.start.tolist() == expected
    assert ds.index.current.tolist() == [s + (k - 1) * 3 for s in expected]


def test_windows_never_cross_routes(root, write_route, small_params):
    write_route("train", "a", 6)  # range(1, 6 - 2 - 2) = [1]
    write_route("train", "b", 7)  # [1, 2]
    ds = WindowDataset(root, "train", small_params(seq_len=3), input_size=(2, 4))
    assert [(ds.index.routes[r], s) for r, s in zip(ds.index.route, ds.index.start)] == [
        ("a", 1),
        ("b", 1),
        ("b", 2),
    ]
    for i in range(len(ds)):
        r = ds.index.routes[ds.index.route[i]]
        last = ds.params.waypoint_frames(int(ds.index.start[i]))[-1]
        assert last < len(ds.index.stems[ds.index.routes.index(r)])


@pytest.mark.parametrize("bad", [dict(seq_len=0), dict(seq_gap=-1), dict(wp_gap=1.5), dict(speed_unit="kmh")])
def test_window_params_refuse_bad_values(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        WindowParams(**bad)


# ---------------------------------------------------------------------------------------------
# targets
# ---------------------------------------------------------------------------------------------
def test_waypoints_on_a_straight_path(root, write_route):
    write_route("train", "r0", 31)  # x = i metres forward, yaw 0
    ds = WindowDataset(root, "train", WindowParams(seq_len=1), input_size=(2, 4))
    np.testing.assert_allclose(
        ds.index.waypoints[0], [[0, 5], [0, 10], [0, 15], [0, 20], [0, 25]], atol=1e-12
    )


@pytest.mark.parametrize(
    "yaw, future, expected",
    [
        # facing odometry +y (yaw pi/2): odometry +y is forward, odometry +x is to the right
        (math.pi / 2, [(2.0, 4.0), (3.0, 5.0)], [(0.0, 1.0), (1.0, 2.0)]),
        # facing 45 deg: (1, 1) straight ahead, (1, -1) to the right, both sqrt(2) away
        (math.pi / 4, [(3.0, 4.0), (3.0, 2.0)], [(0.0, math.sqrt(2)), (math.sqrt(2), 0.0)]),
        # facing backwards (yaw pi): odometry -x is forward, odometry +y (left at start) is right
        (math.pi, [(1.0, 3.0), (2.0, 4.0)], [(0.0, 1.0), (1.0, 0.0)]),
    ],
)
def test_waypoints_of_a_turning_path(root, write_route, small_params, yaw, future, expected):
    # K=1 with the small gaps and 4 frames: one window, current frame 1, waypoints at frames 2, 3.
    positions = np.array([[0.0, 0.0, 0.0], [2.0, 3.0, 0.0], [*future[0], 0.0], [*future[1], 0.0]])
    yaws = np.array([0.0, yaw, yaw, yaw])
    write_route("train", "r0", 4, positions=positions, yaws=yaws)
    ds = WindowDataset(root, "train", small_params(seq_len=1), input_size=(2, 4))
    assert ds.index.current.tolist() == [1]
    np.testing.assert_allclose(ds.index.waypoints[0], expected, atol=1e-9)


def _east_lon(metres: float, lat: float = fake_data.LAT0) -> float:
    _, c_e = geo.wgs84_radii(lat)
    return LON0 + metres / (c_e * math.cos(math.radians(lat)) * math.pi / 180.0)


def _rp_route(write_route, n=12, **kw):
    # A on the path 4.5 m ahead, B 8 m ahead and 1.5 m right, goal 20 m ahead and 3 m left.
    lats = [north(4.5), north(8.0), north(20.0)]
    lons = [LON0, _east_lon(1.5), _east_lon(-3.0)]
    return write_route("train", "r0", n, rp_lats=lats, rp_lons=lons, **kw)


@pytest.mark.parametrize("priority, conflict_cmd", [("left_first", 1), ("right_first", 2)])
def test_route_points_pop_statefully_and_commands(root, write_route, small_params, priority, conflict_cmd):
    _rp_route(write_route)
    ds = WindowDataset(root, "train", small_params(seq_len=1, command_priority=priority), input_size=(2, 4))
    ix = ds.index
    assert ix.current.tolist() == list(range(1, 10))
    for w, c in enumerate(ix.current):
        if c < 4:  # rp1 = A straight ahead, rp2 = B (x = 1.5 < tau2 = 2): straight
            expected, cmd = [[0.0, 4.5 - c], [1.5, 8.0 - c]], 0
        else:  # A popped at frame 4 (0.5 m < rp_close); B passes 1.5 m to the right and is never popped
            expected, cmd = [[1.5, 8.0 - c], [-3.0, 20.0 - c]], conflict_cmd
        np.testing.assert_allclose(ix.route_points[w], expected, atol=2e-3)
        assert ix.command[w] == cmd, (c, ix.route_points[w])


def test_route_tracker_start_switch(root, write_route, small_params):
    # A only 0.5 m ahead of the start: popped at frame 0 when the tracker sees every frame; the
    # authors' tracker starts at the first window's current frame (bearing_gap = 3) and never pops it.
    lats, lons = [north(0.5), north(8.0), north(20.0)], [LON0, LON0, LON0]
    write_route("train", "r0", 12, rp_lats=lats, rp_lons=lons)
    kw = dict(seq_len=1, bearing_gap=3)
    online = WindowDataset(root, "train", small_params(**kw, rp_track_from="route_start"), input_size=(2, 4))
    authors = WindowDataset(
        root, "train", small_params(**kw, rp_track_from="first_window"), input_size=(2, 4)
    )
    assert online.index.current[0] == authors.index.current[0] == 3
    np.testing.assert_allclose(online.index.route_points[0], [[0, 5.0], [0, 17.0]], atol=2e-3)
    np.testing.assert_allclose(authors.index.route_points[0], [[0, -2.5], [0, 5.0]], atol=2e-3)


@pytest.mark.parametrize("unit, expected", [("mps", 1.0), ("authors_kmh_x25", 90.0)])
def test_speed_switch(root, write_route, unit, expected):
    # 1 m per frame at 1 Hz over 5 frames: 1 m/s; the authors': 5 m * 1 Hz * 5 * 3.6 = 90 (25 x 3.6 km/h)
    write_route("train", "r0", 31)
    ds = WindowDataset(root, "train", WindowParams(seq_len=1, speed_unit=unit), input_size=(2, 4))
    np.testing.assert_allclose(ds.index.speed, expected, rtol=1e-5)
    np.testing.assert_allclose(ds.index.bearing, 0.0, atol=1e-9)  # walking north


def test_frame_rate_scales_speed(root, write_route):
    write_route("train", "r0", 31)
    ds = WindowDataset(root, "train", WindowParams(seq_len=1, frame_rate_hz=4.0), input_size=(2, 4))
    np.testing.assert_allclose(ds.index.speed, 4.0, rtol=1e-5)


def test_bearing_hold_switch_when_standing(root, write_route, small_params):
    # walk east 1 m per frame for frames 0..5, then stand still
    n = 10
    lat = np.full(n, fake_data.LAT0)
    lon = np.array([_east_lon(min(i, 5)) for i in range(n)])
    write_route("train", "r0", n, latlon=np.stack([lat, lon], axis=1))
    route = Route.load(layout.split_dir(root, "train") / "r0")
    held = route.bearing(gap=1, hold=True)
    raw = route.bearing(gap=1, hold=False)
    np.testing.assert_allclose(held[1:], math.pi / 2, atol=1e-6)  # east, kept while standing
    np.testing.assert_allclose(raw[1:6], math.pi / 2, atol=1e-6)
    np.testing.assert_allclose(raw[6:], 0.0, atol=1e-12)  # the authors' atan2(0, 0): north


def test_control_is_the_current_frame(root, write_route):
    write_route("train", "r0", 31)
    ds = WindowDataset(root, "train", WindowParams(seq_len=1), input_size=(2, 4), control_dim=4)
    np.testing.assert_allclose(ds.index.control[0], [0.05, 0.5, -0.05, 0.0])


# ---------------------------------------------------------------------------------------------
# too short routes
# ---------------------------------------------------------------------------------------------
def test_too_short_route_is_a_counted_skip(root, write_route):
    write_route("train", "long", 37)
    write_route("train", "short", 20)
    with pytest.warns(SkippedRouteWarning, match=r"train/short: 20 frames, fewer than the 37"):
        ds = WindowDataset(root, "train", WindowParams(seq_len=3), input_size=(2, 4))
    assert len(ds) == 1
    assert ds.skipped == [("short", 20)]
    with pytest.warns(SkippedRouteWarning, match="train/short"):  # also reported on a cache hit
        again = WindowDataset(root, "train", WindowParams(seq_len=3), input_size=(2, 4))
    assert again.cache_hit and again.skipped == [("short", 20)]


# ---------------------------------------------------------------------------------------------
# cache
# ---------------------------------------------------------------------------------------------
def test_cache_is_json_and_rebuilds_when_files_change(root, write_route, small_params):
    route_dir = write_route("train", "r0", 8)
    p = small_params(seq_len=3)
    index, hit = load_index(root, "train", p)
    assert not hit and index.start.tolist() == [1, 2, 3]
    files = list((root / CACHE_DIR_NAME).glob("train-*.json"))
    assert len(files) == 1
    data = json.loads(files[0].read_text())  # plain JSON, no pickle
    assert data["index"]["start"] == [1, 2, 3] and data["params"]["seq_len"] == 3

    index, hit = load_index(root, "train", p)
    assert hit and index.start.tolist() == [1, 2, 3]

    # touching a meta file (new mtime, same content) rebuilds
    meta = layout.meta_file(route_dir, "00004")
    st = meta.stat()
    os.utime(meta, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    index, hit = load_index(root, "train", p)
    assert not hit
    assert load_index(root, "train", p)[1]

    # adding a frame rebuilds and gives one more window
    fake_data.write_route(root, "train", "r0", 9)
    index, hit = load_index(root, "train", p)
    assert not hit and index.start.tolist() == [1, 2, 3, 4]

    # touching a camera file rebuilds too
    png = layout.rgb_file(route_dir, "00002")
    st = png.stat()
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns + 7_000_000_000))
    assert not load_index(root, "train", p)[1]


def test_cache_is_keyed_by_params_and_matches_a_fresh_build(root, write_route, small_params):
    write_route("train", "r0", 9)
    a, _ = load_index(root, "train", small_params(seq_len=2))
    b, _ = load_index(root, "train", small_params(seq_len=3))
    assert a.start.tolist() == [1, 2, 3, 4, 5] and b.start.tolist() == [1, 2, 3, 4]
    assert len(list((root / CACHE_DIR_NAME).glob("train-*.json"))) == 2
    cached, hit = load_index(root, "train", small_params(seq_len=3))
    fresh = build_index([Route.load(layout.split_dir(root, "train") / "r0")], small_params(seq_len=3))
    assert hit
    for name in ("waypoints", "route_points", "speed", "command", "control", "bearing", "lat", "lon"):
        np.testing.assert_array_equal(getattr(cached, name), getattr(fresh, name))  # exact float round trip


def test_corrupt_cache_file_is_rebuilt(root, write_route, small_params):
    write_route("train", "r0", 8)
    load_index(root, "train", small_params())
    (path,) = (root / CACHE_DIR_NAME).glob("train-*.json")
    path.write_text("{not json")
    index, hit = load_index(root, "train", small_params())
    assert not hit and len(index) == 3
    assert json.loads(path.read_text())["version"] == 1


def test_no_cache_writes_nothing(root, write_route, small_params):
    write_route("train", "r0", 8)
    ds = WindowDataset(root, "train", small_params(), input_size=(2, 4), cache=False)
    assert len(ds) == 3 and not (root / CACHE_DIR_NAME).exists()

"""Tests for seqdeepipc.navigation.geo against closed-form cases derived by hand."""

import math

import numpy as np
import pytest

from seqdeepipc.navigation import geo

DEG = math.pi / 180.0
LAT0, LON0 = 34.70, 137.41  # Toyohashi campus (docs/frames.md#gnss-latitude-and-longitude)


# --------------------------------------------------------------------------------------- bearing


@pytest.mark.parametrize(
    ("lat2", "lon2", "expected"),
    [(1.0, 0.0, 0.0), (0.0, 1.0, math.pi / 2), (-1.0, 0.0, math.pi), (0.0, -1.0, -math.pi / 2)],
)
def test_bearing_cardinal_directions(lat2, lon2, expected):
    assert geo.bearing(0.0, 0.0, lat2, lon2) == pytest.approx(expected, abs=1e-15)


def test_bearing_hand_derived_pairs():
    # (0,0) -> (1,1): east = sin1 cos1, north = sin1 -> atan(cos 1 deg).
    assert geo.bearing(0.0, 0.0, 1.0, 1.0) == pytest.approx(math.atan(math.cos(DEG)), abs=1e-14)
    # (45,0) -> (45,90): east = cos45, north = cos45 sin45 = 1/2 -> atan(sqrt 2) = 54.7356 deg.
    assert geo.bearing(45.0, 0.0, 45.0, 90.0) == pytest.approx(math.atan(math.sqrt(2.0)), abs=1e-14)
    # Along the equator east and back west; along a meridian north from the south.
    assert geo.bearing(0.0, 10.0, 0.0, 10.5) == pytest.approx(math.pi / 2, abs=1e-15)
    assert geo.bearing(-30.0, 5.0, -29.0, 5.0) == pytest.approx(0.0, abs=1e-15)


def test_bearing_matches_textbook_formula():
    rng = np.random.default_rng(0)
    lat1, lat2 = rng.uniform(-80, 80, 50), rng.uniform(-80, 80, 50)
    lon1, lon2 = rng.uniform(-180, 180, 50), rng.uniform(-180, 180, 50)
    p1, p2, dl = np.radians(lat1), np.radians(lat2), np.radians(lon2 - lon1)
    textbook = np.arctan2(
        np.sin(dl) * np.cos(p2), np.cos(p1) * np.sin(p2) - np.sin(p1) * np.cos(p2) * np.cos(dl)
    )
    np.testing.assert_allclose(geo.bearing(lat1, lon1, lat2, lon2), textbook, atol=1e-12)


def test_bearing_short_baseline_equals_spherical_local_azimuth():
    # 1 cm apart at the campus: first order, atan2(cos(phi) dlon, dlat).
    dlat, dlon = 0.6e-7, 0.8e-7
    expected = math.atan2(math.cos(LAT0 * DEG) * dlon, dlat)
    assert geo.bearing(LAT0, LON0, LAT0 + dlat, LON0 + dlon) == pytest.approx(expected, abs=1e-7)


def test_bearing_range_and_minus_zero():
    # sin(-0.0) = -0.0 would give atan2(-0., -y) = -pi; due south must come back as +pi.
    assert geo.bearing(1.0, 0.0, 0.0, -0.0) == math.pi
    b = geo.bearing(0.0, 0.0, np.linspace(-1, 1, 11), np.array([-1, 1] * 5 + [0.0]))
    assert np.all((b > -math.pi) & (b <= math.pi))


def test_bearing_identical_fixes_is_zero():
    assert geo.bearing(LAT0, LON0, LAT0, LON0) == 0.0


def test_bearing_antimeridian_is_east():
    assert geo.bearing(0.0, 179.9999, 0.0, -179.9999) == pytest.approx(math.pi / 2, abs=1e-12)
    assert geo.bearing(0.0, -179.9999, 0.0, 179.9999) == pytest.approx(-math.pi / 2, abs=1e-12)


def test_bearing_scalars_and_arrays_agree():
    lat2, lon2 = np.array([35.0, 34.0, 34.7]), np.array([137.41, 137.0, 138.0])
    vec = geo.bearing(LAT0, LON0, lat2, lon2)
    assert vec.shape == (3,)
    scal = [geo.bearing(LAT0, LON0, float(a), float(b)) for a, b in zip(lat2, lon2)]
    assert all(isinstance(s, float) for s in scal)
    np.testing.assert_array_equal(vec, scal)


def test_authors_bearing_is_negated_azimuth():
    assert geo.authors_bearing(0.0, 0.0, 0.0, 1.0) == pytest.approx(-math.pi / 2)
    assert geo.authors_bearing(0.0, 0.0, -1.0, 0.0) == pytest.approx(math.pi)  # -pi wrapped to +pi
    assert geo.authors_bearing(0.0, 0.0, 1.0, -1.0) == pytest.approx(-geo.bearing(0.0, 0.0, 1.0, -1.0))


def test_wrap_angle():
    np.testing.assert_allclose(
        geo.wrap_angle([-math.pi, math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 0.1]),
        [math.pi, math.pi, -math.pi / 2, math.pi / 2, 0.1],
    )


# --------------------------------------------------------------------------------------- metres


def test_wgs84_radii_textbook_values():
    c_m, c_e = geo.wgs84_radii(0.0)
    assert c_m == pytest.approx(6335439.327, abs=1e-3)
    assert c_e == pytest.approx(6378137.0, abs=1e-6)
    c_m, c_e = geo.wgs84_radii(45.0)
    assert c_m == pytest.approx(6367381.816, abs=1e-3)
    assert c_e == pytest.approx(6388838.290, abs=1e-3)
    c_m90, c_e90 = geo.wgs84_radii(90.0)
    assert c_m90 == pytest.approx(c_e90)  # polar radius of curvature a^2 / b
    assert c_e90 == pytest.approx(6399593.626, abs=1e-3)


def test_enu_offset_wgs84_and_authors():
    east, north = geo.enu_offset(LAT0 + 1e-4, LON0 + 1e-4, LAT0, LON0, "wgs84")
    c_m, c_e = geo.wgs84_radii(LAT0)
    # rel 1e-9: (LAT0 + 1e-4) - LAT0 is 1e-4 only to about 1e-11 relative in float64
    assert north == pytest.approx(c_m * 1e-4 * DEG, rel=1e-9)
    assert east == pytest.approx(c_e * math.cos(LAT0 * DEG) * 1e-4 * DEG, rel=1e-9)
    east_a, north_a = geo.enu_offset(LAT0 + 1e-4, LON0 + 1e-4, LAT0, LON0, "authors")
    assert north_a == pytest.approx(1e-4 * 40008000 / 360, rel=1e-9)
    assert east_a == pytest.approx(1e-4 * 40075000 * math.cos(LAT0 * DEG) / 360, rel=1e-9)
    # The constants differ by the expected tiny amount: at 34.7 deg the authors' metre per
    # degree of latitude is 0.18 % long and of longitude 0.11 % short (1.8 mm / 1.1 mm per metre).
    assert north_a / north - 1 == pytest.approx(40008000 / (2 * math.pi) / c_m - 1, rel=1e-6)
    assert east_a / east - 1 == pytest.approx(40075000 / (2 * math.pi) / c_e - 1, rel=1e-6)
    assert 1.7e-3 < north_a / north - 1 < 1.9e-3
    assert -1.2e-3 < east_a / east - 1 < -1.0e-3


def test_enu_offset_wraps_antimeridian():
    east, north = geo.enu_offset(0.0, -179.9999, 0.0, 179.9999)
    assert east == pytest.approx(6378137.0 * 2e-4 * DEG, rel=1e-9)
    assert north == 0.0


@pytest.mark.parametrize("convention", ["paper", "authors"])
@pytest.mark.parametrize("constants", ["wgs84", "authors"])
def test_to_local_ahead_right_left_behind(constants, convention):
    d = 10.0
    # Points d metres north / east / south / west of the robot.
    c_m, c_e = geo.wgs84_radii(LAT0) if constants == "wgs84" else (40008000 / (2 * math.pi), None)
    dlat = math.degrees(d / c_m)
    if constants == "wgs84":
        dlon = math.degrees(d / (c_e * math.cos(LAT0 * DEG)))
    else:
        dlon = d * 360 / (40075000 * math.cos(LAT0 * DEG))
    n, e, s, w = (LAT0 + dlat, LON0), (LAT0, LON0 + dlon), (LAT0 - dlat, LON0), (LAT0, LON0 - dlon)
    ahead, right, behind, left = (0, d), (d, 0), (0, -d), (-d, 0)
    # heading (clockwise azimuth) -> which compass point lies ahead/right/behind/left
    cases = {0.0: (n, e, s, w), 90.0: (e, s, w, n), 180.0: (s, w, n, e), -90.0: (w, n, e, s)}
    for heading, pts in cases.items():
        b = geo.to_convention(math.radians(heading), convention)
        for (la, lo), exp in zip(pts, (ahead, right, behind, left)):
            x, y = geo.to_local(la, lo, LAT0, LON0, b, constants, convention)
            # 1e-8 m: a longitude near 137 deg is stored to about 3e-9 m in float64
            assert (x, y) == pytest.approx(exp, abs=1e-8), (heading, exp)


def test_both_rotations_agree_given_matching_convention():
    rng = np.random.default_rng(1)
    lat, lon = LAT0 + rng.normal(0, 3e-4, 40), LON0 + rng.normal(0, 3e-4, 40)
    beta = rng.uniform(-math.pi, math.pi, 40)
    xp, yp = geo.to_local(lat, lon, LAT0, LON0, beta, "authors", "paper")
    xa, ya = geo.to_local(lat, lon, LAT0, LON0, -beta, "authors", "authors")
    np.testing.assert_allclose(xp, xa, atol=1e-9)
    np.testing.assert_allclose(yp, ya, atol=1e-9)
    # The paper's matrix with the authors' CCW angle would mirror the heading: not the same.
    xw, _ = geo.to_local(lat, lon, LAT0, LON0, -beta, "authors", "paper")
    assert np.abs(xw - xp).max() > 1.0


def test_to_local_wgs84_vs_authors_constants_differ_slightly():
    x1, y1 = geo.to_local(LAT0 + 1e-3, LON0 + 1e-3, LAT0, LON0, 0.3, "wgs84")
    x2, y2 = geo.to_local(LAT0 + 1e-3, LON0 + 1e-3, LAT0, LON0, 0.3, "authors")
    r1, r2 = math.hypot(x1, y1), math.hypot(x2, y2)
    assert 140 < r1 < 160
    assert 1e-4 < abs(r2 / r1 - 1) < 2e-3


@pytest.mark.parametrize("convention", ["paper", "authors"])
@pytest.mark.parametrize("constants", ["wgs84", "authors"])
def test_from_local_round_trip(constants, convention):
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-50, 50, 30), rng.uniform(-50, 50, 30)
    b = rng.uniform(-math.pi, math.pi, 30)
    lat, lon = geo.from_local(x, y, LAT0, LON0, b, constants, convention)
    x2, y2 = geo.to_local(lat, lon, LAT0, LON0, b, constants, convention)
    np.testing.assert_allclose(x2, x, atol=1e-8)
    np.testing.assert_allclose(y2, y, atol=1e-8)


def test_from_local_across_antimeridian():
    lat, lon = geo.from_local(20.0, 0.0, 0.0, 179.9999, 0.0)  # 20 m east of 179.9999 E
    assert -180 < lon < -179.999
    x, y = geo.to_local(lat, lon, 0.0, 179.9999, 0.0)
    assert (x, y) == pytest.approx((20.0, 0.0), abs=1e-8)


def test_bad_switch_values_are_named():
    with pytest.raises(ValueError, match="constants must be one of"):
        geo.enu_offset(0, 0, 0, 0, "grs80")
    with pytest.raises(ValueError, match="convention must be one of"):
        geo.to_local(0, 0, 0, 0, 0, "wgs84", "ccw")


# --------------------------------------------------------------------------------------- series


def _walk(headings_deg, step_m, lat=LAT0, lon=LON0):
    """Fixes of a walk: one step of step_m metres per frame along the given azimuths."""
    lats, lons = [lat], [lon]
    for h in headings_deg:
        la, lo = geo.from_local(0.0, step_m, lats[-1], lons[-1], math.radians(h))
        lats.append(float(la))
        lons.append(float(lo))
    return np.array(lats), np.array(lons)


def test_bearing_series_straight_walk_and_leading_frames():
    lats, lons = _walk([90.0] * 8, 1.0)  # 9 fixes heading east
    out = geo.bearing_series(lats, lons, gap=5)
    assert out.shape == (9,)
    np.testing.assert_allclose(out, math.pi / 2, atol=1e-4)  # frames 0..4 take frame 5's value
    assert out[0] == out[5]


def test_bearing_series_holds_through_stationary_frames():
    lats, lons = _walk([0.0, 0.0, 90.0, 90.0], 2.0)
    # stand still for three frames at the end
    lats, lons = np.append(lats, [lats[-1]] * 3), np.append(lons, [lons[-1]] * 3)
    out = geo.bearing_series(lats, lons, gap=1)
    assert not np.isnan(out).any()
    np.testing.assert_allclose(out[:3], 0.0, atol=1e-6)
    np.testing.assert_allclose(out[3:], math.pi / 2, atol=1e-6)  # stationary frames hold east
    valid = geo.bearing_validity(lats, lons, gap=1)
    np.testing.assert_array_equal(valid, [False, True, True, True, True, False, False, False])


def test_bearing_series_min_baseline_and_fallback():
    lats, lons = _walk([0.0, 0.0, 180.0, 0.0], 0.05)  # 5 cm steps
    out = geo.bearing_series(lats, lons, gap=1, min_baseline_m=0.1, fallback=0.7)
    np.testing.assert_array_equal(out, 0.7)
    out = geo.bearing_series(lats, lons, gap=1, min_baseline_m=0.01)
    np.testing.assert_allclose(out, [0, 0, 0, math.pi, 0], atol=1e-5)
    # too few fixes for any bearing -> fallback everywhere
    np.testing.assert_array_equal(geo.bearing_series(lats[:3], lons[:3], gap=5, fallback=-1.0), -1.0)


def test_bearing_series_authors_convention_gives_same_local_points():
    lats, lons = _walk([30.0] * 6 + [120.0] * 6, 1.0)
    b_paper = geo.bearing_series(lats, lons, gap=2, convention="paper")
    b_auth = geo.bearing_series(lats, lons, gap=2, convention="authors")
    np.testing.assert_allclose(geo.wrap_angle(b_paper + b_auth), 0.0, atol=1e-12)
    target = (LAT0 + 1e-4, LON0 + 2e-4)
    xp, yp = geo.to_local(*target, lats, lons, b_paper, "wgs84", "paper")
    xa, ya = geo.to_local(*target, lats, lons, b_auth, "wgs84", "authors")
    np.testing.assert_allclose(xp, xa, atol=1e-9)
    np.testing.assert_allclose(yp, ya, atol=1e-9)


def test_series_input_errors():
    with pytest.raises(ValueError, match="gap must be an integer >= 1"):
        geo.bearing_series([0, 1], [0, 1], gap=0)
    with pytest.raises(ValueError, match="equal length"):
        geo.bearing_series([0, 1, 2], [0, 1], gap=1)
    with pytest.raises(ValueError, match="need more than gap=5 fixes, got 3"):
        geo.speed_from_fixes([0, 0, 0], [0, 0, 0], gap=5)


def test_speed_from_fixes_both_units():
    lats, lons = _walk([0.0] * 9, 1.0)  # 1 m per frame north, 10 fixes
    v = geo.speed_from_fixes(lats, lons, gap=5, frame_rate_hz=1.0, unit="mps")
    # rtol 1e-7: the walk was built from 1 m steps, each with the radii at its own latitude
    np.testing.assert_allclose(v, 1.0, rtol=1e-7)
    assert np.all(v[:5] == v[5])  # frames < gap copy frame 5
    np.testing.assert_allclose(geo.speed_from_fixes(lats, lons, 5, 1.0, unit="kmh"), 3.6, rtol=1e-7)
    v_auth = geo.speed_from_fixes(lats, lons, gap=5, frame_rate_hz=1.0, unit="authors_kmh_x25")
    np.testing.assert_allclose(v_auth, 5.0 * 1.0 * 5 * 3.6, rtol=1e-7)  # 90 = 25 x 3.6 km/h
    np.testing.assert_allclose(v_auth / (v * 3.6), 25.0, rtol=1e-12)
    # at 4 Hz, 1 m per frame over a gap of 2 frames: 4 m/s; authors: 2 m * 4 * 2 * 3.6
    v4 = geo.speed_from_fixes(lats, lons, gap=2, frame_rate_hz=4.0)
    np.testing.assert_allclose(v4, 4.0, rtol=1e-7)
    np.testing.assert_allclose(
        geo.speed_from_fixes(lats, lons, 2, 4.0, unit="authors_kmh_x25"), 2 * 4 * 2 * 3.6, rtol=1e-7
    )


# --------------------------------------------------------------------------------------- route


def _route_north(distances_m):
    """Route points at the given distances due north of the origin."""
    lat, lon = geo.from_local(np.zeros(len(distances_m)), np.asarray(distances_m, float), LAT0, LON0, 0.0)
    return lat, lon


def test_route_tracker_popping_sequence():
    rp_lat, rp_lon = _route_north([0.0, 10.0, 20.0, 30.0])  # last = goal
    tracker = geo.RouteTracker(rp_lat, rp_lon, rp_close=1.0)
    assert tracker.remaining == 4
    seq = []
    for y in [0.0, 5.0, 9.5, 15.0, 19.5, 25.0, 29.5, 30.0]:
        la, lo = geo.from_local(0.0, y, LAT0, LON0, 0.0)
        rp1, rp2 = tracker.update(la, lo, 0.0)  # heading north
        assert rp1.shape == (2,) and rp2.shape == (2,)
        assert abs(rp1[0]) < 1e-9 and abs(rp2[0]) < 1e-9
        seq.append((round(y + rp1[1], 6), round(y + rp2[1], 6), tracker.remaining))
    assert seq == [
        (10, 20, 3),  # within 1 m of rp 0 -> popped
        (10, 20, 3),
        (20, 30, 2),  # 0.5 m from rp 10 -> popped
        (20, 30, 2),
        (30, 30, 1),  # [20, goal] -> rp1 = rp2 = goal
        (30, 30, 1),
        (30, 30, 1),
        (30, 30, 1),
    ]
    tracker.reset()
    assert tracker.remaining == 4


def test_route_tracker_pops_at_most_one_per_update_and_rotates():
    rp_lat, rp_lon = _route_north([0.0, 0.2, 0.4, 50.0])  # three points within 1 m of the start
    tracker = geo.RouteTracker(rp_lat, rp_lon)
    for expected in (3, 2, 1, 1):
        tracker.update(LAT0, LON0, math.pi / 2)
        assert tracker.remaining == expected
    rp1, rp2 = tracker.update(LAT0, LON0, math.pi / 2)  # facing east, the goal is 50 m to the left
    np.testing.assert_allclose(rp1, [-50.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(rp2, rp1)


def test_route_tracker_single_point_and_errors():
    lat, lon = _route_north([5.0])
    rp1, rp2 = geo.RouteTracker(lat, lon).update(LAT0, LON0, 0.0)
    np.testing.assert_allclose(rp1, [0.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(rp2, rp1)
    with pytest.raises(ValueError, match="non-empty and of equal length"):
        geo.RouteTracker([], [])
    with pytest.raises(ValueError, match="rp_close must be > 0"):
        geo.RouteTracker([1.0], [1.0], rp_close=0.0)


def test_route_points_along_matches_tracker_and_conventions():
    rp_lat, rp_lon = _route_north([0.0, 3.0, 6.0])
    ys = np.arange(0.0, 7.0, 0.5)
    lats, lons = geo.from_local(np.zeros_like(ys), ys, LAT0, LON0, 0.0)
    out = geo.route_points_along(lats, lons, np.zeros_like(ys), rp_lat, rp_lon, rp_close=1.0)
    assert out.shape == (ys.size, 2, 2)
    tracker = geo.RouteTracker(rp_lat, rp_lon, rp_close=1.0)
    for i in range(ys.size):
        rp1, rp2 = tracker.update(lats[i], lons[i], 0.0)
        np.testing.assert_array_equal(out[i], [rp1, rp2])
    # a 30 deg heading in each convention gives the same local points
    b = math.radians(30.0)
    out_p = geo.route_points_along(lats, lons, np.full(ys.size, b), rp_lat, rp_lon, convention="paper")
    out_a = geo.route_points_along(lats, lons, np.full(ys.size, -b), rp_lat, rp_lon, convention="authors")
    np.testing.assert_allclose(out_p, out_a, atol=1e-9)


# --------------------------------------------------------------------------------------- commands


def test_infer_command_truth_table():
    rp1_x = np.array([0.0, -1.0, 1.0, 0.0, 0.0, -0.99, 0.99, -1.5, 1.5])
    rp2_x = np.array([0.0, 0.0, 0.0, -2.0, 2.0, -1.99, 1.99, 3.0, -3.0])
    left_first = geo.infer_command(rp1_x, rp2_x, priority="left_first")
    right_first = geo.infer_command(rp1_x, rp2_x, priority="right_first")
    s, left, right = geo.CMD_STRAIGHT, geo.CMD_LEFT, geo.CMD_RIGHT
    np.testing.assert_array_equal(left_first, [s, left, right, left, right, s, s, left, left])
    np.testing.assert_array_equal(right_first, [s, left, right, left, right, s, s, right, right])
    assert left_first.dtype == np.int64
    assert geo.infer_command(-1.5, 3.0) == left  # the default is the paper's order
    assert geo.infer_command(0.0, 0.0) == 0 and isinstance(geo.infer_command(-5.0, 0.0), np.integer)
    assert geo.infer_command(-3.0, 0.0, tau1=4.0, tau2=8.0) == s  # DeepIPCv2 / huang rp1_close = 4 m


# --------------------------------------------------------------------------------------- odometry


def test_quaternion_yaw():
    half = np.radians([0.0, 90.0, -45.0, 180.0]) / 2
    q = np.stack([np.zeros(4), np.zeros(4), np.sin(half), np.cos(half)], axis=1)
    np.testing.assert_allclose(
        np.abs(geo.quaternion_yaw(q)), np.radians([0.0, 90.0, 45.0, 180.0]), atol=1e-12
    )
    assert geo.quaternion_yaw(q[2]) == pytest.approx(-math.pi / 4)
    # roll by 90 deg about x: no yaw
    assert geo.quaternion_yaw([math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)]) == pytest.approx(0.0)
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\) quaternions in xyzw order"):
        geo.quaternion_yaw([0.0, 0.0, 1.0])


def test_odometry_to_local_hand_cases():
    positions = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    yaws = np.array([0.0, 0.0, 0.0, math.pi / 2])
    # robot at the origin facing odometry +x: +x -> ahead (+y), +y (left) -> -x
    np.testing.assert_allclose(
        geo.odometry_to_local(positions, yaws, 0), [[0, 0], [0, 2], [-3, 0], [-1, 1]], atol=1e-12
    )
    # robot at (1, 1) facing +y: (2, 0) is 1 right and 1 behind, (0, 3) 1 left and 2 ahead
    np.testing.assert_allclose(
        geo.odometry_to_local(positions, yaws, 3, points=[1, 2]), [[1, -1], [-1, 2]], atol=1e-12
    )
    # explicit pose facing -x (pi): (2, 0) is 2 behind
    np.testing.assert_allclose(
        geo.odometry_to_local(positions, None, (0.0, 0.0, math.pi), points=[1]), [[0, -2]], atol=1e-12
    )
    with pytest.raises(ValueError, match="yaws are required"):
        geo.odometry_to_local(positions, None, 0)
    with pytest.raises(ValueError, match="positions must be N x 2"):
        geo.odometry_to_local(np.zeros((3, 3)), yaws, 0)

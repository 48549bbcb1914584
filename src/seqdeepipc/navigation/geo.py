"""Geodesy and frame math: GNSS bearing, global-to-local transform, route points, commands, speed.

Pure numpy (the onboard runtime imports it). Every function takes plain floats or arrays and
broadcasts; a 0-d result comes back as a numpy scalar (``np.float64`` is a ``float``).

Angles are radians unless a name says ``_deg``; latitudes and longitudes are degrees.
Local robot frame: x = right, y = forward, metres (docs/frames.md#robot-frame).

Two switches run the whole chain either way and give the same local points:

- ``convention``: ``"paper"`` bearings are the forward azimuth, clockwise-positive from north
  (paper eq. "bearing"); ``"authors"`` bearings are its negative, counter-clockwise-positive
  (docs/authors_code.md#geodesy; docs/frames.md#bearing).
- ``constants``: ``"wgs84"`` uses the WGS84 meridional / prime-vertical radii of curvature at the
  robot's latitude (paper, the local transform after eq. "bearing"); ``"authors"`` uses the
  authors' fixed circumferences 40 008 000 m and 40 075 000 m (docs/authors_code.md#geodesy).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

ArrayLike = float | Sequence[float] | np.ndarray
Constants = Literal["wgs84", "authors"]
Convention = Literal["paper", "authors"]

# WGS84 ellipsoid (NIMA TR8350.2): semi-major axis and flattening.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared, 0.00669437999014

# The authors' metre conversion (docs/authors_code.md#geodesy; the same in all their repositories).
AUTHORS_MERIDIAN_CIRCUMFERENCE_M = 40_008_000.0
AUTHORS_EQUATOR_CIRCUMFERENCE_M = 40_075_000.0

# Commands (docs/batch.md; docs/authors_code.md#route-points-and-command).
CMD_STRAIGHT = 0
CMD_LEFT = 1
CMD_RIGHT = 2
COMMAND_NAMES = ("straight", "left", "right")  # indexed by the command value

# Go2 defaults (docs/authors_code.md#the-go2-loader): route point popped within 1 m; command thresholds
# tau1 = rp1_close, tau2 = 2 * rp1_close; bearing and speed from fixes 5 frames apart at 1 Hz.
GO2_RP_CLOSE_M = 1.0
GO2_TAU1_M = 1.0
GO2_TAU2_M = 2.0
GO2_GAP_BEARING = 5
GO2_FRAME_RATE_HZ = 1.0

KMH_PER_MPS = 3.6


def _f64(x: ArrayLike) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _out(a: np.ndarray) -> np.ndarray:
    """0-d arrays become numpy scalars so plain-float callers get a float back."""
    a = np.asarray(a)
    return a[()] if a.ndim == 0 else a


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"geo: {name} must be one of {choices}, got {value!r}")


def wrap_angle(angle: ArrayLike) -> np.ndarray:
    """Wrap radians to (-pi, pi]."""
    a = _f64(angle)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi)
    return _out(np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped))


def wrap_longitude_delta(dlon_deg: ArrayLike) -> np.ndarray:
    """Wrap a longitude difference to (-180, 180] degrees (the short way across the antimeridian)."""
    d = _f64(dlon_deg)
    wrapped = np.mod(d + 180.0, 360.0) - 180.0
    return _out(np.where(wrapped <= -180.0, wrapped + 360.0, wrapped))


# ---------------------------------------------------------------------------------------------
# bearing
# ---------------------------------------------------------------------------------------------


def bearing(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> np.ndarray:
    """Forward azimuth from fix 1 to fix 2: radians clockwise from north, in (-pi, pi].

    The paper's eq. "bearing": ``atan2(sin dl cos p2, cos p1 sin p2 - sin p1 cos p2 cos dl)``.
    The second argument is evaluated in the algebraically identical form
    ``sin(p2 - p1) + 2 sin p1 cos p2 sin^2(dl / 2)``, which avoids cancellation for the
    centimetre baselines of RTK fixes. The antimeridian needs no special case (the formula only
    sees sin / cos of the longitude difference).

    Identical fixes return ``atan2(0, 0) = 0`` (north): the formula's value, not a measurement.
    Use :func:`bearing_series`, which holds the last valid bearing instead.
    """
    p1 = np.radians(_f64(lat1))
    p2 = np.radians(_f64(lat2))
    dl = np.radians(_f64(lon2) - _f64(lon1))
    east = np.sin(dl) * np.cos(p2)
    north = np.sin(p2 - p1) + 2.0 * np.sin(p1) * np.cos(p2) * np.sin(dl / 2.0) ** 2
    b = np.arctan2(east, north)
    return _out(np.where(b <= -np.pi, b + 2.0 * np.pi, b))  # atan2(-0., -y) = -pi -> +pi


def authors_bearing(
    lat_prev: ArrayLike, lon_prev: ArrayLike, lat_curr: ArrayLike, lon_curr: ArrayLike
) -> np.ndarray:
    """The authors' bearing: the negated forward azimuth, counter-clockwise-positive.

    See docs/authors_code.md#geodesy.

    Their ``latlon_to_yaw`` adds and removes a pi/2 offset, so their raw value lies in
    [-3pi/2, pi/2); it only enters through sin / cos, so it is returned wrapped to (-pi, pi].
    """
    return wrap_angle(-_f64(bearing(lat_prev, lon_prev, lat_curr, lon_curr)))


def to_convention(azimuth: ArrayLike, convention: Convention) -> np.ndarray:
    """Express a clockwise-from-north azimuth in ``convention`` ("paper": as is; "authors": negated)."""
    _check_choice("convention", convention, ("paper", "authors"))
    return wrap_angle(azimuth) if convention == "paper" else wrap_angle(-_f64(azimuth))


# ---------------------------------------------------------------------------------------------
# metres
# ---------------------------------------------------------------------------------------------


def wgs84_radii(lat_deg: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 radii of curvature at a latitude: (meridional C_m, prime vertical C_e), metres.

    C_m = a (1 - e^2) / (1 - e^2 sin^2 phi)^1.5, C_e = a / sqrt(1 - e^2 sin^2 phi).
    """
    s2 = np.sin(np.radians(_f64(lat_deg))) ** 2
    w = 1.0 - WGS84_E2 * s2
    return _out(WGS84_A * (1.0 - WGS84_E2) / w**1.5), _out(WGS84_A / np.sqrt(w))


def enu_offset(
    lat: ArrayLike, lon: ArrayLike, lat0: ArrayLike, lon0: ArrayLike, constants: Constants = "wgs84"
) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) metres of point (lat, lon) from origin (lat0, lon0), equirectangular.

    ``"wgs84"``: dE = C_e cos(phi0) dlambda, dN = C_m dphi (radians, radii at phi0; paper).
    ``"authors"``: dN = dlat * 40008000 / 360, dE = dlon * 40075000 cos(lat0) / 360 (degrees;
    docs/authors_code.md#geodesy).
    The longitude difference is wrapped across the antimeridian in both (the authors' code does
    not wrap; that only matters within a few metres of +-180 deg).
    """
    _check_choice("constants", constants, ("wgs84", "authors"))
    lat0_ = _f64(lat0)
    dlat = _f64(lat) - lat0_
    dlon = _f64(wrap_longitude_delta(_f64(lon) - _f64(lon0)))
    cos0 = np.cos(np.radians(lat0_))
    if constants == "wgs84":
        c_m, c_e = wgs84_radii(lat0_)
        return _out(c_e * cos0 * np.radians(dlon)), _out(c_m * np.radians(dlat))
    east = dlon * AUTHORS_EQUATOR_CIRCUMFERENCE_M * cos0 / 360.0
    north = dlat * AUTHORS_MERIDIAN_CIRCUMFERENCE_M / 360.0
    return _out(east), _out(north)


def distance_m(
    lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike, constants: Constants = "wgs84"
) -> np.ndarray:
    """Equirectangular distance in metres from fix 1 (the origin) to fix 2."""
    east, north = enu_offset(lat2, lon2, lat1, lon1, constants)
    return _out(np.hypot(east, north))


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Euclidean distance from each of ``points`` (M x 2) to the polyline (N x 2), in the plane of a local
    frame (metres east and north, or a world's x and y): the synthetic routes and the dataset check use it."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    denom = np.maximum((ab**2).sum(-1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / denom[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((p[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)


def _rotate_paper(east, north, beta):
    """Paper: [x; y] = [[cos b, -sin b], [sin b, cos b]] [dE; dN], b clockwise from north."""
    c, s = np.cos(beta), np.sin(beta)
    return c * east - s * north, s * east + c * north


def _rotate_authors(east, north, b):
    """Authors: [x; y] = R(b)^T [dE; dN] with R(b) = [[cos, -sin], [sin, cos]], b CCW.

    See docs/authors_code.md#geodesy.
    """
    c, s = np.cos(b), np.sin(b)
    return c * east + s * north, -s * east + c * north


def to_local(
    lat: ArrayLike,
    lon: ArrayLike,
    lat0: ArrayLike,
    lon0: ArrayLike,
    bearing: ArrayLike,
    constants: Constants = "wgs84",
    convention: Convention = "paper",
) -> tuple[np.ndarray, np.ndarray]:
    """Local (x right, y forward) metres of (lat, lon) seen from a robot at (lat0, lon0).

    ``bearing`` is the robot's heading in ``convention`` ("paper": clockwise from north;
    "authors": counter-clockwise). Each convention uses its own rotation matrix; both give the
    same point for the same physical heading.
    """
    _check_choice("convention", convention, ("paper", "authors"))
    east, north = enu_offset(lat, lon, lat0, lon0, constants)
    rotate = _rotate_paper if convention == "paper" else _rotate_authors
    x, y = rotate(_f64(east), _f64(north), _f64(bearing))
    return _out(x), _out(y)


def from_local(
    x: ArrayLike,
    y: ArrayLike,
    lat0: ArrayLike,
    lon0: ArrayLike,
    bearing: ArrayLike,
    constants: Constants = "wgs84",
    convention: Convention = "paper",
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`to_local`: local metres around a robot pose -> (lat, lon) degrees.

    Exact inverse (the radii are taken at lat0, which is known). Longitudes come back in
    (-180, 180].
    """
    _check_choice("constants", constants, ("wgs84", "authors"))
    _check_choice("convention", convention, ("paper", "authors"))
    x_, y_ = _f64(x), _f64(y)
    # Both rotations are orthonormal; undo with the transpose of the forward matrix.
    b = _f64(bearing)
    azimuth = b if convention == "paper" else -b
    c, s = np.cos(azimuth), np.sin(azimuth)
    east, north = c * x_ + s * y_, -s * x_ + c * y_
    lat0_ = _f64(lat0)
    cos0 = np.cos(np.radians(lat0_))
    if constants == "wgs84":
        c_m, c_e = wgs84_radii(lat0_)
        dlat = np.degrees(north / c_m)
        dlon = np.degrees(east / (c_e * cos0))
    else:
        dlat = north * 360.0 / AUTHORS_MERIDIAN_CIRCUMFERENCE_M
        dlon = east * 360.0 / (AUTHORS_EQUATOR_CIRCUMFERENCE_M * cos0)
    lon = _f64(lon0) + dlon
    lon = np.where(np.abs(lon) > 180.0, _f64(wrap_longitude_delta(lon)), lon)
    return _out(lat0_ + dlat), _out(lon)


# ---------------------------------------------------------------------------------------------
# series along a recorded route
# ---------------------------------------------------------------------------------------------


def _check_fixes(lats: ArrayLike, lons: ArrayLike, gap: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    la, lo = _f64(lats), _f64(lons)
    if la.ndim != 1 or lo.shape != la.shape:
        raise ValueError(
            f"{where}: lats and lons must be 1-D arrays of equal length, got shapes {la.shape} and {lo.shape}"
        )
    if isinstance(gap, bool) or not isinstance(gap, int | np.integer) or gap < 1:
        raise ValueError(f"{where}: gap must be an integer >= 1, got {gap!r}")
    return la, lo


def bearing_validity(
    lats: ArrayLike, lons: ArrayLike, gap: int, min_baseline_m: float = 0.0, constants: Constants = "wgs84"
) -> np.ndarray:
    """Bool per frame: a bearing from fix i-gap to fix i exists and its baseline is usable.

    False for i < gap, for identical fixes, and for baselines shorter than ``min_baseline_m``.
    """
    la, lo = _check_fixes(lats, lons, gap, "bearing_validity")
    valid = np.zeros(la.shape, dtype=bool)
    if la.size > gap:
        d = _f64(distance_m(la[:-gap], lo[:-gap], la[gap:], lo[gap:], constants))
        valid[gap:] = (d > 0.0) & (d >= min_baseline_m)
    return valid


def bearing_series(
    lats: ArrayLike,
    lons: ArrayLike,
    gap: int = GO2_GAP_BEARING,
    fallback: float = 0.0,
    min_baseline_m: float = 0.0,
    convention: Convention = "paper",
    constants: Constants = "wgs84",
) -> np.ndarray:
    """Bearing at every frame i from fix i-gap to fix i (the authors' ``gap_bearing = 5``); never NaN.

    Where the two fixes are identical or closer than ``min_baseline_m`` (see
    :func:`bearing_validity`), the previous valid bearing is held. Frames before the first valid
    one (including i < gap) take the first valid bearing; with no valid bearing at all every
    frame is ``fallback`` (given in ``convention``). ``constants`` only measures the baseline.
    """
    la, lo = _check_fixes(lats, lons, gap, "bearing_series")
    _check_choice("convention", convention, ("paper", "authors"))
    valid = bearing_validity(la, lo, gap, min_baseline_m, constants)
    out = np.full(la.shape, float(fallback), dtype=np.float64)
    if not valid.any():
        return out
    raw = np.zeros(la.shape, dtype=np.float64)
    raw[gap:] = _f64(bearing(la[:-gap], lo[:-gap], la[gap:], lo[gap:]))
    raw = _f64(to_convention(raw, convention))
    # forward fill: index of the latest valid frame at or before i; leading frames use the first.
    idx = np.where(valid, np.arange(la.size), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.argmax(valid))
    return raw[idx]


def speed_from_fixes(
    lats: ArrayLike,
    lons: ArrayLike,
    gap: int = GO2_GAP_BEARING,
    frame_rate_hz: float = GO2_FRAME_RATE_HZ,
    constants: Constants = "wgs84",
    unit: Literal["mps", "kmh", "authors_kmh_x25"] = "mps",
) -> np.ndarray:
    """Speed at frame i from the displacement fix i-gap -> fix i.

    ``"mps"``: distance / (gap / hz). ``"kmh"``: the same in km/h. ``"authors_kmh_x25"``: the
    released loader's value, distance / (1 / (hz * gap)) * 3.6 = distance * hz * gap * 3.6, which is
    gap^2 (= 25) times the correct km/h (docs/authors_code.md#speed). Frames i < gap have no fix i-gap and
    take the value of frame ``gap`` (the first one available).
    """
    la, lo = _check_fixes(lats, lons, gap, "speed_from_fixes")
    _check_choice("unit", unit, ("mps", "kmh", "authors_kmh_x25"))
    if not frame_rate_hz > 0:
        raise ValueError(f"speed_from_fixes: frame_rate_hz must be > 0, got {frame_rate_hz!r}")
    if la.size <= gap:
        raise ValueError(f"speed_from_fixes: need more than gap={gap} fixes, got {la.size}")
    d = _f64(distance_m(la[:-gap], lo[:-gap], la[gap:], lo[gap:], constants))
    if unit == "authors_kmh_x25":
        v = d * frame_rate_hz * gap * KMH_PER_MPS
    else:
        v = d / (gap / frame_rate_hz)
        if unit == "kmh":
            v = v * KMH_PER_MPS
    return np.concatenate([np.full(gap, v[0]), v])


# ---------------------------------------------------------------------------------------------
# route points and commands
# ---------------------------------------------------------------------------------------------


class RouteTracker:
    """The next two route points along a route, popped as the robot reaches them.

    The authors' rule: docs/authors_code.md#route-points-and-command.

    ``lats``/``lons`` are the route points with the goal as the last entry (the loader appends the
    yml's ``last_point``). Each :meth:`update` measures the distance to rp1 (metres, ``constants``)
    and, when it is below ``rp_close``, pops it: at most one pop per update; with only rp1 and the
    goal left, rp1 becomes the goal (rp1 = rp2 = goal) and stays so. Then it returns rp1 and rp2
    in the robot's local frame (pop first, then transform).
    """

    def __init__(
        self,
        lats: ArrayLike,
        lons: ArrayLike,
        rp_close: float = GO2_RP_CLOSE_M,
        constants: Constants = "wgs84",
        convention: Convention = "paper",
    ) -> None:
        la, lo = _f64(lats).reshape(-1), _f64(lons).reshape(-1)
        if la.size == 0 or la.shape != lo.shape:
            raise ValueError(
                "RouteTracker: route point lats and lons must be non-empty and of equal length, "
                f"got {la.size} and {lo.size}"
            )
        if not rp_close > 0:
            raise ValueError(f"RouteTracker: rp_close must be > 0 metres, got {rp_close!r}")
        _check_choice("constants", constants, ("wgs84", "authors"))
        _check_choice("convention", convention, ("paper", "authors"))
        self.lats, self.lons = la, lo
        self.rp_close = float(rp_close)
        self.constants: Constants = constants
        self.convention: Convention = convention
        self.index = 0  # position of rp1 in the route point list

    def reset(self) -> None:
        """Start the route again from its first route point."""
        self.index = 0

    @property
    def remaining(self) -> int:
        """Route points not yet reached, the goal counted once (1 once rp1 = rp2 = goal)."""
        return self.lats.size - self.index

    def update(self, lat: float, lon: float, bearing: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance with a new fix and heading; return (rp1_xy, rp2_xy), each of shape (2,)."""
        last = self.lats.size - 1
        if self.index < last:
            d = float(distance_m(lat, lon, self.lats[self.index], self.lons[self.index], self.constants))
            if d < self.rp_close:
                self.index += 1  # from [rp, goal] this lands on the goal: rp1 = rp2 = goal
        i1, i2 = self.index, min(self.index + 1, last)
        x, y = to_local(
            self.lats[[i1, i2]], self.lons[[i1, i2]], lat, lon, bearing, self.constants, self.convention
        )
        return np.array([x[0], y[0]]), np.array([x[1], y[1]])


def route_points_along(
    lats: ArrayLike,
    lons: ArrayLike,
    bearings: ArrayLike,
    rp_lats: ArrayLike,
    rp_lons: ArrayLike,
    rp_close: float = GO2_RP_CLOSE_M,
    constants: Constants = "wgs84",
    convention: Convention = "paper",
) -> np.ndarray:
    """Local (rp1, rp2) at every frame of a recorded route, N x 2 x 2 (stateful, in frame order)."""
    la, lo, be = _f64(lats), _f64(lons), _f64(bearings)
    if la.ndim != 1 or lo.shape != la.shape or be.shape != la.shape:
        raise ValueError(
            "route_points_along: lats, lons and bearings must be 1-D of equal length, "
            f"got {la.shape}, {lo.shape}, {be.shape}"
        )
    tracker = RouteTracker(rp_lats, rp_lons, rp_close, constants, convention)
    out = np.empty((la.size, 2, 2), dtype=np.float64)
    for i in range(la.size):
        out[i, 0], out[i, 1] = tracker.update(la[i], lo[i], be[i])
    return out


def infer_command(
    rp1_x: ArrayLike,
    rp2_x: ArrayLike,
    tau1: float = GO2_TAU1_M,
    tau2: float = GO2_TAU2_M,
    priority: Literal["left_first", "right_first"] = "left_first",
) -> np.ndarray:
    """High-level command from the lateral offsets of the next two route points: 0/1/2.

    left if rp1_x <= -tau1 or rp2_x <= -tau2; right if rp1_x >= tau1 or rp2_x >= tau2; else
    straight. The paper's case list is read top to bottom, so left is tested first
    (``"left_first"``, default); the authors' loader tests right first (``"right_first"``,
    docs/authors_code.md#route-points-and-command).
    They differ only when rp1 and rp2 lie on opposite sides beyond their thresholds.
    """
    _check_choice("priority", priority, ("left_first", "right_first"))
    x1, x2 = _f64(rp1_x), _f64(rp2_x)
    left = (x1 <= -tau1) | (x2 <= -tau2)
    right = (x1 >= tau1) | (x2 >= tau2)
    if priority == "left_first":
        cmd = np.where(left, CMD_LEFT, np.where(right, CMD_RIGHT, CMD_STRAIGHT))
    else:
        cmd = np.where(right, CMD_RIGHT, np.where(left, CMD_LEFT, CMD_STRAIGHT))
    return _out(cmd.astype(np.int64))


# ---------------------------------------------------------------------------------------------
# odometry (waypoint targets)
# ---------------------------------------------------------------------------------------------


def quaternion_yaw(xyzw: ArrayLike) -> np.ndarray:
    """Yaw (rotation about z, radians) of quaternions in (x, y, z, w) order, shape (..., 4)."""
    q = _f64(xyzw)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternion_yaw: expected (..., 4) quaternions in xyzw order, got shape {q.shape}")
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _out(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def odometry_to_local(
    positions: ArrayLike,
    yaws: ArrayLike | None,
    ref: int | Sequence[float],
    points: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Odometry positions in a reference pose's local frame, M x 2 (docs/authors_code.md#waypoint-targets).

    ``local_j = Rot(pi/2 - theta0) (p_j - p0)``, so odometry-forward maps to +y and
    odometry-left to -x. ``positions`` is N x 2 (odometry x, y); ``ref`` is either an index into
    ``positions``/``yaws`` or an explicit pose (x0, y0, theta0); ``points`` picks which positions to
    transform (indices, default all). ``yaws`` is only read for an index ``ref``.
    """
    p = _f64(positions)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"odometry_to_local: positions must be N x 2 (x, y), got shape {p.shape}")
    if isinstance(ref, int | np.integer):
        if yaws is None:
            raise ValueError("odometry_to_local: yaws are required when ref is an index")
        y = _f64(yaws).reshape(-1)
        if y.size != p.shape[0]:
            raise ValueError(f"odometry_to_local: need one yaw per position, got {y.size} for {p.shape[0]}")
        x0, y0, theta0 = p[ref, 0], p[ref, 1], y[ref]
    else:
        pose = _f64(ref).reshape(-1)
        if pose.size != 3:
            raise ValueError(f"odometry_to_local: ref pose must be (x0, y0, theta0), got {pose.size} values")
        x0, y0, theta0 = pose
    sel = p if points is None else p[np.asarray(points, dtype=np.int64)]
    d = sel - np.array([x0, y0])
    a = math.pi / 2.0 - theta0
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)

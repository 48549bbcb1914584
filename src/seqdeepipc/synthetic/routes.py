"""Routes: the lane the operator walks, and the sparse route points a map gives for it.

World frame: x east, y north (metres). A route starts at ``points[0]`` and ends at ``points[-1]``; its
corners (``corners``: vertex indices) are the junctions where it turns; between them a path across grass
winds through many short segments. Each segment carries the surface it runs on (road, sidewalk, grass).

The route points are not vertices of the walk: a map puts one at each junction and at most one per
``rp_max_spacing_m`` on a long straight, each off by a lasting map error (``map_route_points``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seqdeepipc.navigation.geo import distance_to_polyline
from seqdeepipc.synthetic.options import require, require_range

SURFACES = ("road", "sidewalk", "grass")


class RoutePath:
    """The path of a synthetic route, the lane the operator walks: a polyline with arclength queries (point,
    heading, left normal, projection). Not :class:`seqdeepipc.data.route.Route`, a recorded route read from disk."""

    def __init__(
        self,
        points,
        surfaces: list[str] | tuple[str, ...] | None = None,
        spacing: float = 0.05,
        corners=None,
    ) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"route points must be an N x 2 array with N >= 2, got shape {pts.shape}")
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths < 1e-6):
            raise ValueError("route points must be distinct (a segment has zero length)")
        surfaces = list(surfaces) if surfaces is not None else ["sidewalk"] * (len(pts) - 1)
        if len(surfaces) != len(pts) - 1 or any(s not in SURFACES for s in surfaces):
            raise ValueError(f"route needs one surface per segment from {SURFACES}, got {surfaces}")
        self.points = pts
        self.surfaces = surfaces
        self.vertex_s = np.concatenate([[0.0], np.cumsum(lengths)])  # arclength of each point
        self.length = float(self.vertex_s[-1])
        n = max(2, int(math.ceil(self.length / spacing)) + 1)
        self.s = np.linspace(0.0, self.length, n)
        self.dense = np.stack(
            [np.interp(self.s, self.vertex_s, pts[:, 0]), np.interp(self.s, self.vertex_s, pts[:, 1])], 1
        )
        self._seg_heading = np.arctan2(seg[:, 1], seg[:, 0])
        # the junctions (None: every interior vertex, a polyline of straight segments)
        inner = np.arange(1, len(pts) - 1)
        self.corners = inner if corners is None else np.asarray(corners, dtype=int).reshape(-1)
        if not np.isin(self.corners, inner).all():
            raise ValueError(f"route corners must be interior vertex indices, got {self.corners.tolist()}")

    @property
    def turn_points(self) -> np.ndarray:
        return self.points[self.corners]

    @property
    def turn_s(self) -> np.ndarray:
        return self.vertex_s[self.corners]

    def route_point_s(self, max_gap_m: float = 0.0) -> np.ndarray:
        """Arclengths of the route points: every corner, plus evenly spaced points on stretches between
        corners longer than ``max_gap_m`` (0 = corners only), so no two are farther apart along the route."""
        ends = np.concatenate([[0.0], self.turn_s, [self.length]])
        out = []
        for i, (s0, s1) in enumerate(zip(ends[:-1], ends[1:])):
            if i > 0:
                out.append(float(s0))
            n = int(math.ceil((s1 - s0) / max_gap_m - 1e-9)) if max_gap_m > 0 else 1
            out.extend(float(s0 + (s1 - s0) * k / n) for k in range(1, n))
        return np.array(out, dtype=float)

    def segment_index(self, s) -> np.ndarray:
        return np.clip(np.searchsorted(self.vertex_s, s, side="right") - 1, 0, len(self.points) - 2)

    def point_at(self, s) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        return np.stack(
            [np.interp(s, self.vertex_s, self.points[:, 0]), np.interp(s, self.vertex_s, self.points[:, 1])],
            -1,
        )

    def heading_at(self, s) -> np.ndarray:
        return self._seg_heading[self.segment_index(np.asarray(s, dtype=float))]

    def normal_at(self, s) -> np.ndarray:
        """Unit LEFT normal of the route at arclength ``s``."""
        h = self.heading_at(s)
        return np.stack([-np.sin(h), np.cos(h)], -1)

    def surface_at(self, s: float) -> str:
        return self.surfaces[int(self.segment_index(s))]

    def project(self, xy, s_lo: float = 0.0, s_hi: float | None = None) -> float:
        """Arclength of the closest dense route sample to ``xy`` within [s_lo, s_hi]."""
        s_hi = self.length if s_hi is None else s_hi
        i0 = int(np.searchsorted(self.s, max(0.0, s_lo)))
        i1 = max(i0 + 1, int(np.searchsorted(self.s, min(self.length, s_hi), side="right")))
        d = self.dense[i0:i1] - np.asarray(xy, dtype=float)
        return float(self.s[i0 + int(np.argmin((d**2).sum(-1)))])

    def distance(self, points) -> np.ndarray:
        return distance_to_polyline(points, self.points)

    def truncated(self, s_end: float) -> RoutePath:
        """The route up to arclength ``s_end`` (turns beyond it dropped, the goal at ``s_end``)."""
        s_end = float(np.clip(s_end, 1e-3, self.length))
        keep = [i for i, s in enumerate(self.vertex_s) if s < s_end - 1e-6]
        pts = np.vstack([self.points[keep], self.point_at(s_end)[None]])
        corners = [c for c in self.corners if c < len(keep)]
        return RoutePath(pts, [self.surfaces[i] for i in keep], float(self.s[1] - self.s[0]), corners)


@dataclass(frozen=True)
class RouteConfig:
    """Random route shapes (junctions tens of metres apart, turns both ways) and the map's route points."""

    first_segment_m: tuple[float, float] = (20.0, 30.0)
    segment_m: tuple[float, float] = (28.0, 45.0)
    right_angle_prob: float = 0.6  # the rest are oblique (30-75 deg) or sharp (100-135 deg) turns
    oblique_prob: float = 0.3
    oblique_deg: tuple[float, float] = (30.0, 75.0)
    sharp_deg: tuple[float, float] = (100.0, 135.0)
    surface_probs: tuple[float, float, float] = (0.25, 0.45, 0.30)  # road, sidewalk, grass
    min_separation_m: float = 14.0  # between non-adjacent segments (no loops back onto itself)
    # the map: a route point at every junction, and on a long straight at most one per rp_max_spacing_m;
    # each is off the walked lane by a lasting map error (metres, drawn per point, any direction)
    rp_max_spacing_m: float = 40.0
    map_error_m: tuple[float, float] = (1.0, 3.0)
    goal_clearance_m: float = 8.0  # no route point this close before the goal
    # a worn path across grass winds: lateral offset = amplitude * sin(2 pi s / wavelength + phase),
    # tapered to 0 at the junctions; sampled every wind_step_m
    grass_wind_amplitude_m: tuple[float, float] = (0.4, 1.2)
    grass_wind_wavelength_m: tuple[float, float] = (9.0, 16.0)
    wind_step_m: float = 1.5
    max_tries: int = 200

    def check(self) -> None:
        """Refuse numbers that make no sense, naming the option (``route.<field>``)."""
        require(
            self.rp_max_spacing_m > 0,
            "route.rp_max_spacing_m",
            "a positive spacing (m)",
            self.rp_max_spacing_m,
        )
        require_range("route.map_error_m", self.map_error_m, 0.0, unit=" m")
        require(
            self.map_error_m[1] <= self.rp_max_spacing_m / 2,
            "route.map_error_m",
            f"at most half of rp_max_spacing_m ({self.rp_max_spacing_m / 2:g} m)",
            self.map_error_m,
        )
        require_range("route.first_segment_m", self.first_segment_m, 1e-3, unit=" m")
        require_range("route.segment_m", self.segment_m, 1e-3, unit=" m")
        require_range("route.grass_wind_amplitude_m", self.grass_wind_amplitude_m, 0.0, unit=" m")
        require_range("route.grass_wind_wavelength_m", self.grass_wind_wavelength_m, 1e-3, unit=" m")
        require(self.wind_step_m > 0, "route.wind_step_m", "a positive step (m)", self.wind_step_m)
        require(self.goal_clearance_m >= 0, "route.goal_clearance_m", ">= 0 m", self.goal_clearance_m)


def _segments_distance(p0, p1, q0, q1) -> float:
    """Minimum distance between two 2-D segments."""
    pts = np.array([p0, p1])
    d1 = distance_to_polyline(pts, np.array([q0, q1])).min()
    d2 = distance_to_polyline(np.array([q0, q1]), np.array([p0, p1])).min()

    # crossing segments have distance 0
    def cross(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    if cross(p0, p1, q0) * cross(p0, p1, q1) < 0 and cross(q0, q1, p0) * cross(q0, q1, p1) < 0:
        return 0.0
    return float(min(d1, d2))


def make_route(rng: np.random.Generator, length_m: float, cfg: RouteConfig | None = None) -> RoutePath:
    """A random route from (0, 0) of at least ``length_m`` metres with turns both ways."""
    cfg = cfg or RouteConfig()
    if length_m <= 0:
        raise ValueError(f"route length must be positive, got {length_m}")
    for _ in range(cfg.max_tries):
        heading = rng.uniform(-math.pi, math.pi)
        pts = [np.zeros(2)]
        total, last_sign, ok = 0.0, 0.0, True
        seg_len = rng.uniform(*cfg.first_segment_m)
        while total < length_m:
            nxt = pts[-1] + seg_len * np.array([math.cos(heading), math.sin(heading)])
            for i in range(len(pts) - 2):
                if _segments_distance(pts[i], pts[i + 1], pts[-1], nxt) < cfg.min_separation_m:
                    ok = False
                    break
            if not ok:
                break
            pts.append(nxt)
            total += seg_len
            u = rng.random()
            if u < cfg.right_angle_prob:
                ang = math.pi / 2
            elif u < cfg.right_angle_prob + cfg.oblique_prob:
                ang = math.radians(rng.uniform(*cfg.oblique_deg))
            else:
                ang = math.radians(rng.uniform(*cfg.sharp_deg))
            # alternate more often than not, so routes wander instead of circling
            sign = -last_sign if (last_sign != 0 and rng.random() < 0.6) else rng.choice([-1.0, 1.0])
            heading += sign * ang
            last_sign = sign
            seg_len = rng.uniform(*cfg.segment_m)
        if ok:
            surfaces = [
                str(s) for s in rng.choice(SURFACES, size=len(pts) - 1, p=np.asarray(cfg.surface_probs))
            ]
            return _wind_grass(np.array(pts), surfaces, rng, cfg)
    raise RuntimeError(
        f"could not draw a non-self-intersecting route of {length_m:.0f} m in {cfg.max_tries} tries"
    )


def _wind_grass(
    corners: np.ndarray, surfaces: list[str], rng: np.random.Generator, cfg: RouteConfig
) -> RoutePath:
    """The route through ``corners`` with each grass segment replaced by a winding worn path."""
    pts, surf, corner_idx = [corners[0]], [], []
    for i, surface in enumerate(surfaces):
        a, b = corners[i], corners[i + 1]
        if surface == "grass":
            length = float(np.hypot(*(b - a)))
            u = (b - a) / length
            n = np.array([-u[1], u[0]])
            amp = rng.uniform(*cfg.grass_wind_amplitude_m)
            wavelength = rng.uniform(*cfg.grass_wind_wavelength_m)
            phase = rng.uniform(0.0, 2 * math.pi)
            k = max(1, int(math.ceil(length / cfg.wind_step_m)))
            s = np.linspace(0.0, length, k + 1)[1:-1]
            taper = np.sin(math.pi * s / length)  # 0 at both junctions: the path meets the walkways there
            off = amp * taper * np.sin(2 * math.pi * s / wavelength + phase)
            pts.extend(a + u * si + n * oi for si, oi in zip(s, off))
            surf.extend(["grass"] * len(s))
        pts.append(b)
        surf.append(surface)
        if i + 1 < len(surfaces):
            corner_idx.append(len(pts) - 1)
    return RoutePath(np.array(pts), surf, corners=corner_idx)


def map_route_points(
    route: RoutePath, rng: np.random.Generator, cfg: RouteConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The map's route points for ``route``: (arclengths on the lane, R; world xy with the map error, R x 2).

    One at every junction and evenly spaced on stretches longer than ``rp_max_spacing_m``; each moved by a
    map error of ``map_error_m`` metres in a random direction, drawn once (it lasts for the whole walk).
    """
    cfg = cfg or RouteConfig()
    s = route.route_point_s(cfg.rp_max_spacing_m)
    return s, route.point_at(s).reshape(-1, 2) + map_errors(rng, len(s), cfg.map_error_m)


def map_errors(rng: np.random.Generator, n: int, size_m: tuple[float, float]) -> np.ndarray:
    """``n`` map errors (n x 2): a length drawn from ``size_m`` in a uniformly random direction."""
    r = rng.uniform(size_m[0], size_m[1], n)
    a = rng.uniform(-math.pi, math.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)

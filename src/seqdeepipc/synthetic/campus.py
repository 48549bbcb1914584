"""Procedural campus around a route: roads, sidewalks, worn paths across grass, buildings, trees, hedges,
poles, parked cars, bicycles, fences, walls and people.

The route is the lane the operator walks, and the walkways are laid around it by the campus rules: on a
sidewalk the lane keeps left, ``sidewalk_lane_fraction`` of the width from the left edge; on a road it
runs ``road_edge_offset_m`` inside the right edge (a pedestrian on a road in Japan keeps right, facing the
traffic); across grass it is a worn path. Scenery keeps clear of
the lane; obstacles inside the walkway (bins, bollards, parked bicycles, people standing in groups) and
walkers who do not all yield force the operator to pass on the free side, slow down or stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seqdeepipc.labels import IGNORE_ID
from seqdeepipc.navigation.geo import distance_to_polyline
from seqdeepipc.synthetic.camera import Camera
from seqdeepipc.synthetic.options import require, require_range
from seqdeepipc.synthetic.routes import RoutePath
from seqdeepipc.synthetic.scene import (
    BICYCLE,
    BUILDING,
    CAR,
    FENCE,
    POLE,
    ROAD,
    SIDEWALK,
    TERRAIN,
    TEX_BARK,
    TEX_BUILDING,
    TEX_FOLIAGE,
    TEX_GLASS,
    TEX_METAL,
    TRAFFIC_LIGHT,
    TRAFFIC_SIGN,
    VEGETATION,
    WALL,
    PrimitiveBuilder,
    Primitives,
)
from seqdeepipc.synthetic.world import (
    PATTERN_ASPHALT,
    PATTERN_DIRT,
    PATTERN_PAVERS,
    GroundMap,
    GroundStrip,
    Lighting,
    RenderConfig,
    Walker,
    World,
    add_person,
)

R = tuple[float, float]


@dataclass(frozen=True)
class CampusConfig:
    """Counts, sizes and clearances of the procedural campus (ranges are drawn per route)."""

    margin_m: float = 45.0  # content is placed within the route's bounding box grown by this
    road_width_m: R = (5.0, 7.0)
    sidewalk_width_m: R = (2.0, 3.2)
    road_beside_sidewalk_prob: float = 0.7
    sidewalk_beside_road_prob: float = 0.6
    sidewalk_lane_fraction: float = 0.3  # campus rule: keep left, this share of the width from the left edge
    road_edge_offset_m: float = 1.2  # on a road the lane runs this far inside the right edge
    worn_path_half_width_m: R = (0.45, 0.7)  # a path worn across grass (labelled sidewalk)
    strip_extension_m: R = (4.0, 30.0)  # strips run on past the route's turns
    grass_road_crossing_prob: float = 0.35
    extra_roads: tuple[int, int] = (1, 3)
    buildings: tuple[int, int] = (6, 12)
    building_size_m: R = (8.0, 28.0)
    building_low_height_m: R = (4.0, 10.0)
    building_tall_height_m: R = (14.0, 32.0)
    tall_prob: float = 0.35
    near_route_tall_prob: float = 0.4  # chance of a tall building within a few metres of the route
    building_clearance_m: float = 3.0
    avenue_prob: float = 0.6
    tree_spacing_m: R = (6.0, 11.0)
    grass_trees: tuple[int, int] = (6, 18)
    trunk_radius_m: R = (0.12, 0.25)
    trunk_height_m: R = (1.8, 3.5)
    crown_radius_m: R = (1.2, 2.8)
    hedges: tuple[int, int] = (1, 4)
    hedge_height_m: R = (0.7, 1.3)
    hedge_width_m: R = (0.6, 1.2)
    hedge_length_m: R = (3.0, 10.0)
    pole_spacing_m: R = (15.0, 28.0)
    sign_prob: float = 0.35
    traffic_light_prob: float = 0.15
    parked_cars: tuple[int, int] = (2, 7)
    bicycle_racks: tuple[int, int] = (0, 2)
    bikes_per_rack: tuple[int, int] = (3, 7)
    loose_bicycles: tuple[int, int] = (0, 3)
    fences: tuple[int, int] = (0, 3)
    walls: tuple[int, int] = (0, 2)
    people_in_path: tuple[int, int] = (0, 2)  # standing on the route: the operator steps around them
    people_aside: tuple[int, int] = (1, 5)
    walkers_crossing: tuple[int, int] = (1, 3)
    walkers_oncoming: tuple[int, int] = (0, 2)
    walker_yield_prob: float = 0.5  # the rest walk on whatever the robot does
    # obstacles inside the walkway, on the lane: count per 100 m of walk (Poisson), at least min_gap apart,
    # centred this far beside the lane; kinds by weight (bin: Cityscapes 'dynamic', trainId 255 = ignore;
    # bollard: pole; parked bicycle: bicycle; a group of 2-3 people standing: person)
    obstacles_per_100m: float = 8.0
    obstacle_min_gap_m: float = 8.0
    obstacle_offset_m: R = (-0.6, 0.6)
    obstacle_kinds: tuple[str, ...] = ("bin", "bollard", "bicycle", "group")
    obstacle_weights: tuple[float, ...] = (0.25, 0.2, 0.25, 0.3)
    object_clearance_m: float = 1.0  # static objects keep this ground distance from the route line
    in_path_keepout_m: float = 3.0  # people in the path stay this far from the start and the route points
    placement_tries: int = 30

    def check(self) -> None:
        """Refuse numbers that make no sense, naming the option (``campus.<field>``)."""
        f = self.sidewalk_lane_fraction
        require(0.0 < f < 1.0, "campus.sidewalk_lane_fraction", "a share of the width in (0, 1)", f)
        require(self.road_edge_offset_m > 0, "campus.road_edge_offset_m", "> 0 m", self.road_edge_offset_m)
        require(
            self.road_edge_offset_m < self.road_width_m[0],
            "campus.road_edge_offset_m",
            f"less than the narrowest road ({self.road_width_m[0]} m)",
            self.road_edge_offset_m,
        )
        require_range("campus.worn_path_half_width_m", self.worn_path_half_width_m, 0.1, unit=" m")
        p = self.walker_yield_prob
        require(0.0 <= p <= 1.0, "campus.walker_yield_prob", "a probability in [0, 1]", p)
        require(self.obstacle_min_gap_m > 0, "campus.obstacle_min_gap_m", "> 0 m", self.obstacle_min_gap_m)
        most = 100.0 / self.obstacle_min_gap_m
        d = self.obstacles_per_100m
        require(
            0.0 <= d <= most,
            "campus.obstacles_per_100m",
            f"between 0 and 100 / obstacle_min_gap_m = {most:g} (denser leaves no walkable route)",
            d,
        )
        require_range("campus.obstacle_offset_m", self.obstacle_offset_m, -1.0, 1.0, " m")
        unknown = sorted(set(self.obstacle_kinds) - set(OBSTACLE_KINDS))
        require(not unknown, "campus.obstacle_kinds", f"some of {list(OBSTACLE_KINDS)}", self.obstacle_kinds)
        w = self.obstacle_weights
        require(
            len(w) == len(self.obstacle_kinds) and min(w, default=0) >= 0 and sum(w) > 0,
            "campus.obstacle_weights",
            "one non-negative weight per obstacle kind, not all 0",
            w,
        )


OBSTACLE_KINDS = ("bin", "bollard", "bicycle", "group")
FACADES = ((0.62, 0.62, 0.60), (0.72, 0.66, 0.55), (0.80, 0.80, 0.78), (0.55, 0.33, 0.26), (0.55, 0.60, 0.65))
CAR_COLORS = (
    (0.85, 0.85, 0.85),
    (0.6, 0.62, 0.65),
    (0.08, 0.08, 0.09),
    (0.6, 0.08, 0.08),
    (0.1, 0.2, 0.5),
    (0.35, 0.35, 0.37),
)
PAVERS = ((0.60, 0.58, 0.55), (0.62, 0.42, 0.36), (0.70, 0.66, 0.56))
SHIRTS = (
    (0.8, 0.15, 0.15),
    (0.15, 0.3, 0.7),
    (0.9, 0.9, 0.9),
    (0.1, 0.1, 0.1),
    (0.9, 0.7, 0.1),
    (0.3, 0.55, 0.3),
)
TROUSERS = ((0.1, 0.1, 0.15), (0.2, 0.25, 0.4), (0.35, 0.3, 0.25), (0.05, 0.05, 0.05))


def _jitter(rng, color, amount=0.06):
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0.0, 1.0)) for c in color)


def _shade(rng, color, amount=0.1):
    """The colour scaled by one random factor (keeps greys grey)."""
    k = 1.0 + rng.uniform(-amount, amount)
    return tuple(float(np.clip(c * k, 0.0, 1.0)) for c in color)


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _count(rng, lo_hi) -> int:
    return int(rng.integers(lo_hi[0], lo_hi[1] + 1))


def _rect_points(x, y, yaw, length, width, grow=0.0, step=1.0) -> np.ndarray:
    """Sample points covering a rectangle (grown by ``grow``), spacing at most ``step``."""
    hl, hw = length / 2 + grow, width / 2 + grow
    nu, nv = max(2, int(math.ceil(2 * hl / step)) + 1), max(2, int(math.ceil(2 * hw / step)) + 1)
    u, v = np.meshgrid(np.linspace(-hl, hl, nu), np.linspace(-hw, hw, nv))
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * u.ravel() - s * v.ravel(), y + s * u.ravel() + c * v.ravel()], -1)


class _Placer:
    """Accumulates primitives and answers 'is this spot free?'."""

    def __init__(self, route: RoutePath, ground: GroundMap, rng: np.random.Generator) -> None:
        self.route, self.ground, self.rng = route, ground, rng
        self.pb = PrimitiveBuilder()
        self._cache: Primitives | None = None

    def prims(self) -> Primitives:
        if self._cache is None or len(self._cache) != len(self.pb.rows):
            self._cache = self.pb.build()
        return self._cache

    def free(
        self, pts: np.ndarray, route_clear: float, gap: float = 0.3, ground: tuple[int, ...] | None = None
    ) -> bool:
        if route_clear > 0 and self.route.distance(pts).min() < route_clear:
            return False
        if ground is not None and not np.isin(self.ground.classify(pts[:, 0], pts[:, 1]), ground).all():
            return False
        p = self.prims()
        return len(p) == 0 or p.footprint_distance(pts).min() >= gap


def _stretches(route: RoutePath) -> list[tuple[int, int]]:
    """(first, last) vertex index of each stretch between junctions."""
    ends = [0, *(int(c) for c in route.corners), len(route.points) - 1]
    return list(zip(ends[:-1], ends[1:]))


def _road(a, b, rw, color) -> GroundStrip:
    return GroundStrip(tuple(a), tuple(b), rw / 2, ROAD, color, PATTERN_ASPHALT, rw > 5.5)


def _route_strips(
    route: RoutePath, cfg: CampusConfig, rng
) -> tuple[list[GroundStrip], list[GroundStrip], list[GroundStrip]]:
    """The walkways of the route's stretches (laid around the lane by the campus rules), plus roads
    crossing its grass stretches."""
    roads, walks, crossings = [], [], []
    asphalt = _shade(rng, (0.32, 0.32, 0.33), 0.12)
    paver = _jitter(rng, _pick(rng, PAVERS), 0.04)
    dirt = _jitter(rng, (0.50, 0.42, 0.31), 0.04)
    for i0, i1 in _stretches(route):
        surface = route.surfaces[i0]
        a, b = route.points[i0], route.points[i1]
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])  # left
        e0, e1 = rng.uniform(*cfg.strip_extension_m), rng.uniform(*cfg.strip_extension_m)
        if surface == "sidewalk":
            w = rng.uniform(*cfg.sidewalk_width_m)
            off = (cfg.sidewalk_lane_fraction - 0.5) * w  # the strip's centre, left of the lane
            c0, c1 = a - u * e0 * 0.3 + n * off, b + u * e1 * 0.3 + n * off
            walks.append(GroundStrip(tuple(c0), tuple(c1), w / 2, SIDEWALK, paver, PATTERN_PAVERS))
            if rng.random() < cfg.road_beside_sidewalk_prob:
                rw = rng.uniform(*cfg.road_width_m)
                side = rng.choice([-1.0, 1.0])
                shift = n * (off + side * (w / 2 + rw / 2))
                roads.append(_road(a - u * e0 + shift, b + u * e1 + shift, rw, asphalt))
        elif surface == "road":
            rw = rng.uniform(*cfg.road_width_m)
            shift = n * (cfg.road_edge_offset_m - rw / 2)  # the lane keeps right, a fixed distance inside
            roads.append(_road(a - u * e0 - shift, b + u * e1 - shift, rw, asphalt))
            if rng.random() < cfg.sidewalk_beside_road_prob:
                w = rng.uniform(*cfg.sidewalk_width_m)
                side = rng.choice([-1.0, 1.0])
                s2 = -shift + n * side * (rw / 2 + w / 2)
                walks.append(
                    GroundStrip(
                        tuple(a - u * e0 + s2), tuple(b + u * e1 + s2), w / 2, SIDEWALK, paver, PATTERN_PAVERS
                    )
                )
        else:
            hw = rng.uniform(*cfg.worn_path_half_width_m)
            for j in range(i0, i1):
                p, q = route.points[j], route.points[j + 1]
                walks.append(GroundStrip(tuple(p), tuple(q), hw, SIDEWALK, dirt, PATTERN_DIRT))
            if rng.random() < cfg.grass_road_crossing_prob:
                rw = rng.uniform(*cfg.road_width_m)
                mid = a + (b - a) * rng.uniform(0.35, 0.65)
                half = rng.uniform(30.0, 60.0)
                crossings.append(_road(mid - n * half, mid + n * half, rw, asphalt))
    return roads, walks, crossings


BIN_COLORS = ((0.12, 0.30, 0.18), (0.25, 0.26, 0.28), (0.55, 0.45, 0.15), (0.15, 0.22, 0.45))


def _walkway_obstacles(
    route: RoutePath, pl: _Placer, rng, cfg: CampusConfig, travel, keepout_s, person, bicycle
):
    """Bins, bollards, parked bicycles and groups of people on the lane, each with a free side to pass on.

    Their number is Poisson (``obstacles_per_100m`` over the walk); none within ``in_path_keepout_m`` of the
    start or a route point, none closer than ``obstacle_min_gap_m`` to another along the lane.
    """
    n = int(rng.poisson(cfg.obstacles_per_100m * travel / 100.0)) if cfg.obstacles_per_100m > 0 else 0
    weights = np.asarray(cfg.obstacle_weights, dtype=float)
    weights = weights / weights.sum()
    lo_s, hi_s = cfg.in_path_keepout_m + 2.0, travel - 2.0
    placed: list[float] = []
    clear = 0.7  # the operator's robot radius + margin: a side line this far from everything is passable
    for _ in range(n):
        for _t in range(cfg.placement_tries):
            if hi_s <= lo_s:
                return len(placed)
            s = float(rng.uniform(lo_s, hi_s))
            if len(keepout_s) and np.abs(np.asarray(keepout_s) - s).min() < cfg.in_path_keepout_m:
                continue
            if placed and np.abs(np.asarray(placed) - s).min() < cfg.obstacle_min_gap_m:
                continue
            kind = cfg.obstacle_kinds[int(rng.choice(len(weights), p=weights))]
            nrm, yaw = route.normal_at(s), float(route.heading_at(s))
            centre = route.point_at(s) + nrm * rng.uniform(*cfg.obstacle_offset_m)
            along = np.array([math.cos(yaw), math.sin(yaw)])
            if kind == "group":
                spots = [centre + rng.uniform(-0.45, 0.45, 2) for _ in range(_count(rng, (2, 3)))]
                body = np.array(spots)
                radius = 0.25
            elif kind == "bicycle":
                spots = [centre]
                body = centre[None] + along[None] * np.linspace(-0.9, 0.9, 7)[:, None]
                radius = 0.25
            else:
                spots = [centre]
                body = centre[None]
                radius = 0.4 if kind == "bin" else 0.12
            if not pl.free(body, 0.0, gap=radius + 0.3):
                continue
            passable = False
            for o in (0.9, -0.9, 1.35, -1.35, 1.8, -1.8):
                line = route.point_at(s + np.linspace(-1.5, 1.5, 7)) + o * route.normal_at(
                    s + np.linspace(-1.5, 1.5, 7)
                )
                far = distance_to_polyline(
                    line, body if len(body) > 1 else np.vstack([body, body + 1e-6])
                ).min()
                if far >= radius + clear and pl.free(line, 0.0, gap=clear):
                    passable = True
                    break
            if not passable:
                continue
            pb = pl.pb
            if kind == "group":
                for x, y in spots:
                    person(float(x), float(y))
            elif kind == "bicycle":
                bicycle(float(centre[0]), float(centre[1]), yaw + rng.uniform(-0.15, 0.15))
            elif kind == "bin":
                pb.box(float(centre[0]), float(centre[1]), 0.0, rng.uniform(0.85, 1.05), 0.55, 0.55, yaw,
                       IGNORE_ID, _jitter(rng, _pick(rng, BIN_COLORS)), TEX_METAL)  # fmt: skip
            else:
                pb.cylinder(float(centre[0]), float(centre[1]), 0.0, rng.uniform(0.8, 1.0), 0.1, POLE,
                            _jitter(rng, (0.55, 0.55, 0.57), 0.05), TEX_METAL)  # fmt: skip
            placed.append(s)
            break
    return len(placed)


def build_campus(
    route: RoutePath,
    rng: np.random.Generator,
    lighting: Lighting,
    cfg: CampusConfig | None = None,
    *,
    travel_m: float | None = None,
    keepout_s: np.ndarray | None = None,
    camera: Camera | None = None,
    render_cfg: RenderConfig | None = None,
) -> World:
    """A campus world around ``route``.

    People in the path stand within the first ``travel_m`` metres and away from the start and from the
    route points at arclengths ``keepout_s`` (default: the turns), so the robot passes those closely.
    """
    cfg = cfg or CampusConfig()
    travel = route.length if travel_m is None else min(travel_m, route.length)
    lo = route.points.min(0) - cfg.margin_m
    hi = route.points.max(0) + cfg.margin_m
    roads, walks, crossings = _route_strips(route, cfg, rng)
    junctions = route.points[[0, *route.corners, len(route.points) - 1]]  # the stretches' ends
    headings = [math.atan2(*(junctions[i + 1] - junctions[i])[::-1]) for i in range(len(junctions) - 1)]
    asphalt = roads[0].color if roads else _shade(rng, (0.32, 0.32, 0.33), 0.12)
    extra = []
    for _ in range(_count(rng, cfg.extra_roads)):
        c = rng.uniform(lo, hi)
        h = _pick(rng, headings) + _pick(rng, (0.0, math.pi / 2))
        d = np.array([math.cos(h), math.sin(h)]) * 90.0
        rw = rng.uniform(*cfg.road_width_m)
        extra.append(
            GroundStrip(tuple(c - d), tuple(c + d), rw / 2, ROAD, asphalt, PATTERN_ASPHALT, rw > 5.5)
        )
    strips = roads + walks + crossings + extra
    ground = GroundMap(strips)
    pl = _Placer(route, ground, rng)
    pb = pl.pb

    def near_route_heading(x, y):
        d = [distance_to_polyline(np.array([[x, y]]), junctions[i : i + 2])[0] for i in range(len(headings))]
        return headings[int(np.argmin(d))]

    # buildings: first perhaps one tall building close to the route (GNSS multipath), then the rest
    n_build = _count(rng, cfg.buildings)
    want_near = rng.random() < cfg.near_route_tall_prob
    placed = 0
    for attempt in range(n_build * cfg.placement_tries):
        if placed >= n_build:
            break
        length, width = rng.uniform(*cfg.building_size_m), rng.uniform(*cfg.building_size_m)
        if want_near:
            s = rng.uniform(0.0, travel)
            yaw = float(route.heading_at(s))
            side = rng.choice([-1.0, 1.0])
            dist = rng.uniform(cfg.building_clearance_m, cfg.building_clearance_m + 8.0)
            x, y = route.point_at(s) + route.normal_at(s) * side * (dist + width / 2)
            tall = True
        else:
            x, y = rng.uniform(lo, hi)
            yaw = near_route_heading(x, y) + _pick(rng, (0.0, math.pi / 2)) + math.radians(rng.uniform(-3, 3))
            tall = rng.random() < cfg.tall_prob
        pts = _rect_points(x, y, yaw, length, width, grow=1.0)
        if not pl.free(pts, cfg.building_clearance_m, gap=2.0, ground=(TERRAIN,)):
            if want_near and attempt > cfg.placement_tries:
                want_near = False
            continue
        h = rng.uniform(*(cfg.building_tall_height_m if tall else cfg.building_low_height_m))
        pb.box(x, y, 0.0, h, length, width, yaw, BUILDING, _jitter(rng, _pick(rng, FACADES)), TEX_BUILDING)
        placed += 1
        want_near = False

    def tree(x, y):
        r_t, h_t, r_c = (
            rng.uniform(*cfg.trunk_radius_m),
            rng.uniform(*cfg.trunk_height_m),
            rng.uniform(*cfg.crown_radius_m),
        )
        pb.cylinder(
            x, y, 0.0, h_t + 0.3 * r_c, r_t, VEGETATION, _jitter(rng, (0.36, 0.27, 0.2), 0.04), TEX_BARK
        )
        green = _jitter(rng, (0.2, 0.38, 0.13), 0.05)
        pb.sphere(x, y, h_t + 0.6 * r_c, r_c, VEGETATION, green, TEX_FOLIAGE)
        if rng.random() < 0.5:
            a = rng.uniform(0, 2 * math.pi)
            pb.sphere(
                x + 0.5 * r_c * math.cos(a),
                y + 0.5 * r_c * math.sin(a),
                h_t + 0.9 * r_c,
                0.7 * r_c,
                VEGETATION,
                green,
                TEX_FOLIAGE,
            )

    # avenue trees and hedges along paved sidewalks, poles along roads
    paved = [w for w in walks if w.pattern == PATTERN_PAVERS]
    for st in paved:
        a, b = np.asarray(st.start), np.asarray(st.end)
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        n = np.array([-u[1], u[0]])
        side = rng.choice([-1.0, 1.0])
        if rng.random() < cfg.avenue_prob:
            s = rng.uniform(0, cfg.tree_spacing_m[1])
            while s < length:
                x, y = a + u * s + n * side * (st.half_width + 0.9)
                if pl.free(np.array([[x, y]]), cfg.object_clearance_m + 0.3, gap=1.0, ground=(TERRAIN,)):
                    tree(x, y)
                s += rng.uniform(*cfg.tree_spacing_m)
    for _ in range(_count(rng, cfg.hedges)):
        if not paved:
            break
        st = _pick(rng, paved)
        a, b = np.asarray(st.start), np.asarray(st.end)
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        n = np.array([-u[1], u[0]])
        hl, hw = rng.uniform(*cfg.hedge_length_m), rng.uniform(*cfg.hedge_width_m)
        s = rng.uniform(hl / 2, max(hl / 2 + 0.1, length - hl / 2))
        x, y = a + u * s + n * rng.choice([-1.0, 1.0]) * (st.half_width + 0.4 + hw / 2)
        yaw = math.atan2(u[1], u[0])
        if pl.free(
            _rect_points(x, y, yaw, hl, hw, step=0.5), cfg.object_clearance_m, gap=0.5, ground=(TERRAIN,)
        ):
            pb.box(
                x,
                y,
                0.0,
                rng.uniform(*cfg.hedge_height_m),
                hl,
                hw,
                yaw,
                VEGETATION,
                _jitter(rng, (0.18, 0.34, 0.12), 0.04),
                TEX_FOLIAGE,
            )
    for st in roads + crossings + extra:
        a, b = np.asarray(st.start), np.asarray(st.end)
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        n = np.array([-u[1], u[0]])
        side = rng.choice([-1.0, 1.0])
        s = rng.uniform(0, cfg.pole_spacing_m[1])
        while s < length:
            x, y = a + u * s + n * side * (st.half_width + 0.4)
            if pl.free(np.array([[x, y]]), cfg.object_clearance_m, gap=0.8, ground=(TERRAIN, SIDEWALK)):
                h = rng.uniform(5.0, 8.0)
                pb.cylinder(
                    x,
                    y,
                    0.0,
                    h,
                    rng.uniform(0.07, 0.12),
                    POLE,
                    _jitter(rng, (0.55, 0.55, 0.57), 0.05),
                    TEX_METAL,
                )
                yaw = math.atan2(u[1], u[0])
                if rng.random() < cfg.sign_prob:
                    pb.box(
                        x,
                        y,
                        2.0,
                        2.6,
                        0.05,
                        0.6,
                        yaw,
                        TRAFFIC_SIGN,
                        _pick(rng, ((0.1, 0.3, 0.75), (0.8, 0.1, 0.1), (0.95, 0.8, 0.1))),
                    )
                elif rng.random() < cfg.traffic_light_prob:
                    pb.box(
                        x, y, h - 1.5, h - 0.6, 0.3, 0.35, yaw, TRAFFIC_LIGHT, (0.12, 0.12, 0.12), TEX_METAL
                    )
            s += rng.uniform(*cfg.pole_spacing_m)

    # parked cars at road edges
    car_roads = roads + crossings + extra
    n_cars, tries = _count(rng, cfg.parked_cars), 0
    while n_cars > 0 and car_roads and tries < cfg.placement_tries * 4:
        tries += 1
        st = _pick(rng, car_roads)
        a, b = np.asarray(st.start), np.asarray(st.end)
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        n = np.array([-u[1], u[0]])
        x, y = a + u * rng.uniform(3, length - 3) + n * rng.choice([-1.0, 1.0]) * (st.half_width - 1.15)
        yaw = math.atan2(u[1], u[0]) + _pick(rng, (0.0, math.pi))
        if not pl.free(
            _rect_points(x, y, yaw, 4.4, 1.8, step=0.5), cfg.object_clearance_m + 0.3, gap=0.8, ground=(ROAD,)
        ):
            continue
        col = _jitter(rng, _pick(rng, CAR_COLORS), 0.04)
        c, s = math.cos(yaw), math.sin(yaw)
        pb.box(x, y, 0.2, 0.95, 4.3, 1.75, yaw, CAR, col, TEX_METAL)
        pb.box(x - 0.2 * c, y - 0.2 * s, 0.95, 1.45, 2.3, 1.55, yaw, CAR, (0.12, 0.14, 0.17), TEX_GLASS)
        for fa in (-1.35, 1.35):
            for fb in (-0.78, 0.78):
                pb.box(
                    x + fa * c - fb * s,
                    y + fa * s + fb * c,
                    0.0,
                    0.6,
                    0.62,
                    0.22,
                    yaw,
                    CAR,
                    (0.05, 0.05, 0.05),
                    TEX_METAL,
                )
        n_cars -= 1

    def bicycle(x, y, yaw):
        frame = _pick(
            rng, ((0.1, 0.1, 0.1), (0.7, 0.1, 0.1), (0.2, 0.3, 0.6), (0.85, 0.85, 0.85), (0.2, 0.4, 0.2))
        )
        c, s = math.cos(yaw), math.sin(yaw)
        for f in (-0.52, 0.52):
            pb.box(x + f * c, y + f * s, 0.0, 0.66, 0.66, 0.05, yaw, BICYCLE, (0.08, 0.08, 0.08), TEX_METAL)
        pb.box(x, y, 0.78, 0.84, 1.0, 0.05, yaw, BICYCLE, frame, TEX_METAL)
        pb.box(x + 0.45 * c, y + 0.45 * s, 0.95, 1.0, 0.05, 0.5, yaw, BICYCLE, (0.1, 0.1, 0.1), TEX_METAL)

    for _ in range(_count(rng, cfg.bicycle_racks)):
        for _t in range(cfg.placement_tries):
            s = rng.uniform(0, route.length)
            side = rng.choice([-1.0, 1.0])
            base = route.point_at(s) + route.normal_at(s) * side * rng.uniform(2.5, 5.0)
            along = np.array([math.cos(route.heading_at(s)), math.sin(route.heading_at(s))])
            k = _count(rng, cfg.bikes_per_rack)
            yaw = float(route.heading_at(s)) + math.pi / 2
            spots = [base + along * 0.65 * (j - (k - 1) / 2) for j in range(k)]
            pts = np.vstack([_rect_points(px, py, yaw, 1.8, 0.4, step=0.4) for px, py in spots])
            if pl.free(pts, cfg.object_clearance_m, gap=0.4, ground=(TERRAIN, SIDEWALK)):
                for px, py in spots:
                    bicycle(px, py, yaw + rng.uniform(-0.1, 0.1))
                break
    for _ in range(_count(rng, cfg.loose_bicycles)):
        for _t in range(cfg.placement_tries):
            x, y = rng.uniform(lo, hi)
            yaw = rng.uniform(-math.pi, math.pi)
            if pl.free(_rect_points(x, y, yaw, 1.8, 0.4, step=0.4), cfg.object_clearance_m + 0.5, gap=0.5):
                bicycle(x, y, yaw)
                break

    # fences and walls beside the route, on grass
    for cls, count, height, thick in (
        (FENCE, cfg.fences, (1.0, 1.4), 0.05),
        (WALL, cfg.walls, (1.0, 2.0), 0.25),
    ):
        for _ in range(_count(rng, count)):
            for _t in range(cfg.placement_tries):
                s = rng.uniform(0, route.length)
                yaw = float(route.heading_at(s))
                length = rng.uniform(6.0, 20.0)
                x, y = route.point_at(s) + route.normal_at(s) * rng.choice([-1.0, 1.0]) * rng.uniform(
                    3.0, 7.0
                )
                if pl.free(
                    _rect_points(x, y, yaw, length, thick, step=0.5),
                    cfg.object_clearance_m + 1.0,
                    gap=0.5,
                    ground=(TERRAIN,),
                ):
                    color = (0.45, 0.45, 0.42) if cls == FENCE else _jitter(rng, (0.62, 0.6, 0.56))
                    pb.box(
                        x,
                        y,
                        0.0,
                        rng.uniform(*height),
                        length,
                        thick,
                        yaw,
                        cls,
                        color,
                        TEX_METAL if cls == FENCE else 0,
                    )
                    break

    # grass trees last (fill-in)
    for _ in range(_count(rng, cfg.grass_trees)):
        for _t in range(cfg.placement_tries):
            x, y = rng.uniform(lo, hi)
            if pl.free(np.array([[x, y]]), cfg.object_clearance_m + 0.5, gap=2.5, ground=(TERRAIN,)):
                tree(x, y)
                break

    # people: aside, then in the path (away from the start and the route points)
    def person(x, y):
        add_person(
            pb,
            x,
            y,
            rng.uniform(1.55, 1.85),
            _jitter(rng, _pick(rng, SHIRTS)),
            _jitter(rng, _pick(rng, TROUSERS)),
        )

    for _ in range(_count(rng, cfg.people_aside)):
        for _t in range(cfg.placement_tries):
            s = rng.uniform(0, route.length)
            x, y = route.point_at(s) + route.normal_at(s) * rng.choice([-1.0, 1.0]) * rng.uniform(1.3, 4.0)
            if pl.free(np.array([[x, y]]), 1.2, gap=0.6):
                person(x, y)
                break
    turns = route.turn_s if keepout_s is None else np.asarray(keepout_s, dtype=float)
    for _ in range(_count(rng, cfg.people_in_path)):
        for _t in range(cfg.placement_tries):
            lo_s, hi_s = cfg.in_path_keepout_m, travel - 2.0
            if hi_s <= lo_s:
                break
            s = rng.uniform(lo_s, hi_s)
            if len(turns) and np.abs(turns - s).min() < cfg.in_path_keepout_m:
                continue
            nrm = route.normal_at(s)
            x, y = route.point_at(s) + nrm * rng.uniform(-0.25, 0.25)
            sides = [route.point_at(s) + nrm * o for o in (-1.3, 1.3)]
            side_free = [pl.free(np.array([p]), 0.0, gap=0.9) for p in sides]
            if any(side_free) and pl.free(np.array([[x, y]]), 0.0, gap=1.0):
                person(float(x), float(y))
                break
    n_obstacles = _walkway_obstacles(route, pl, rng, cfg, travel, turns, person, bicycle)
    walkers = []
    for kind, count in (("crossing", cfg.walkers_crossing), ("oncoming", cfg.walkers_oncoming)):
        for _ in range(_count(rng, count)):
            for _t in range(cfg.placement_tries):
                s = rng.uniform(cfg.in_path_keepout_m, max(cfg.in_path_keepout_m + 0.1, travel))
                if kind == "crossing" and len(turns) and np.abs(turns - s).min() < cfg.in_path_keepout_m:
                    continue
                nrm = route.normal_at(s)
                p0 = route.point_at(s)
                if kind == "crossing":
                    half = rng.uniform(4.0, 7.0)
                    a, b = p0 - nrm * half, p0 + nrm * half
                else:
                    ends = np.concatenate([[0.0], route.turn_s, [route.length]])
                    k = int(np.clip(np.searchsorted(ends, s) - 1, 0, len(ends) - 2))
                    s0, s1 = ends[k], ends[k + 1]  # the stretch between junctions
                    off = nrm * rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 1.8)
                    a, b = route.point_at(s0 + 1.0) + off, route.point_at(s1 - 1.0) + off
                line = a[None] + (b - a)[None] * np.linspace(0, 1, 25)[:, None]
                if np.linalg.norm(b - a) > 2.0 and pl.free(line, 0.0, gap=0.6):
                    walkers.append(
                        Walker(
                            tuple(float(v) for v in a),
                            tuple(float(v) for v in b),
                            float(rng.uniform(1.0, 1.4)),
                            float(rng.uniform(0.0, 2 * float(np.linalg.norm(b - a)))),
                            float(rng.uniform(1.55, 1.85)),
                            _jitter(rng, _pick(rng, SHIRTS)),
                            _jitter(rng, _pick(rng, TROUSERS)),
                            bool(rng.random() < cfg.walker_yield_prob),
                        )
                    )
                    break

    terrain = _jitter(rng, (0.30, 0.45, 0.17), 0.03)
    world = World(
        pl.prims(),
        strips,
        lighting,
        walkers,
        terrain_color=terrain,
        texture_seed=int(rng.integers(2**31)),
        shadow_bounds=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
        camera=camera,
        render_cfg=render_cfg,
    )
    world.walkway_obstacles = n_obstacles
    return world

"""Analytic scene primitives (boxes with a yaw, vertical cylinders, spheres) and their ray tests.

All intersection functions broadcast: the ray origin and direction components may be scalars or
arrays of one shape. They return the ray parameter t of the first hit in front of the origin (inf
for a miss); with unit directions t is the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

BOX, CYLINDER, SPHERE = 0, 1, 2
# texture kinds used by the shader
TEX_PLAIN, TEX_BUILDING, TEX_FOLIAGE, TEX_BARK, TEX_GLASS, TEX_CLOTH, TEX_METAL = range(7)

# Cityscapes trainIds (the on-disk seg labels; the loader adds 1)
ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE, TRAFFIC_LIGHT, TRAFFIC_SIGN = range(8)
VEGETATION, TERRAIN, SKY, PERSON, RIDER, CAR, TRUCK, BUS, TRAIN, MOTORCYCLE, BICYCLE = range(8, 19)

_EPS = 1e-9


def _safe(d):
    """Directions with exact zeros nudged, so slab divisions stay finite."""
    return np.where(np.abs(d) < _EPS, _EPS, d)


def box_t(ox, oy, oz, dx, dy, dz, cx, cy, cz, hx, hy, hz, yaw):
    """Ray vs box of half sizes (hx, hy, hz) centred at (cx, cy, cz), rotated by ``yaw`` about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    px, py, pz = ox - cx, oy - cy, oz - cz
    lox, loy = c * px + s * py, -s * px + c * py
    ldx, ldy = _safe(c * dx + s * dy), _safe(-s * dx + c * dy)
    ldz = _safe(dz)
    ax, bx = (-hx - lox) / ldx, (hx - lox) / ldx
    ay, by = (-hy - loy) / ldy, (hy - loy) / ldy
    az, bz = (-hz - pz) / ldz, (hz - pz) / ldz
    near = np.maximum(np.maximum(np.minimum(ax, bx), np.minimum(ay, by)), np.minimum(az, bz))
    far = np.minimum(np.minimum(np.maximum(ax, bx), np.maximum(ay, by)), np.maximum(az, bz))
    return np.where((far >= near) & (near > 0), near, np.inf)


def cylinder_t(ox, oy, oz, dx, dy, dz, cx, cy, z0, z1, r):
    """Ray vs vertical cylinder (axis through (cx, cy), z in [z0, z1]) with its top cap."""
    px, py = ox - cx, oy - cy
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - r * r
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t_side = (-b - root) / np.maximum(a, _EPS)
    z_side = oz + t_side * dz
    side_ok = (disc >= 0) & (a > _EPS) & (t_side > 0) & (z_side >= z0) & (z_side <= z1)
    t_cap = (z1 - oz) / _safe(dz)
    qx, qy = px + t_cap * dx, py + t_cap * dy
    cap_ok = (t_cap > 0) & (qx * qx + qy * qy <= r * r)
    return np.minimum(np.where(side_ok, t_side, np.inf), np.where(cap_ok, t_cap, np.inf))


def sphere_t(ox, oy, oz, dx, dy, dz, cx, cy, cz, r):
    """Ray (unit direction) vs sphere."""
    px, py, pz = ox - cx, oy - cy, oz - cz
    b = px * dx + py * dy + pz * dz
    c = px * px + py * py + pz * pz - r * r
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


@dataclass
class Primitives:
    """A struct of arrays of P primitives.

    ``center``: box centre / cylinder (x, y, mid z) / sphere centre; ``size``: box half sizes, cylinder
    (r, r, half height), sphere (r, r, r); ``yaw`` only for boxes; ``cls`` trainId; ``color`` RGB 0..1.
    """

    kind: np.ndarray
    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    cls: np.ndarray
    color: np.ndarray
    texture: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    @staticmethod
    def empty() -> Primitives:
        return PrimitiveBuilder().build()

    @staticmethod
    def concat(parts: list[Primitives]) -> Primitives:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Primitives.empty()
        return Primitives(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    @property
    def zmin(self) -> np.ndarray:
        return self.center[:, 2] - self.size[:, 2]

    @property
    def zmax(self) -> np.ndarray:
        return self.center[:, 2] + self.size[:, 2]

    def bounding_radius(self) -> np.ndarray:
        """Radius of a sphere about ``center`` that encloses each primitive."""
        return np.sqrt((self.size**2).sum(-1))

    def corners(self) -> np.ndarray:
        """P x 8 x 3 corners of each primitive's bounding box (oriented for boxes)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        local = signs[None] * self.size[:, None, :]
        yaw = np.where(self.kind == BOX, self.yaw, 0.0)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        return np.stack([x, y, local[..., 2]], -1) + self.center[:, None, :]

    def ray_t(self, i: int, ox, oy, oz, dx, dy, dz):
        """Ray parameter of primitive ``i`` for the given rays."""
        k = int(self.kind[i])
        cx, cy, cz = (float(v) for v in self.center[i])
        sx, sy, sz = (float(v) for v in self.size[i])
        if k == BOX:
            return box_t(ox, oy, oz, dx, dy, dz, cx, cy, cz, sx, sy, sz, float(self.yaw[i]))
        if k == CYLINDER:
            return cylinder_t(ox, oy, oz, dx, dy, dz, cx, cy, cz - sz, cz + sz, sx)
        return sphere_t(ox, oy, oz, dx, dy, dz, cx, cy, cz, sx)

    def normals(self, ids: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Outward unit normals at hit points ``pts`` (n x 3) on primitives ``ids`` (n,)."""
        n = np.zeros_like(pts)
        kind = self.kind[ids]
        c = self.center[ids]
        sz = self.size[ids]
        rel = pts - c
        m = kind == BOX
        if m.any():
            yaw = self.yaw[ids[m]]
            cs, sn = np.cos(yaw), np.sin(yaw)
            lx = cs * rel[m, 0] + sn * rel[m, 1]
            ly = -sn * rel[m, 0] + cs * rel[m, 1]
            loc = np.stack([lx, ly, rel[m, 2]], -1)
            face = np.argmax(np.abs(loc) / sz[m], axis=1)
            nl = np.zeros_like(loc)
            nl[np.arange(len(face)), face] = np.sign(loc[np.arange(len(face)), face])
            n[m, 0] = cs * nl[:, 0] - sn * nl[:, 1]
            n[m, 1] = sn * nl[:, 0] + cs * nl[:, 1]
            n[m, 2] = nl[:, 2]
        m = kind == CYLINDER
        if m.any():
            radial = np.hypot(rel[m, 0], rel[m, 1])
            cap = (rel[m, 2] >= sz[m, 2] - 1e-3) & (radial < sz[m, 0] * 0.999)
            inv = 1.0 / np.maximum(radial, 1e-9)
            n[m, 0] = np.where(cap, 0.0, rel[m, 0] * inv)
            n[m, 1] = np.where(cap, 0.0, rel[m, 1] * inv)
            n[m, 2] = np.where(cap, 1.0, 0.0)
        m = kind == SPHERE
        if m.any():
            n[m] = rel[m] / sz[m, :1]
        return n

    def footprint_distance(self, points: np.ndarray) -> np.ndarray:
        """M x P distance on the ground from points (M x 2) to each primitive's footprint (0 inside)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        rel = p[:, None, :] - self.center[None, :, :2]
        is_box = self.kind == BOX
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        lx = c * rel[..., 0] + s * rel[..., 1]
        ly = -s * rel[..., 0] + c * rel[..., 1]
        d_box = np.hypot(
            np.maximum(np.abs(lx) - self.size[:, 0], 0.0), np.maximum(np.abs(ly) - self.size[:, 1], 0.0)
        )
        d_round = np.maximum(np.hypot(rel[..., 0], rel[..., 1]) - self.size[:, 0], 0.0)
        return np.where(is_box[None], d_box, d_round)

    def select(self, mask: np.ndarray) -> Primitives:
        return Primitives(*(getattr(self, f)[mask] for f in _FIELDS))


_FIELDS = ("kind", "center", "size", "yaw", "cls", "color", "texture")


@dataclass
class PrimitiveBuilder:
    """Collects primitives, then ``build()`` packs them into a ``Primitives``."""

    rows: list[tuple] = field(default_factory=list)

    def box(self, x, y, z0, z1, length, width, yaw, cls, color, texture=TEX_PLAIN) -> None:
        """A box with its base at z0, top at z1, ``length`` along ``yaw`` and ``width`` across."""
        self.rows.append(
            (BOX, (x, y, (z0 + z1) / 2), (length / 2, width / 2, (z1 - z0) / 2), yaw, cls, color, texture)
        )

    def cylinder(self, x, y, z0, z1, r, cls, color, texture=TEX_PLAIN) -> None:
        self.rows.append((CYLINDER, (x, y, (z0 + z1) / 2), (r, r, (z1 - z0) / 2), 0.0, cls, color, texture))

    def sphere(self, x, y, z, r, cls, color, texture=TEX_PLAIN) -> None:
        self.rows.append((SPHERE, (x, y, z), (r, r, r), 0.0, cls, color, texture))

    def extend(self, other: PrimitiveBuilder) -> None:
        self.rows.extend(other.rows)

    def build(self) -> Primitives:
        r = self.rows
        return Primitives(
            kind=np.array([v[0] for v in r], dtype=np.int8),
            center=np.array([v[1] for v in r], dtype=float).reshape(-1, 3),
            size=np.array([v[2] for v in r], dtype=float).reshape(-1, 3),
            yaw=np.array([v[3] for v in r], dtype=float),
            cls=np.array([v[4] for v in r], dtype=np.uint8),
            color=np.array([v[5] for v in r], dtype=np.float32).reshape(-1, 3),
            texture=np.array([v[6] for v in r], dtype=np.int8),
        )


@dataclass(frozen=True)
class Footprint:
    """The robot's rectangle on the ground: centre (x, y), heading ``yaw`` (CCW from east)."""

    x: float
    y: float
    yaw: float
    length: float = 0.70
    width: float = 0.31


def footprint_collides(fp: Footprint, prims: Primitives, max_height: float = 0.45) -> bool:
    """True when the footprint overlaps the footprint of a primitive reaching below ``max_height``."""
    low = prims.zmin < max_height
    if not low.any():
        return False
    p = prims.select(low)
    hl, hw = fp.length / 2, fp.width / 2
    c, s = math.cos(fp.yaw), math.sin(fp.yaw)
    rel = p.center[:, :2] - np.array([fp.x, fp.y])
    # round footprints: distance from the circle centre to the rectangle
    lx, ly = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
    d_rect = np.hypot(np.maximum(np.abs(lx) - hl, 0.0), np.maximum(np.abs(ly) - hw, 0.0))
    round_hit = (p.kind != BOX) & (d_rect < p.size[:, 0])
    # boxes: separating axis test on the four edge normals
    u1 = np.array([c, s])
    u2 = np.array([-s, c])
    bc, bs = np.cos(p.yaw), np.sin(p.yaw)
    v1 = np.stack([bc, bs], -1)
    v2 = np.stack([-bs, bc], -1)
    sep = np.zeros(len(p), dtype=bool)
    for ax in (np.broadcast_to(u1, v1.shape), np.broadcast_to(u2, v1.shape), v1, v2):
        dist = np.abs((rel * ax).sum(-1))
        r_fp = hl * np.abs((ax * u1).sum(-1)) + hw * np.abs((ax * u2).sum(-1))
        r_box = p.size[:, 0] * np.abs((ax * v1).sum(-1)) + p.size[:, 1] * np.abs((ax * v2).sum(-1))
        sep |= dist > r_fp + r_box
    box_hit = (p.kind == BOX) & ~sep
    return bool((round_hit | box_hit).any())

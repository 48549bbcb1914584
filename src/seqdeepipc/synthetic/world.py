"""The synthetic world: a flat ground with a class/texture map, analytic primitives, people and a sky.

``World.render(pose)`` ray-casts one camera pose: every pixel's label, range and colour come from the
same ray, so RGB, depth and segmentation are pixel-aligned. World frame: x east, y north, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from seqdeepipc.synthetic.camera import Camera, CameraPose
from seqdeepipc.synthetic.scene import (
    BOX,
    PERSON,
    SKY,
    TERRAIN,
    TEX_BARK,
    TEX_BUILDING,
    TEX_CLOTH,
    TEX_FOLIAGE,
    TEX_GLASS,
    Footprint,
    PrimitiveBuilder,
    Primitives,
    footprint_collides,
)
from seqdeepipc.synthetic.sensors import TallBuilding

PATTERN_TERRAIN, PATTERN_ASPHALT, PATTERN_PAVERS, PATTERN_DIRT = 0, 1, 2, 3  # dirt: a path worn across grass


@dataclass(frozen=True)
class GroundStrip:
    """A straight strip of ground (road or sidewalk) with square caps half its width long."""

    start: tuple[float, float]
    end: tuple[float, float]
    half_width: float
    cls: int  # trainId: ROAD or SIDEWALK
    color: tuple[float, float, float]
    pattern: int = PATTERN_ASPHALT
    markings: bool = False  # dashed centre line and edge lines (roads)


class GroundMap:
    """Classifies ground points by strips; later strips are drawn over earlier ones."""

    def __init__(self, strips: list[GroundStrip] | tuple[GroundStrip, ...] = ()) -> None:
        self.strips = list(strips)
        self._geom = []
        for s in self.strips:
            a, b = np.asarray(s.start, dtype=float), np.asarray(s.end, dtype=float)
            length = float(np.hypot(*(b - a)))
            u = (b - a) / max(length, 1e-9)
            self._geom.append((a, u, np.array([-u[1], u[0]]), length))

    def info(self, x, y):
        """Ground trainId, strip index (-1 = terrain), along/across strip coordinates at (x, y)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        cls = np.full(x.shape, TERRAIN, dtype=np.uint8)
        idx = np.full(x.shape, -1, dtype=np.int16)
        along = np.zeros(x.shape)
        across = np.zeros(x.shape)
        for k, (s, (a, u, nrm, length)) in enumerate(zip(self.strips, self._geom)):
            rx, ry = x - a[0], y - a[1]
            al = rx * u[0] + ry * u[1]
            ac = rx * nrm[0] + ry * nrm[1]
            inside = (np.abs(ac) <= s.half_width) & (al >= -s.half_width) & (al <= length + s.half_width)
            cls[inside] = s.cls
            idx[inside] = k
            along[inside] = al[inside]
            across[inside] = ac[inside]
        return cls, idx, along, across

    def classify(self, x, y) -> np.ndarray:
        return self.info(x, y)[0]


@dataclass(frozen=True)
class Walker:
    """A person walking back and forth between ``a`` and ``b`` (metres, world frame)."""

    a: tuple[float, float]
    b: tuple[float, float]
    speed: float
    phase_m: float = 0.0
    height: float = 1.7
    shirt: tuple[float, float, float] = (0.6, 0.2, 0.2)
    trousers: tuple[float, float, float] = (0.15, 0.15, 0.25)
    yields: bool = True  # False: walks on whatever the robot does

    def position(self, time: float) -> np.ndarray:
        a, b = np.asarray(self.a, dtype=float), np.asarray(self.b, dtype=float)
        length = float(np.hypot(*(b - a)))
        if length < 1e-6:
            return a
        u = (self.phase_m + self.speed * time) % (2.0 * length)
        u = u if u <= length else 2.0 * length - u
        return a + (b - a) * (u / length)


SKIN = (0.78, 0.6, 0.48)


@dataclass(frozen=True)
class CrowdConfig:
    """How people react to the robot: they wait when it is in their way and turn back after a while; those
    who do not yield (``Walker.yields``) keep walking until they would bump into it."""

    look_ahead_s: float = 0.6  # a walker checks where it will be this far ahead
    personal_space_m: float = 1.1  # ... and waits if the robot is closer than this to that spot
    contact_m: float = 0.75  # one who does not yield walks on until he would bump into the robot
    max_wait_s: float = 3.0  # then walks back the way it came


class Crowd:
    """Per-walker clocks; pass ``crowd.clock`` as ``time`` to ``World.render`` / ``clearance``."""

    def __init__(self, walkers: list[Walker] | tuple[Walker, ...], cfg: CrowdConfig | None = None) -> None:
        self.walkers = list(walkers)
        self.cfg = cfg or CrowdConfig()
        self.clock = np.zeros(len(self.walkers))
        self._dir = np.ones(len(self.walkers))
        self._wait = np.zeros(len(self.walkers))

    def step(self, dt: float, robot_xy) -> None:
        c = self.cfg
        r = np.asarray(robot_xy, dtype=float)
        for i, w in enumerate(self.walkers):
            ahead = w.position(self.clock[i] + self._dir[i] * c.look_ahead_s)
            space = c.personal_space_m if w.yields else c.contact_m
            if float(np.hypot(*(ahead - r))) < space:
                self._wait[i] += dt
                if self._wait[i] > c.max_wait_s:
                    self._dir[i] = -self._dir[i]
                    self._wait[i] = 0.0
                continue
            self._wait[i] = 0.0
            self.clock[i] += self._dir[i] * dt


def add_person(pb: PrimitiveBuilder, x: float, y: float, height: float, shirt, trousers, skin=SKIN) -> None:
    """A person as legs + torso cylinders and a head sphere (all labelled person)."""
    k = height / 1.7
    pb.cylinder(x, y, 0.0, 0.86 * k, 0.15 * k, PERSON, trousers, TEX_CLOTH)
    pb.cylinder(x, y, 0.86 * k, 1.45 * k, 0.2 * k, PERSON, shirt, TEX_CLOTH)
    pb.sphere(x, y, 1.57 * k, 0.115 * k, PERSON, skin, TEX_CLOTH)


@dataclass(frozen=True)
class Lighting:
    """Sun direction (unit, towards the sun), light levels and sky colours of one condition."""

    condition: str
    sun: tuple[float, float, float]
    ambient: float
    diffuse: float
    shadows: bool
    sky_zenith: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    cloud_cover: float  # 0..1
    cloud_color: tuple[float, float, float]


@dataclass(frozen=True)
class LightingConfig:
    """Ranges from which each route's sunny or cloudy light is drawn."""

    sun_elevation_deg: tuple[float, float] = (25.0, 65.0)
    sunny_ambient: float = 0.38
    sunny_diffuse: float = 0.85
    sunny_shadows: bool = True
    sunny_cloud_cover: tuple[float, float] = (0.0, 0.35)
    cloudy_ambient: float = 0.78
    cloudy_diffuse: float = 0.22
    cloudy_cloud_cover: tuple[float, float] = (0.6, 1.0)

    def make(self, condition: str, rng: np.random.Generator) -> Lighting:
        """The light of one route under ``condition`` ('sunny' or 'cloudy')."""
        az = rng.uniform(-math.pi, math.pi)
        if condition == "sunny":
            el = math.radians(rng.uniform(*self.sun_elevation_deg))
            return Lighting(
                "sunny",
                (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)),
                self.sunny_ambient,
                self.sunny_diffuse,
                self.sunny_shadows,
                (0.22, 0.42, 0.80),
                (0.68, 0.80, 0.94),
                float(rng.uniform(*self.sunny_cloud_cover)),
                (0.96, 0.96, 0.97),
            )
        if condition == "cloudy":
            el = math.radians(70.0)
            return Lighting(
                "cloudy",
                (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)),
                self.cloudy_ambient,
                self.cloudy_diffuse,
                False,
                (0.66, 0.68, 0.72),
                (0.80, 0.82, 0.84),
                float(rng.uniform(*self.cloudy_cloud_cover)),
                (0.58, 0.60, 0.64),
            )
        raise ValueError(f"condition must be 'sunny' or 'cloudy', got {condition!r}")


@dataclass(frozen=True)
class RenderConfig:
    """Shading and culling knobs."""

    max_distance_m: float = 160.0  # primitives farther than this are not drawn
    texture_fade_m: float = 25.0  # fine texture contrast fades with range (no far aliasing)
    haze_m: float = 450.0
    shadow_cell_m: float = 0.1
    shadow_max_length_m: float = 40.0
    shadow_softness_px: int = 3
    noise_tile: int = 256  # texels per side of the periodic noise tiles (power of two)


def _periodic_noise(rng: np.random.Generator, n: int, sigma_px: float) -> np.ndarray:
    """Unit-variance periodic Gaussian-filtered noise tile (n x n float32)."""
    f = np.fft.fft2(rng.standard_normal((n, n)))
    k = np.fft.fftfreq(n)
    kk = k[:, None] ** 2 + k[None, :] ** 2
    out = np.real(np.fft.ifft2(f * np.exp(-2.0 * (math.pi * sigma_px) ** 2 * kk)))
    out -= out.mean()
    return (out / max(out.std(), 1e-9)).astype(np.float32)


class World:
    """A renderable campus: ground strips, static primitives, walkers, lighting."""

    def __init__(
        self,
        static: Primitives | None = None,
        strips: list[GroundStrip] | tuple[GroundStrip, ...] = (),
        lighting: Lighting | None = None,
        walkers: list[Walker] | tuple[Walker, ...] = (),
        *,
        terrain_color: tuple[float, float, float] = (0.30, 0.45, 0.17),
        texture_seed: int = 0,
        shadow_bounds: tuple[float, float, float, float] | None = None,
        camera: Camera | None = None,
        render_cfg: RenderConfig | None = None,
    ) -> None:
        self.static = static if static is not None else Primitives.empty()
        self.strips = list(strips)
        self.lighting = lighting or LightingConfig().make("cloudy", np.random.default_rng(0))
        self.walkers = list(walkers)
        self.walkway_obstacles = 0  # obstacles placed on the lane (build_campus counts them)
        self.terrain_color = np.asarray(terrain_color, dtype=np.float32)
        self.camera = camera or Camera()
        self.cfg = render_cfg or RenderConfig()
        trng = np.random.default_rng(texture_seed)
        n = self.cfg.noise_tile
        if n & (n - 1):
            raise ValueError(f"render noise_tile must be a power of two, got {n}")
        self._fine = _periodic_noise(trng, n, 1.0)
        self._coarse = _periodic_noise(trng, n, 6.0)
        self._coarse2 = _periodic_noise(trng, n, 12.0)
        self._static_corners = self.static.corners()
        self.ground = GroundMap(self.strips)
        self._shadow = None
        if self.lighting.shadows and shadow_bounds is not None:
            self._shadow = self._shadow_raster(shadow_bounds)

    # ----------------------------------------------------------------------------------- content
    def primitives_at(self, time=0.0) -> Primitives:
        """Static primitives plus the walkers at ``time``: seconds, or one clock per walker (``Crowd``)."""
        if not self.walkers:
            return self.static
        clocks = np.broadcast_to(np.asarray(time, dtype=float), (len(self.walkers),))
        pb = PrimitiveBuilder()
        for w, t in zip(self.walkers, clocks):
            x, y = w.position(float(t))
            add_person(pb, float(x), float(y), w.height, w.shirt, w.trousers)
        return Primitives.concat([self.static, pb.build()])

    def tall_buildings(self, min_height: float = 0.0) -> list[TallBuilding]:
        """Building boxes at least ``min_height`` tall (for the GNSS multipath model)."""
        p = self.static
        out = []
        for i in np.nonzero((p.kind == BOX) & (p.cls == 2) & (p.zmax >= min_height))[0]:
            c, s = p.center[i], p.size[i]
            out.append(
                TallBuilding(
                    float(c[0]), float(c[1]), float(s[0]), float(s[1]), float(p.yaw[i]), float(p.zmax[i])
                )
            )
        return out

    # ----------------------------------------------------------------------------------- queries
    def ground_info(self, x, y):
        """Ground trainId, strip index (-1 = terrain), along/across strip coordinates at (x, y)."""
        return self.ground.info(x, y)

    def ground_class(self, x, y) -> np.ndarray:
        """Cityscapes trainId of the ground at (x, y): road 0, sidewalk 1 or terrain 9."""
        return self.ground_info(x, y)[0]

    def on_rough(self, x, y) -> np.ndarray:
        """True on grass and on paths worn across it (where the gait shakes more and people walk slower)."""
        cls, idx, _, _ = self.ground_info(x, y)
        dirt = np.array([s.pattern == PATTERN_DIRT for s in self.strips] + [False], dtype=bool)
        return (cls == TERRAIN) | dirt[idx]  # idx -1 (terrain) reads the trailing False

    def clearance(self, points, time=0.0, max_height: float = 0.45) -> np.ndarray:
        """Ground distance from each point (M x 2) to the nearest obstacle reaching below ``max_height``."""
        p = self.primitives_at(time)
        low = p.zmin < max_height
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if not low.any():
            return np.full(len(pts), np.inf)
        return p.select(low).footprint_distance(pts).min(axis=1)

    def walkable(self, x, y, time=0.0) -> np.ndarray:
        """True where the ground at (x, y) is free of obstacles (roads, sidewalks and grass are walkable)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return (self.clearance(np.stack([x.ravel(), y.ravel()], -1), time) > 0).reshape(x.shape)

    def collides(self, footprint: Footprint, time=0.0, max_height: float = 0.45) -> bool:
        """True when the robot footprint overlaps an obstacle reaching below ``max_height``."""
        return footprint_collides(footprint, self.primitives_at(time), max_height)

    # ----------------------------------------------------------------------------------- shadows
    def _shadow_raster(self, bounds) -> dict:
        x0, y0, x1, y1 = bounds
        cs = self.cfg.shadow_cell_m
        nx, ny = int(math.ceil((x1 - x0) / cs)), int(math.ceil((y1 - y0) / cs))
        lit = np.ones((ny, nx), dtype=np.float32)
        sx, sy, sz = self.lighting.sun
        if sz > 0.05:
            p = self.static
            for i in range(len(p)):
                c = self._static_corners[i]
                length = np.minimum(c[:, 2] / sz, self.cfg.shadow_max_length_m)
                proj = c[:, :2] - np.stack([sx * length, sy * length], -1)
                allx = np.concatenate([c[:, 0], proj[:, 0]])
                ally = np.concatenate([c[:, 1], proj[:, 1]])
                i0, i1 = max(0, int((allx.min() - x0) / cs)), min(nx, int((allx.max() - x0) / cs) + 2)
                j0, j1 = max(0, int((ally.min() - y0) / cs)), min(ny, int((ally.max() - y0) / cs) + 2)
                if i1 <= i0 or j1 <= j0:
                    continue
                gx = x0 + (np.arange(i0, i1) + 0.5) * cs
                gy = y0 + (np.arange(j0, j1) + 0.5) * cs
                ox, oy = np.meshgrid(gx, gy)
                hit = np.isfinite(p.ray_t(i, ox, oy, 0.01, sx, sy, sz))
                lit[j0:j1, i0:i1][hit] = 0.0
        k = self.cfg.shadow_softness_px
        if k > 1:
            lit = cv2.blur(lit, (k, k))
        return {"x0": x0, "y0": y0, "cell": cs, "lit": lit}

    def _lit(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self._shadow is None:
            return np.ones(x.shape, dtype=np.float32)
        sh = self._shadow
        ix = np.floor((x - sh["x0"]) / sh["cell"]).astype(np.int64)
        iy = np.floor((y - sh["y0"]) / sh["cell"]).astype(np.int64)
        ny, nx = sh["lit"].shape
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.ones(x.shape, dtype=np.float32)
        out[ok] = sh["lit"][iy[ok], ix[ok]]
        return out

    # ----------------------------------------------------------------------------------- textures
    def _noise(self, tile: np.ndarray, x, y, texel: float) -> np.ndarray:
        """Bilinear lookup of a periodic noise tile at world coordinates with ``texel`` metres per texel."""
        n = tile.shape[0]
        fx, fy = np.asarray(x) / texel, np.asarray(y) / texel
        ix, iy = np.floor(fx), np.floor(fy)
        ax, ay = (fx - ix).astype(np.float32), (fy - iy).astype(np.float32)
        ix, iy = ix.astype(np.int64) & (n - 1), iy.astype(np.int64) & (n - 1)
        jx, jy = (ix + 1) & (n - 1), (iy + 1) & (n - 1)
        top = tile[iy, ix] * (1 - ax) + tile[iy, jx] * ax
        bot = tile[jy, ix] * (1 - ax) + tile[jy, jx] * ax
        return top * (1 - ay) + bot * ay

    def _ground_albedo(self, x, y, rng_m, cls, idx, along, across) -> np.ndarray:
        fade = np.exp(-rng_m / self.cfg.texture_fade_m).astype(np.float32)
        fine = self._noise(self._fine, x, y, 0.04) * fade
        coarse = self._noise(self._coarse, x, y, 0.25)
        out = np.empty(x.shape + (3,), dtype=np.float32)
        # grass with soil patches and yellowish variation
        g = idx < 0
        if g.any():
            c2 = self._noise(self._coarse2, x[g] + 37.0, y[g] - 11.0, 0.5)
            col = self.terrain_color[None] * (1.0 + 0.28 * fine[g] + 0.15 * coarse[g])[:, None]
            yellow = np.clip(0.5 + 0.4 * c2, 0, 1)[:, None] * np.array([0.08, 0.03, -0.03], dtype=np.float32)
            soil = np.clip((c2 - 1.2) * 2.0, 0.0, 1.0)[:, None]
            col = (col + yellow) * (1 - soil) + soil * np.array([0.42, 0.34, 0.24], dtype=np.float32) * (
                1.0 + 0.2 * fine[g][:, None]
            )
            out[g] = col
        for k, s in enumerate(self.strips):
            m = idx == k
            if not m.any():
                continue
            base = np.asarray(s.color, dtype=np.float32)
            al, ac = along[m], across[m]
            if s.pattern == PATTERN_DIRT:  # packed soil, frayed into the grass at its edges
                col = base[None] * (1.0 + 0.22 * fine[m] + 0.15 * coarse[m])[:, None]
                fray = np.clip((np.abs(ac) - (s.half_width - 0.2)) / 0.2 + 0.3 * coarse[m], 0.0, 1.0)
                col = col * (1 - 0.6 * fray[:, None]) + 0.6 * fray[:, None] * self.terrain_color[None]
            elif s.pattern == PATTERN_PAVERS:
                joint = ((al % 0.4) < 0.03) | (((ac + s.half_width) % 0.2) < 0.015)
                shade = 1.0 + 0.07 * fine[m] + 0.04 * coarse[m] - 0.28 * joint * fade[m]
                col = base[None] * shade[:, None]
                curb = np.abs(ac) > s.half_width - 0.15
                col[curb] = np.array([0.62, 0.62, 0.6], dtype=np.float32) * (1.0 + 0.05 * fine[m][curb, None])
            else:
                col = base[None] * (1.0 + 0.12 * fine[m] + 0.06 * coarse[m])[:, None]
                if s.markings:
                    centre = (np.abs(ac) < 0.06) & ((al % 6.0) < 3.0)
                    edge = np.abs(np.abs(ac) - (s.half_width - 0.3)) < 0.06
                    col[centre | edge] = np.array([0.85, 0.85, 0.8], dtype=np.float32)
            out[m] = col
        return out

    def _prim_albedo(self, p: Primitives, ids, pts, nrm, rng_m) -> np.ndarray:
        col = p.color[ids].copy()
        tex = p.texture[ids]
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        fade = np.exp(-rng_m / self.cfg.texture_fade_m).astype(np.float32)
        m = tex == TEX_BUILDING
        if m.any():
            s = -nrm[m, 1] * x[m] + nrm[m, 0] * y[m]
            zz = z[m]
            fz, fs = (zz / 3.3) % 1.0, (s / 2.6) % 1.0
            wall = np.abs(nrm[m, 2]) < 0.5
            win = (
                wall
                & (fz > 0.35)
                & (fz < 0.85)
                & (fs > 0.2)
                & (fs < 0.75)
                & (zz > 1.0)
                & (zz < p.zmax[ids[m]] - 0.6)
            )
            c = col[m] * (1.0 + 0.05 * self._noise(self._fine, s, zz, 0.05) * fade[m])[:, None]
            c[~wall] *= 0.8
            c[win] = (
                np.array([0.17, 0.21, 0.27], dtype=np.float32)
                + 0.08 * self._noise(self._coarse, s[win], zz[win], 0.3)[:, None]
            )
            col[m] = c
        m = tex == TEX_FOLIAGE
        if m.any():
            n1 = self._noise(self._fine, x[m] + 0.6 * z[m], y[m] - 0.8 * z[m], 0.06)
            n2 = self._noise(self._coarse, x[m] - z[m], y[m] + 0.5 * z[m], 0.2)
            col[m] *= np.clip(0.78 + 0.22 * n1 * fade[m] + 0.15 * n2, 0.4, 1.4)[:, None]
        m = tex == TEX_BARK
        if m.any():
            col[m] *= (0.85 + 0.15 * self._noise(self._fine, np.arctan2(y[m], x[m]) * 3.0, z[m], 0.02))[
                :, None
            ]
        m = tex == TEX_GLASS
        if m.any():
            col[m] += 0.15 * np.clip(nrm[m, 2:3], 0.0, 1.0)
        m = (tex == TEX_CLOTH) | (tex == 0) | (tex > TEX_GLASS)
        if m.any():
            col[m] *= (1.0 + 0.05 * self._noise(self._fine, x[m] + z[m], y[m] - z[m], 0.03) * fade[m])[
                :, None
            ]
        return col

    def _sky(self, d: np.ndarray) -> np.ndarray:
        lt = self.lighting
        el = np.clip(d[:, 2], 0.0, 1.0)
        zen, hor = np.asarray(lt.sky_zenith, np.float32), np.asarray(lt.sky_horizon, np.float32)
        col = hor[None] + (zen - hor)[None] * (el**0.6)[:, None]
        # clouds on a plane: project the ray to a height and look up the coarse noise there
        k = 1.0 / np.maximum(d[:, 2], 0.04)
        n = self._noise(self._coarse2, d[:, 0] * k * 40.0, d[:, 1] * k * 40.0, 1.0)
        cover = np.clip((n - (1.2 - 2.4 * lt.cloud_cover)) * 0.8, 0.0, 1.0)
        col = col * (1 - cover[:, None]) + np.asarray(lt.cloud_color, np.float32)[None] * cover[:, None]
        if lt.condition == "sunny":
            cosang = np.clip(d @ np.asarray(lt.sun, np.float32), 0.0, 1.0)
            col = (
                col
                + np.array([1.0, 0.95, 0.85], np.float32)[None]
                * (0.6 * cosang**300 + 0.12 * cosang**8)[:, None]
            )
        return col

    # ----------------------------------------------------------------------------------- render
    def _visible(self, p: Primitives, corners: np.ndarray, o: np.ndarray, rot: np.ndarray, cam: Camera):
        """Primitives that may be seen, front to back, with their pixel tiles (v0, v1, u0, u1)."""
        if len(p) == 0:
            return [], np.zeros(0)
        dmin = np.maximum(np.linalg.norm(p.center - o, axis=1) - p.bounding_radius(), 0.0)
        c = (corners - o) @ rot  # camera frame
        x = c[..., 0]
        front = x > 0.02
        keep = front.any(1) & (dmin < self.cfg.max_distance_m)
        allf = front.all(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.cx - cam.fx * c[..., 1] / x
            v = cam.cy - cam.fy * c[..., 2] / x
        W, H = cam.width, cam.height
        u0 = np.where(allf, np.floor(np.nan_to_num(u.min(1), nan=0, posinf=W, neginf=0)) - 1, 0)
        u1 = np.where(allf, np.ceil(np.nan_to_num(u.max(1), nan=W, posinf=W, neginf=0)) + 2, W)
        v0 = np.where(allf, np.floor(np.nan_to_num(v.min(1), nan=0, posinf=H, neginf=0)) - 1, 0)
        v1 = np.where(allf, np.ceil(np.nan_to_num(v.max(1), nan=H, posinf=H, neginf=0)) + 2, H)
        u0, u1 = np.clip(u0, 0, W).astype(int), np.clip(u1, 0, W).astype(int)
        v0, v1 = np.clip(v0, 0, H).astype(int), np.clip(v1, 0, H).astype(int)
        keep &= (u1 > u0) & (v1 > v0)
        ids = np.nonzero(keep)[0]
        ids = ids[np.argsort(dmin[ids], kind="stable")]
        return [(int(i), int(v0[i]), int(v1[i]), int(u0[i]), int(u1[i])) for i in ids], dmin

    def raycast(self, pose: CameraPose, camera: Camera | None = None, time=0.0):
        """Range (H x W float32, inf = sky), primitive id (-1 = ground/sky), world directions, primitives."""
        cam = camera or self.camera
        rot = np.asarray(pose.rotation, dtype=float)
        o = np.asarray(pose.position, dtype=float)
        d = (cam.dirs @ rot.T.astype(np.float32)).astype(np.float32)
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
        t = np.full(dz.shape, np.inf, dtype=np.float32)
        if oz > 0:
            down = dz < -1e-6
            t[down] = -oz / dz[down]
        pid = np.full(dz.shape, -1, dtype=np.int32)
        p = self.primitives_at(time)
        corners = self._static_corners if p is self.static else p.corners()
        tiles, dmin = self._visible(p, corners, o, rot, cam)
        for i, v0, v1, u0, u1 in tiles:
            tt = t[v0:v1, u0:u1]
            if float(tt.max()) < dmin[i]:
                continue  # everything in the tile is already nearer than this primitive can be
            ti = p.ray_t(i, ox, oy, oz, dx[v0:v1, u0:u1], dy[v0:v1, u0:u1], dz[v0:v1, u0:u1])
            m = ti < tt
            if m.any():
                tt[m] = ti[m]
                pid[v0:v1, u0:u1][m] = i
        return t, pid, d, p

    def render_linear(
        self, pose: CameraPose, camera: Camera | None = None, time=0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The noise-free view: linear ``img`` (H x W x 3 float32, 1 = white), true range, labels."""
        cam = camera or self.camera
        t, pid, d, p = self.raycast(pose, cam, time)
        o = np.asarray(pose.position, dtype=np.float32)
        lt = self.lighting
        sun = np.asarray(lt.sun, dtype=np.float32)
        img = np.empty(t.shape + (3,), dtype=np.float32)
        seg = np.full(t.shape, SKY, dtype=np.uint8)
        is_prim = pid >= 0
        finite = np.isfinite(t)
        is_ground = ~is_prim & finite
        is_sky = ~finite
        if is_sky.any():
            img[is_sky] = self._sky(d[is_sky])
        if is_ground.any():
            tg = t[is_ground]
            pts = o[None] + tg[:, None] * d[is_ground]
            cls, idx, along, across = self.ground_info(pts[:, 0], pts[:, 1])
            seg[is_ground] = cls
            alb = self._ground_albedo(pts[:, 0], pts[:, 1], tg, cls, idx, along, across)
            light = lt.ambient + lt.diffuse * max(sun[2], 0.0) * self._lit(pts[:, 0], pts[:, 1])
            img[is_ground] = alb * light[:, None]
        if is_prim.any():
            ids = pid[is_prim]
            tp = t[is_prim]
            pts = o[None] + tp[:, None] * d[is_prim]
            nrm = p.normals(ids, pts.astype(np.float64)).astype(np.float32)
            seg[is_prim] = p.cls[ids]
            alb = self._prim_albedo(p, ids, pts, nrm, tp)
            light = lt.ambient * (0.8 + 0.2 * nrm[:, 2]) + lt.diffuse * np.clip(nrm @ sun, 0.0, None)
            img[is_prim] = alb * light[:, None]
        if finite.any():
            haze = (1.0 - np.exp(-t[finite] / self.cfg.haze_m))[:, None]
            img[finite] = img[finite] * (1 - haze) + haze * np.asarray(lt.sky_horizon, np.float32)[None]
        return img, t, seg

    def render(
        self,
        pose: CameraPose,
        camera: Camera | None = None,
        time=0.0,
        rng: np.random.Generator | None = None,
        exposure: float = 1.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render one camera pose.

        Returns ``rgb`` (H x W x 3 uint8, RGB order), ``xyz`` (H x W x 3 float32 in the camera frame,
        x forward / y left / z up, NaN or +-inf where the depth sensor has no value) and ``seg``
        (H x W uint8 Cityscapes trainIds, sky = 10). ``time`` places the walkers (seconds, or per-walker
        clocks from a ``Crowd``). ``rng`` adds sensor noise (RGB and depth); without it the output is the
        noise-free truth. The realism effects (:mod:`.realism`) come on top of this.
        """
        cam = camera or self.camera
        img, t, seg = self.render_linear(pose, cam, time)
        return expose(img, exposure, rng, cam.cfg.pixel_noise_std), cam.measure_cloud(t, rng), seg


def expose(img: np.ndarray, exposure: float, rng: np.random.Generator | None, noise_std: float) -> np.ndarray:
    """A linear image as the 8-bit RGB the camera writes: exposure, pixel noise (8-bit units), clipping."""
    img = img * np.float32(exposure)
    if rng is not None and noise_std > 0:
        img += rng.standard_normal(img.shape, dtype=np.float32) * (noise_std / 255.0)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

"""Positioning sensors of the synthetic Go2: a local geodetic frame, VIO odometry and RTK GNSS.

World frame: x east, y north, z up (metres), yaw counter-clockwise from east. The odometry frame of
the VIO starts at the route start: x forward at the start heading, y left, z up, yaw CCW.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seqdeepipc.synthetic.options import require, require_range

WGS84_A = 6378137.0  # semi-major axis (m)
WGS84_E2 = 0.00669437999014  # first eccentricity squared


class LocalTangentPlane:
    """Lat/lon <-> east/north metres around a fixed origin, with the WGS84 radii of curvature there.

    C_m = a(1-e^2)/(1-e^2 sin^2 phi)^1.5 (meridian), C_e = a/sqrt(1-e^2 sin^2 phi) (prime vertical).
    Over the few hundred metres of a campus the error of this linearisation is far below a millimetre
    per metre, which is all the synthetic world needs.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float) -> None:
        if not -90.0 < lat0_deg < 90.0:
            raise ValueError(f"origin latitude must be in (-90, 90) degrees, got {lat0_deg}")
        self.lat0 = float(lat0_deg)
        self.lon0 = float(lon0_deg)
        s2 = math.sin(math.radians(lat0_deg)) ** 2
        self.c_m = WGS84_A * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        self.c_e = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s2)
        self._m_per_deg_lat = math.radians(1.0) * self.c_m
        self._m_per_deg_lon = math.radians(1.0) * self.c_e * math.cos(math.radians(lat0_deg))

    def to_latlon(self, east, north):
        """East/north metres -> (lat, lon) degrees (scalars or arrays)."""
        return self.lat0 + np.asarray(north) / self._m_per_deg_lat, self.lon0 + np.asarray(
            east
        ) / self._m_per_deg_lon

    def to_east_north(self, lat, lon):
        """(lat, lon) degrees -> east/north metres."""
        return (np.asarray(lon) - self.lon0) * self._m_per_deg_lon, (
            np.asarray(lat) - self.lat0
        ) * self._m_per_deg_lat


def _gauss_markov(e: np.ndarray, sigma: float, tau: float, dt: float, rng: np.random.Generator) -> np.ndarray:
    """One exact step of a first-order Gauss-Markov process with stationary std ``sigma``."""
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    return e * a + sigma * math.sqrt(max(0.0, 1.0 - a * a)) * rng.standard_normal(e.shape)


def yaw_to_quaternion_xyzw(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> list[float]:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX Euler, radians)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]


def quaternion_xyzw_to_yaw(q) -> float:
    """Yaw of a quaternion (x, y, z, w) by the standard quaternion-to-Euler formula."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class VioConfig:
    """Visual-inertial odometry drift: smooth, locally consistent, about 1 % of distance."""

    scale_error_std: float = 0.004  # per-route odometry scale error
    yaw_bias_std_rad_per_m: float = 0.0004  # per-route heading drift rate
    yaw_random_walk_rad_per_sqrt_m: float = 0.0006
    z_random_walk_m_per_sqrt_m: float = 0.002
    attitude_noise_deg: float = 0.05  # white noise on the reported pitch/roll/yaw


class VioModel:
    """Integrates the true body motion with drift into the odometry frame of the route start."""

    def __init__(self, cfg: VioConfig, rng: np.random.Generator, x0: float, y0: float, yaw0: float) -> None:
        self.cfg = cfg
        self.rng = rng
        self.scale = 1.0 + cfg.scale_error_std * rng.standard_normal()
        self.yaw_bias = cfg.yaw_bias_std_rad_per_m * rng.standard_normal()
        self._last = (x0, y0, yaw0)
        self.position = np.zeros(3)  # odometry-frame x, y, z drift (z without the gait bob)
        self.yaw = 0.0
        self.distance = 0.0

    def update(self, x: float, y: float, yaw: float) -> None:
        """Advance with the true world pose (call every simulation step)."""
        px, py, pyaw = self._last
        dx, dy = x - px, y - py
        # true displacement in the previous body frame
        c, s = math.cos(pyaw), math.sin(pyaw)
        fwd, left = c * dx + s * dy, -s * dx + c * dy
        ds = math.hypot(dx, dy)
        dyaw = math.atan2(math.sin(yaw - pyaw), math.cos(yaw - pyaw))
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.position[0] += self.scale * (c * fwd - s * left)
        self.position[1] += self.scale * (s * fwd + c * left)
        if ds > 0:
            root = math.sqrt(ds)
            self.position[2] += self.cfg.z_random_walk_m_per_sqrt_m * root * self.rng.standard_normal()
            self.yaw += (
                self.yaw_bias * ds
                + self.cfg.yaw_random_walk_rad_per_sqrt_m * root * self.rng.standard_normal()
            )
        self.yaw += dyaw
        self.distance += ds
        self._last = (x, y, yaw)

    def pose(self, bob_m: float, pitch: float, roll: float) -> tuple[list[float], list[float]]:
        """The logged pose: ``local_position_xyz`` and ``local_orientation_xyzw``."""
        noise = np.radians(self.cfg.attitude_noise_deg) * self.rng.standard_normal(3)
        xyz = [float(self.position[0]), float(self.position[1]), float(self.position[2] + bob_m)]
        quat = yaw_to_quaternion_xyzw(self.yaw + noise[0], pitch + noise[1], roll + noise[2])
        return xyz, quat


@dataclass(frozen=True)
class GnssConfig:
    """u-blox ZED-F9P with RTK: cm fix in the open, float episodes, multipath near tall buildings."""

    rate_hz: float = 0.0  # fix update rate; 0 = a fresh fix every frame (the paper's receiver logs 1 Hz)
    rtk_sigma_m: float = 0.012  # white noise per axis with an RTK fix
    rtk_correlated_sigma_m: float = 0.006
    rtk_correlated_tau_s: float = 10.0
    float_rate_per_s: float = 1.0 / 120.0  # how often a float-mode episode starts in the open
    float_duration_s: tuple[float, float] = (2.0, 10.0)
    float_sigma_m: tuple[float, float] = (0.1, 0.5)  # per-episode std per axis
    float_tau_s: float = 3.0
    multipath_min_height_m: float = 12.0  # buildings at least this tall block and reflect signals
    multipath_reference_height_m: float = 20.0  # full effect at this height
    multipath_range_m: float = 15.0  # no effect farther than this from the facade
    multipath_full_m: float = 3.0  # full effect this close
    multipath_bias_m: tuple[float, float] = (1.0, 4.0)  # persistent biased error per building
    multipath_sigma_m: float = 0.8  # correlated wander around the bias
    multipath_tau_s: float = 8.0
    multipath_float_threshold: float = 0.3  # blockage above which the receiver drops to float


@dataclass(frozen=True)
class GnssFloat:
    """Float-mode episodes in the open (decimetre noise); their numbers are GnssConfig.float_*."""

    enabled: bool = True

    def check(self, where: str) -> None:
        pass


@dataclass(frozen=True)
class GnssOutage:
    """No fix for seconds, mostly near tall buildings: the logger repeats the last fix (the heading holds)."""

    enabled: bool = True
    open_rate_per_s: float = 1.0 / 300.0  # in the open
    blocked_rate_per_s: float = 1.0 / 15.0  # where the multipath blockage weight exceeds the threshold
    blockage_threshold: float = 0.5
    duration_s: tuple[float, float] = (2.0, 6.0)

    def check(self, where: str) -> None:
        for name in ("open_rate_per_s", "blocked_rate_per_s"):
            require(getattr(self, name) >= 0.0, f"{where}.{name}", ">= 0", getattr(self, name))
        t = self.blockage_threshold
        require(0.0 <= t <= 1.0, f"{where}.blockage_threshold", "in [0, 1]", t)
        require_range(f"{where}.duration_s", self.duration_s, 0.0, unit=" s")


@dataclass(frozen=True)
class TallBuilding:
    """Footprint and height of a building that degrades GNSS."""

    cx: float
    cy: float
    half_length: float
    half_width: float
    yaw: float
    height: float

    def distance(self, x: float, y: float) -> float:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = c * (x - self.cx) + s * (y - self.cy), -s * (x - self.cx) + c * (y - self.cy)
        return math.hypot(max(abs(lx) - self.half_length, 0.0), max(abs(ly) - self.half_width, 0.0))


class GnssModel:
    """Stateful GNSS error model; ``measure`` is called at increasing times."""

    def __init__(
        self,
        cfg: GnssConfig,
        rng: np.random.Generator,
        plane: LocalTangentPlane,
        buildings: list[TallBuilding] | tuple[TallBuilding, ...] = (),
        float_episodes: GnssFloat | None = None,
        outage: GnssOutage | None = None,
        outage_rng: np.random.Generator | None = None,
    ) -> None:
        """``float_episodes`` / ``outage``: the realism options (None: float on, outages off); outages draw
        from ``outage_rng`` only, so they leave the fixes' own noise as it would be without them."""
        self.cfg = cfg
        self.outage_rng = outage_rng or np.random.default_rng(0)
        self.float_episodes = float_episodes or GnssFloat()
        self.outage = outage or GnssOutage(enabled=False)
        self._outage_until = -math.inf
        self.rng = rng
        self.plane = plane
        self.buildings = [b for b in buildings if b.height >= cfg.multipath_min_height_m]
        # each building reflects with its own persistent bias vector (direction roughly away from it)
        self._bias = []
        for _ in self.buildings:
            ang = rng.uniform(-math.pi, math.pi)
            mag = rng.uniform(*cfg.multipath_bias_m)
            self._bias.append((mag * math.cos(ang), mag * math.sin(ang)))
        self._t: float | None = None
        self._rtk = np.zeros(2)
        self._float = np.zeros(2)
        self._mp = np.zeros(2)
        self._float_until = -1.0
        self._float_sigma = 0.0
        self._held: tuple[float, float] | None = None
        self._held_t = -math.inf
        self.last_mode = "fix"
        self.last_error = np.zeros(2)

    def blockage(self, x: float, y: float) -> tuple[float, int]:
        """Multipath weight in [0, 1] at (x, y) and the index of the dominant building (-1: none)."""
        cfg = self.cfg
        best, idx = 0.0, -1
        for i, b in enumerate(self.buildings):
            d = b.distance(x, y)
            w = (cfg.multipath_range_m - d) / (cfg.multipath_range_m - cfg.multipath_full_m)
            w = min(max(w, 0.0), 1.0) * min(1.0, b.height / cfg.multipath_reference_height_m)
            if w > best:
                best, idx = w, i
        return best, idx

    def measure(self, t: float, x: float, y: float) -> tuple[float, float]:
        """The logged fix (lat, lon) at time ``t`` for the true antenna position (x east, y north)."""
        cfg = self.cfg
        if cfg.rate_hz > 0 and self._held is not None and t - self._held_t < 1.0 / cfg.rate_hz - 1e-9:
            return self._held
        dt = 0.25 if self._t is None else max(t - self._t, 1e-6)
        self._t = t
        rng = self.rng
        # float-mode episodes in the open (Poisson starts)
        floats = self.float_episodes.enabled
        if floats and t >= self._float_until and rng.random() < 1.0 - math.exp(-cfg.float_rate_per_s * dt):
            self._float_until = t + rng.uniform(*cfg.float_duration_s)
            self._float_sigma = rng.uniform(*cfg.float_sigma_m)
        w, idx = self.blockage(x, y)
        in_float = t < self._float_until or w > cfg.multipath_float_threshold
        self._rtk = _gauss_markov(self._rtk, cfg.rtk_correlated_sigma_m, cfg.rtk_correlated_tau_s, dt, rng)
        sigma_f = self._float_sigma if t < self._float_until else cfg.float_sigma_m[0]
        self._float = _gauss_markov(self._float, sigma_f, cfg.float_tau_s, dt, rng)
        self._mp = _gauss_markov(self._mp, cfg.multipath_sigma_m, cfg.multipath_tau_s, dt, rng)
        err = self._rtk + cfg.rtk_sigma_m * rng.standard_normal(2)
        if in_float:
            err = err + self._float
        if idx >= 0:
            err = err + w * (np.asarray(self._bias[idx]) + self._mp)
        if self._in_outage(t, dt, w) and self._held is not None:
            self.last_mode = "outage"
            return self._held  # no fix: the logger repeats the last one
        self.last_mode = "float" if in_float else "fix"
        self.last_error = err
        lat, lon = self.plane.to_latlon(x + err[0], y + err[1])
        self._held, self._held_t = (float(lat), float(lon)), t
        return self._held

    def _in_outage(self, t: float, dt: float, blockage: float) -> bool:
        """Whether ``t`` falls in an outage, starting one with the rate of the place (open or blocked)."""
        o = self.outage
        if not o.enabled:
            return False
        if t < self._outage_until:
            return True
        rate = o.blocked_rate_per_s if blockage > o.blockage_threshold else o.open_rate_per_s
        if self.outage_rng.random() < 1.0 - math.exp(-rate * dt):
            self._outage_until = t + self.outage_rng.uniform(*o.duration_s)
            return True
        return False

"""Sensor realism: the per-frame imperfections of the real rig that a K-frame sequence can average out.

Each effect is one option of :class:`RealismConfig` (``enabled`` plus its numbers, all on by default):
depth holes, depth flicker, motion blur with rolling exposure, auto-exposure swings, close transient
occlusions, GNSS float and GNSS outage episodes. They corrupt what the sensors log (RGB, depth, GNSS);
the labels (segmentation, waypoints, joystick) stay the clean truth. Every effect draws from its own
random stream, so switching one off leaves the others' draws, the world and the walk unchanged, and
with only ``gnss_float`` on (:meth:`RealismConfig.version1`) the generator writes byte for byte what its
version 1 wrote, before the other effects existed.
docs/synthetic.md gives the numbers and where they come from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from seqdeepipc.synthetic.camera import Camera, CameraPose
from seqdeepipc.synthetic.options import read_value, require, require_range
from seqdeepipc.synthetic.scene import BUILDING, ROAD, SIDEWALK, WALL
from seqdeepipc.synthetic.sensors import GnssFloat, GnssOutage
from seqdeepipc.synthetic.world import World, expose

LOW_TEXTURE_CLASSES = (ROAD, SIDEWALK, BUILDING, WALL)  # plain asphalt, pavers, facades: few stereo matches
REFERENCE_WIDTH_PX = 1280  # pixel sizes below are given at the ZED's native width and scale with the image


@dataclass(frozen=True)
class DepthHoles:
    """Stereo holes (NaN) on low-texture surfaces and at depth/label edges, redrawn every frame."""

    enabled: bool = True
    fraction: float = 0.10  # of the pixels that have a depth value; the ZED loses about 5-15 %
    low_texture_weight: float = 3.0  # road, sidewalk, building, wall: this many times likelier
    edge_weight: float = 4.0  # pixels at a depth or label edge: this many times likelier
    blob_px: float = 24.0  # size of the hole patches at 1280 px width

    def check(self, where: str) -> None:
        require(0.0 <= self.fraction < 1.0, f"{where}.fraction", "in [0, 1)", self.fraction)
        for name in ("low_texture_weight", "edge_weight"):
            value = getattr(self, name)
            require(value >= 1.0, f"{where}.{name}", ">= 1 (a relative likelihood)", value)
        require(self.blob_px > 0, f"{where}.blob_px", "> 0", self.blob_px)


@dataclass(frozen=True)
class DepthFlicker:
    """Smooth patches of range error that change every frame: sigma = k * range^2, spatially correlated."""

    enabled: bool = True
    k_per_m: float = 1.0 / 600.0  # 0.5 % at 3 m, 2.5 % at 15 m, on top of the per-pixel noise
    patch_px: float = 64.0  # correlation size at 1280 px width

    def check(self, where: str) -> None:
        require(self.k_per_m >= 0.0, f"{where}.k_per_m", ">= 0", self.k_per_m)
        require(self.patch_px > 0, f"{where}.patch_px", "> 0", self.patch_px)


@dataclass(frozen=True)
class MotionBlur:
    """Blur along the image motion during the exposure, and the rolling shutter's row-by-row skew."""

    enabled: bool = True
    exposure_s: float = 1.0 / 90.0  # the ZED exposes 1/60-1/120 s outdoors
    readout_s: float = 0.012  # top-to-bottom row readout of the rolling shutter

    def check(self, where: str, frame_period_s: float) -> None:
        for name in ("exposure_s", "readout_s"):
            value = getattr(self, name)
            require(
                0.0 <= value < frame_period_s,
                f"{where}.{name}",
                f"in [0, {frame_period_s:g}) s (shorter than the frame period)",
                value,
            )


@dataclass(frozen=True)
class AutoExposure:
    """Exposure swings when walking between sun and shade; the camera's auto-exposure catches up."""

    enabled: bool = True
    swing_rate_per_s: float = 1.0 / 10.0  # how often the light changes that much
    swing_ev: tuple[float, float] = (0.5, 1.0)  # size of a swing (EV = a factor of 2)
    adapt_tau_s: float = 0.6  # auto-exposure time constant

    def check(self, where: str) -> None:
        require(self.swing_rate_per_s >= 0.0, f"{where}.swing_rate_per_s", ">= 0", self.swing_rate_per_s)
        require_range(f"{where}.swing_ev", self.swing_ev, 0.0, 4.0, " EV")
        require(self.adapt_tau_s > 0.0, f"{where}.adapt_tau_s", "> 0", self.adapt_tau_s)


@dataclass(frozen=True)
class CloseOcclusion:
    """A person or a branch passing close to the lens, covering much of the view for a few frames.

    They start ``near_factor`` times more often near people and junctions (within ``near_person_m`` of a
    person, ``near_junction_m`` along the route of a junction), where the operator has something to react to.
    """

    enabled: bool = True
    probability_per_frame: float = 0.01  # chance that one starts at a frame away from people and junctions
    near_factor: float = 5.0  # ... and this many times more near them
    near_person_m: float = 6.0
    near_junction_m: float = 8.0
    frames: tuple[int, int] = (1, 3)  # how long it stays in view
    cover: tuple[float, float] = (0.2, 0.6)  # share of the image width it covers
    distance_m: tuple[float, float] = (0.25, 1.0)  # range from the lens (below 0.3 m the ZED says -inf)
    branch_share: float = 0.4  # the rest are people

    def check(self, where: str) -> None:
        p = self.probability_per_frame
        require(0.0 <= p <= 1.0, f"{where}.probability_per_frame", "a probability in [0, 1]", p)
        require(self.near_factor >= 0, f"{where}.near_factor", ">= 0", self.near_factor)
        require(
            p * self.near_factor <= 1.0,
            f"{where}.near_factor",
            f"at most 1 / probability_per_frame = {1 / p if p else math.inf:g} (an occlusion rate above 1)",
            self.near_factor,
        )
        require(self.near_person_m >= 0, f"{where}.near_person_m", ">= 0 m", self.near_person_m)
        require(self.near_junction_m >= 0, f"{where}.near_junction_m", ">= 0 m", self.near_junction_m)
        require_range(f"{where}.frames", self.frames, 1)
        require(
            all(float(f).is_integer() for f in self.frames), f"{where}.frames", "whole frames", self.frames
        )
        require_range(f"{where}.cover", self.cover, 0.0, 1.0)
        require_range(f"{where}.distance_m", self.distance_m, 0.01, 5.0, " m")
        s = self.branch_share
        require(0.0 <= s <= 1.0, f"{where}.branch_share", "a probability in [0, 1]", s)


@dataclass(frozen=True)
class RealismConfig:
    """The sensor-realism options of the synthetic world (each on by default)."""

    depth_holes: DepthHoles = field(default_factory=DepthHoles)
    depth_flicker: DepthFlicker = field(default_factory=DepthFlicker)
    motion_blur: MotionBlur = field(default_factory=MotionBlur)
    auto_exposure: AutoExposure = field(default_factory=AutoExposure)
    close_occlusion: CloseOcclusion = field(default_factory=CloseOcclusion)
    gnss_float: GnssFloat = field(default_factory=GnssFloat)
    gnss_outage: GnssOutage = field(default_factory=GnssOutage)

    @staticmethod
    def effects() -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(RealismConfig))

    @classmethod
    def off(cls) -> RealismConfig:
        """Every effect switched off."""
        return cls().only()

    @classmethod
    def version1(cls) -> RealismConfig:
        """The sensors of generator version 1: GNSS float episodes only."""
        return cls().only("gnss_float")

    def only(self, *names: str) -> RealismConfig:
        """This config with just ``names`` enabled."""
        unknown = sorted(set(names) - set(self.effects()))
        if unknown:
            raise ValueError(f"unknown realism effect(s) {unknown}; expected some of {list(self.effects())}")
        return dataclasses.replace(
            self, **{n: dataclasses.replace(getattr(self, n), enabled=n in names) for n in self.effects()}
        )

    def enabled(self) -> dict[str, bool]:
        return {n: bool(getattr(self, n).enabled) for n in self.effects()}

    def check(self, frame_rate_hz: float) -> None:
        """Refuse numbers that make no sense, naming the option (``realism.<effect>.<field>``)."""
        for name in self.effects():
            effect = getattr(self, name)
            where = f"realism.{name}"
            require(isinstance(effect.enabled, bool), f"{where}.enabled", "true or false", effect.enabled)
            if isinstance(effect, MotionBlur):
                effect.check(where, 1.0 / frame_rate_hz)
            else:
                effect.check(where)


def parse_overrides(items: list[str] | tuple[str, ...], base: RealismConfig | None = None) -> RealismConfig:
    """``["close_occlusion=off", "motion_blur.exposure_s=0.02", "none", "depth_holes=on"]`` -> config.

    ``none`` / ``all`` switch every effect off / on; ``EFFECT=on|off``; ``EFFECT.FIELD=VALUE``.
    """
    cfg = base or RealismConfig()
    effects = RealismConfig.effects()
    for item in items:
        text = item.strip()
        if text in ("none", "all"):
            cfg = cfg.only(*(effects if text == "all" else ()))
            continue
        key, sep, value = text.partition("=")
        effect, _, fld = key.strip().partition(".")
        if not sep or effect not in effects:
            raise ValueError(
                f"realism option {text!r}: expected none, all, EFFECT=on|off or EFFECT.FIELD=VALUE "
                f"with EFFECT one of {list(effects)}"
            )
        current = getattr(cfg, effect)
        fld = fld or "enabled"
        names = [f.name for f in dataclasses.fields(current)]
        if fld not in names:
            raise ValueError(f"realism option {effect}.{fld}: unknown field; {effect} has {names}")
        cfg = dataclasses.replace(
            cfg,
            **{
                effect: dataclasses.replace(
                    current, **{fld: read_value(f"{effect}.{fld}", value, getattr(current, fld))}
                )
            },
        )
    return cfg


# ------------------------------------------------------------------------------------------ effects
def smooth_field(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """A unit-variance Gaussian random field (float32) correlated over about ``cell_px`` pixels."""
    h, w = shape
    gh, gw = max(2, int(math.ceil(h / cell_px)) + 1), max(2, int(math.ceil(w / cell_px)) + 1)
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    out = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    out -= out.mean()
    return out / max(float(out.std()), 1e-6)


def _scaled_px(px: float, width: int) -> float:
    return px * width / REFERENCE_WIDTH_PX


def edge_mask(range_m: np.ndarray, seg: np.ndarray, jump_rel: float = 0.1) -> np.ndarray:
    """Pixels at a label change or a relative range jump, grown by one pixel."""
    r = np.where(np.isfinite(range_m), range_m, 1e6)
    edge = np.zeros(seg.shape, dtype=bool)
    for a, b, sl_a, sl_b in (
        (r[:, 1:], r[:, :-1], np.s_[:, 1:], np.s_[:, :-1]),
        (r[1:], r[:-1], np.s_[1:], np.s_[:-1]),
    ):
        jump = (np.abs(a - b) > jump_rel * np.minimum(a, b)) | (seg[sl_a] != seg[sl_b])
        edge[sl_a] |= jump
        edge[sl_b] |= jump
    return cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def hole_mask(
    cfg: DepthHoles, valid: np.ndarray, seg: np.ndarray, edges: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Which valid pixels lose their depth this frame: ``cfg.fraction`` of them in expectation.

    Each valid pixel gets a probability proportional to its weight (low texture, edge), scaled so the
    mean over valid pixels is ``cfg.fraction``; a smooth field ranked to uniform values decides, so the
    holes come in patches yet each pixel's chance is exactly its probability.
    """
    n = int(valid.sum())
    if n == 0 or cfg.fraction <= 0:
        return np.zeros(valid.shape, dtype=bool)
    weight = np.ones(seg.shape, dtype=np.float64)
    weight[np.isin(seg, LOW_TEXTURE_CLASSES)] *= cfg.low_texture_weight
    weight[edges] *= cfg.edge_weight
    w = weight[valid]
    p = np.clip(w * (cfg.fraction / w.mean()), 0.0, 1.0)
    for _ in range(8):  # clipping at 1 removes mass: rescale the rest until the mean is the fraction
        deficit = cfg.fraction * n - p.sum()
        free = p < 1.0
        if deficit <= 1e-9 or not free.any():
            break
        p[free] = np.clip(p[free] * (1.0 + deficit / p[free].sum()), 0.0, 1.0)
    z = smooth_field(rng, seg.shape, _scaled_px(cfg.blob_px, seg.shape[1]))[valid]
    u = np.empty(n)
    u[np.argsort(z, kind="stable")] = (np.arange(n) + 0.5) / n  # uniform ranks
    out = np.zeros(valid.shape, dtype=bool)
    out[valid] = u < p
    return out


def flicker_range(cfg: DepthFlicker, range_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``range_m`` with a smooth error of std ``k * range^2`` that is drawn afresh every frame."""
    z = smooth_field(rng, range_m.shape, _scaled_px(cfg.patch_px, range_m.shape[1]))
    finite = np.isfinite(range_m)
    r = np.where(finite, range_m, 0.0)
    return np.where(finite, range_m + cfg.k_per_m * r * r * z, range_m).astype(range_m.dtype)


def blur_kernel(dx_px: float, dy_px: float) -> np.ndarray:
    """Normalised box kernel along the segment from -(dx, dy)/2 to +(dx, dy)/2 (sub-pixel, bilinear)."""
    length = math.hypot(dx_px, dy_px)
    radius = int(math.ceil(length / 2.0)) + 1
    k = np.zeros((2 * radius + 1, 2 * radius + 1), dtype=np.float64)
    n = max(2, int(math.ceil(8 * length)))
    for s in (np.arange(n) + 0.5) / n - 0.5:
        x, y = radius + s * dx_px, radius + s * dy_px
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return (k / k.sum()).astype(np.float32)


def motion_blur(
    cfg: MotionBlur, img: np.ndarray, yaw_rate: float, pitch_rate: float, fx: float, fy: float
) -> np.ndarray:
    """Blur ``img`` (H x W x C float) by the camera's rotation during the exposure, then skew its rows.

    A yaw rate w (rad/s, CCW) sweeps the scene ``w * exposure * fx`` pixels sideways; the gait's pitch
    rate sweeps it vertically. Row v is read ``readout * (v / (H-1) - 1/2)`` seconds after the middle
    row, so turning shears the image (rolling shutter).
    """
    h, w = img.shape[:2]
    dx, dy = yaw_rate * cfg.exposure_s * fx, pitch_rate * cfg.exposure_s * fy
    out = img
    if math.hypot(dx, dy) >= 0.05:
        out = cv2.filter2D(img, -1, blur_kernel(dx, dy), borderType=cv2.BORDER_REFLECT)
    if cfg.readout_s > 0 and (yaw_rate or pitch_rate):
        t = cfg.readout_s * (np.arange(h, dtype=np.float32) / max(h - 1, 1) - 0.5)
        map_x = np.arange(w, dtype=np.float32)[None, :] - (yaw_rate * fx * t)[:, None]
        map_y = np.broadcast_to(
            np.arange(h, dtype=np.float32)[:, None] + (pitch_rate * fy * t)[:, None], (h, w)
        )
        out = cv2.remap(out, map_x.astype(np.float32), np.ascontiguousarray(map_y, np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT)  # fmt: skip
    return out


class ExposureWander:
    """The slow auto-exposure wander every frame has (``SyntheticConfig.exposure_jitter``, not an option).

    It draws from the render stream, one normal per frame, before the frame is rendered.
    """

    def __init__(self, jitter: float, tau_s: float, frame_rate_hz: float, rng: np.random.Generator) -> None:
        self.jitter, self.rng = jitter, rng
        self.decay = math.exp(-1.0 / (frame_rate_hz * tau_s))
        self.state = 0.0

    def step(self) -> float:
        """The exposure factor of the next frame."""
        d = self.decay
        self.state = self.state * d + math.sqrt(1 - d * d) * self.rng.standard_normal()
        return 1.0 + self.jitter * self.state


class ExposureSwings:
    """The exposure error in EV: jumps of +-swing_ev at random, then decays as the auto-exposure adapts."""

    def __init__(self, cfg: AutoExposure, frame_rate_hz: float, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.start_p = 1.0 - math.exp(-cfg.swing_rate_per_s / frame_rate_hz)
        self.decay = math.exp(-1.0 / (frame_rate_hz * cfg.adapt_tau_s))
        self.ev = 0.0

    def step(self) -> float:
        """The EV error of the next frame (0 = correctly exposed)."""
        self.ev *= self.decay
        if self.rng.random() < self.start_p:
            self.ev += float(self.rng.choice((-1.0, 1.0)) * self.rng.uniform(*self.cfg.swing_ev))
        return self.ev


@dataclass
class Occluder:
    """One thing crossing close to the lens: its kind, size, range, colour and path across the view."""

    kind: str  # "person" or "branch"
    frames: int
    cover: float
    distance_m: float
    color: np.ndarray
    start_u: float  # centre column (fraction of the width) at the first frame
    step_u: float  # movement per frame (fraction of the width)
    age: int = 0


class CloseOccluders:
    """Starts, moves and paints close occluders into the clean image and range (labels untouched)."""

    SHIRTS = (
        (0.15, 0.18, 0.25),
        (0.55, 0.12, 0.10),
        (0.75, 0.72, 0.68),
        (0.12, 0.30, 0.20),
        (0.35, 0.30, 0.28),
    )

    def __init__(self, cfg: CloseOcclusion, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.current: Occluder | None = None

    def _start(self) -> Occluder:
        cfg, rng = self.cfg, self.rng
        kind = "branch" if rng.random() < cfg.branch_share else "person"
        if kind == "person":
            color = np.asarray(self.SHIRTS[int(rng.integers(len(self.SHIRTS)))], np.float32)
        else:
            color = np.asarray((0.16, 0.32, 0.10), np.float32) * float(rng.uniform(0.7, 1.3))
        side = float(rng.choice((-1.0, 1.0)))
        frames = int(rng.integers(cfg.frames[0], cfg.frames[1] + 1))
        cover = float(rng.uniform(*cfg.cover))
        return Occluder(kind, frames, cover, float(rng.uniform(*cfg.distance_m)), color,
                        0.5 - side * float(rng.uniform(0.0, 0.3)), side * float(rng.uniform(0.05, 0.2)))  # fmt: skip

    def step(self, near: bool = False) -> Occluder | None:
        """The occluder in view at the next frame, if any (``near``: people or a junction close by)."""
        if self.current is not None:
            self.current.age += 1
            if self.current.age >= self.current.frames:
                self.current = None
        p = self.cfg.probability_per_frame * (self.cfg.near_factor if near else 1.0)
        if self.current is None and self.rng.random() < p:
            self.current = self._start()
        return self.current

    def mask(self, occ: Occluder, shape: tuple[int, int]) -> np.ndarray:
        """Pixels covered by ``occ`` at its current age: a torso band or a leafy blob."""
        h, w = shape
        cu = (occ.start_u + occ.step_u * occ.age) * w
        half = 0.5 * occ.cover * w
        u = np.arange(w, dtype=np.float32)[None, :]
        v = np.arange(h, dtype=np.float32)[:, None]
        if occ.kind == "person":  # a torso: a band with rounded shoulders, from the top or bottom edge
            shoulder = np.clip((v / max(h - 1, 1)) * 6.0, 0.0, 1.0)
            return np.abs(u - cu) <= half * (0.75 + 0.25 * shoulder)
        wobble = smooth_field(self.rng, shape, max(4.0, 0.15 * w))
        ellipse = ((u - cu) / half) ** 2 + ((v - 0.2 * h) / (0.7 * h)) ** 2
        return ellipse + 0.35 * wobble < 1.0

    def paint(self, occ: Occluder, img: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Paint ``occ`` into ``img`` and ``range_m`` in place; returns its mask."""
        m = self.mask(occ, range_m.shape)
        if not m.any():
            return m
        h = range_m.shape[0]
        shade = 0.75 + 0.35 * np.linspace(1.0, 0.0, h, dtype=np.float32)[:, None]  # lit from above
        texture = 1.0 + 0.25 * smooth_field(self.rng, range_m.shape, 3.0 if occ.kind == "branch" else 12.0)
        color = occ.color[None, None, :] * (shade * texture)[..., None]
        img[m] = color[m]
        range_m[m] = occ.distance_m * (1.0 + 0.03 * smooth_field(self.rng, range_m.shape, 16.0)[m])
        return m


def effect_streams(seed: np.random.SeedSequence) -> dict[str, np.random.Generator]:
    """One random stream per effect, the same on every call (``SeedSequence.spawn`` would advance)."""
    return {
        name: np.random.default_rng(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, i)))
        for i, name in enumerate(RealismConfig.effects())
    }


class SensorRealism:
    """The camera's realism effects on one route, stepped frame by frame (each with its own stream)."""

    def __init__(self, cfg: RealismConfig, frame_rate_hz: float, seed: np.random.SeedSequence) -> None:
        cfg.check(frame_rate_hz)
        self.cfg = cfg
        self.rngs = effect_streams(seed)
        self.exposure = ExposureSwings(cfg.auto_exposure, frame_rate_hz, self.rngs["auto_exposure"])
        self.occluders = CloseOccluders(cfg.close_occlusion, self.rngs["close_occlusion"])
        self.last: dict = {}

    def capture(
        self,
        world: World,
        camera: Camera,
        pose: CameraPose,
        time,
        rng: np.random.Generator | None,
        exposure: float,
        yaw_rate: float,
        pitch_rate: float,
        near: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the rig logs at one pose: ``World.render``'s (rgb, xyz, seg) with the enabled effects.

        ``near``: people or a junction close by (close occluders start more often).

        ``rng`` is the render stream of the per-pixel sensor noise (None: none), drawn in the same order
        as ``World.render``, so with every effect off the output is exactly ``World.render``'s.
        """
        img, range_m, seg = world.render_linear(pose, camera, time)
        img, seen, factor = self.image(img, range_m, yaw_rate, pitch_rate, camera.fx, camera.fy, near)
        rgb = expose(img, exposure * factor, rng, camera.cfg.pixel_noise_std)
        seen = self.depth_range(seen)
        xyz = self.depth_holes(camera.measure_cloud(seen, rng), seen, seg)
        return rgb, xyz, seg

    def image(
        self,
        img: np.ndarray,
        range_m: np.ndarray,
        yaw_rate: float,
        pitch_rate: float,
        fx: float,
        fy: float,
        near: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The camera's view of the clean linear image and range: (image, range, exposure factor)."""
        cfg = self.cfg
        info = {"occluded_share": 0.0, "exposure_ev": 0.0}
        if cfg.close_occlusion.enabled:
            occ = self.occluders.step(near)
            if occ is not None:
                img, range_m = img.copy(), range_m.copy()
                info["occluded_share"] = float(self.occluders.paint(occ, img, range_m).mean())
        if cfg.motion_blur.enabled:
            img = motion_blur(cfg.motion_blur, img, yaw_rate, pitch_rate, fx, fy)
        factor = 1.0
        if cfg.auto_exposure.enabled:
            info["exposure_ev"] = self.exposure.step()
            factor = 2.0 ** info["exposure_ev"]
        self.last = info
        return img, range_m, factor

    def depth_range(self, range_m: np.ndarray) -> np.ndarray:
        """The range the stereo matcher sees (flicker added)."""
        if not self.cfg.depth_flicker.enabled:
            return range_m
        return flicker_range(self.cfg.depth_flicker, range_m, self.rngs["depth_flicker"])

    def depth_holes(self, xyz: np.ndarray, range_m: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """``xyz`` with this frame's stereo holes set to NaN."""
        self.last["hole_share"] = 0.0
        if not self.cfg.depth_holes.enabled:
            return xyz
        valid = np.isfinite(xyz[..., 0])
        holes = hole_mask(self.cfg.depth_holes, valid, seg, edge_mask(range_m, seg), self.rngs["depth_holes"])
        self.last["hole_share"] = float(holes.sum() / max(1, valid.sum()))
        xyz = xyz.copy()
        xyz[holes] = np.nan
        return xyz

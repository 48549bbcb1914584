"""Tiny hand-made Go2 routes for data tests, written with the layout functions.

Numbers are chosen so that indices and values can be computed by hand:

- frame i is named ``f"{i:05d}"``; the robot walks north at ``step_m`` metres per frame, odometry
  x = i * step_m (forward), yaw 0; GNSS latitude grows by ``step_m`` metres per frame (WGS84 radius);
- rgb of frame i is a constant colour (R, G, B) = (i % 256, 100, 200);
- the cloud of every frame is the constant ZED point (x fwd 3, y left 4, z up 0): range 5 m;
- seg of frame i is the constant trainId i % 19.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from seqdeepipc.data import layout
from seqdeepipc.navigation import geo

LAT0, LON0 = 34.70, 137.41
M_PER_DEG_LAT = float(geo.wgs84_radii(LAT0)[0]) * np.pi / 180.0


def north(metres: float) -> float:
    """Latitude ``metres`` north of LAT0 (exact in the WGS84 local transform at LAT0)."""
    return LAT0 + metres / M_PER_DEG_LAT


def default_rgb(i: int, hw: tuple[int, int]) -> np.ndarray:
    img = np.zeros((*hw, 3), np.uint8)
    img[...] = (i % 256, 100, 200)
    return img


def default_cloud(i: int, hw: tuple[int, int]) -> np.ndarray:
    cloud = np.zeros((*hw, 3), np.float32)
    cloud[...] = (3.0, 4.0, 0.0)
    return cloud


def default_seg(i: int, hw: tuple[int, int]) -> np.ndarray:
    return np.full(hw, i % 19, np.uint8)


def write_frame(
    route_dir: Path, stem: str, meta: dict, rgb: np.ndarray, cloud: np.ndarray, seg: np.ndarray
) -> None:
    layout.write_yaml(layout.meta_file(route_dir, stem), meta)
    for path in (
        layout.rgb_file(route_dir, stem),
        layout.cloud_file(route_dir, stem),
        layout.seg_file(route_dir, stem),
    ):
        path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(layout.rgb_file(route_dir, stem)), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    np.save(layout.cloud_file(route_dir, stem), cloud)
    assert cv2.imwrite(str(layout.seg_file(route_dir, stem)), seg)


def quaternion_from_yaw(yaw: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]


def write_route(
    root: Path,
    split: str,
    name: str,
    n_frames: int,
    *,
    hw: tuple[int, int] = (4, 8),
    step_m: float = 1.0,
    positions: np.ndarray | None = None,
    yaws: np.ndarray | None = None,
    latlon: np.ndarray | None = None,
    ctrl: np.ndarray | None = None,
    rp_lats: list[float] | None = None,
    rp_lons: list[float] | None = None,
    rgb: Callable[[int, tuple[int, int]], np.ndarray] = default_rgb,
    cloud: Callable[[int, tuple[int, int]], np.ndarray] = default_cloud,
    seg: Callable[[int, tuple[int, int]], np.ndarray] = default_seg,
    stems: list[str] | None = None,
) -> Path:
    """Write one route; returns its folder. Defaults: straight north, route points far ahead."""
    route_dir = layout.split_dir(root, split) / name
    i = np.arange(n_frames, dtype=np.float64)
    if positions is None:
        positions = np.stack([i * step_m, np.zeros(n_frames), np.zeros(n_frames)], axis=1)
    if yaws is None:
        yaws = np.zeros(n_frames)
    if latlon is None:
        latlon = np.stack([[north(k * step_m) for k in i], np.full(n_frames, LON0)], axis=1)
    if ctrl is None:
        ctrl = np.stack([i / 100.0, np.full(n_frames, 0.5), -i / 100.0, np.zeros(n_frames)], axis=1)
    if rp_lats is None:
        rp_lats, rp_lons = [north(1000.0), north(2000.0)], [LON0, LON0]
    stems = stems or [f"{k:05d}" for k in range(n_frames)]
    layout.write_routepoints(route_dir, rp_lats, rp_lons)
    for k, stem in enumerate(stems):
        meta = {
            "local_position_xyz": [float(v) for v in positions[k]],
            "local_orientation_xyzw": quaternion_from_yaw(float(yaws[k])),
            "global_position_latlon": [float(v) for v in latlon[k]],
            "ctrl_lxy_rxy": [float(v) for v in ctrl[k]],
        }
        write_frame(route_dir, stem, meta, rgb(k, hw), cloud(k, hw), seg(k, hw))
    return route_dir

"""The ZED 2i camera of the synthetic Go2: pinhole rays, mount, pose and the stereo depth model.

Camera frame = ZED RIGHT_HANDED_Z_UP_X_FWD: x forward, y left, z up. Rotations follow the same
right-handed convention, so a positive pitch (about the left axis) tilts the optical axis DOWN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraConfig:
    """Camera intrinsics, mount and depth sensor; defaults are the ZED 2i on the Go2's back."""

    width: int = 256
    height: int = 144
    hfov_deg: float = 105.0
    mount_height_m: float = 0.45  # optical centre above flat ground with the body at rest
    mount_pitch_deg: float = 5.0  # tilted down
    mount_forward_m: float = 0.10  # ahead of the body's centre
    body_center_height_m: float = 0.30  # the gait pitches and rolls the body about this point
    depth_min_m: float = 0.3
    depth_max_m: float = 20.0
    depth_noise_k_per_m: float = 1.0 / 300.0  # sigma = k * range^2: 1 % at 3 m, 5 % at 15 m
    far_inf_fraction: float = 0.05  # share of too-far / sky pixels reported +inf instead of NaN
    dropout_fraction: float = 0.003  # random NaN holes (textureless matches)
    occlusion_jump_rel: float = 0.15  # a relative range jump this large leaves a stereo shadow
    occlusion_width_px: int = 1
    pixel_noise_std: float = 2.0  # RGB sensor noise in 8-bit units

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 2:
            raise ValueError(f"camera size must be at least 2x2 pixels, got {self.width}x{self.height}")
        if not 1.0 < self.hfov_deg < 179.0:
            raise ValueError(f"camera hfov_deg must be in (1, 179), got {self.hfov_deg}")


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def euler_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll); positive pitch = nose down, positive roll = left side up."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@dataclass(frozen=True)
class CameraPose:
    """Camera position (world x east, y north, z up) and rotation world <- camera."""

    position: np.ndarray
    rotation: np.ndarray

    @staticmethod
    def from_euler(
        x: float, y: float, z: float, yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0
    ) -> CameraPose:
        """A camera at (x, y, z) looking along ``yaw`` (CCW from east), ``pitch`` down, ``roll``."""
        return CameraPose(np.array([x, y, z], dtype=float), euler_zyx(yaw, pitch, roll))


def mounted_camera_pose(
    cfg: CameraConfig,
    x: float,
    y: float,
    yaw: float,
    bob_m: float = 0.0,
    pitch: float = 0.0,
    roll: float = 0.0,
) -> CameraPose:
    """The camera pose for the robot at (x, y, yaw) with the gait's body offsets (bob, pitch, roll)."""
    r_body = euler_zyx(yaw, pitch, roll)
    centre = np.array([x, y, cfg.body_center_height_m + bob_m])
    offset = np.array([cfg.mount_forward_m, 0.0, cfg.mount_height_m - cfg.body_center_height_m])
    return CameraPose(centre + r_body @ offset, r_body @ rot_y(math.radians(cfg.mount_pitch_deg)))


class Camera:
    """Pinhole rays of one camera size and the ZED-like depth measurement."""

    def __init__(self, cfg: CameraConfig | None = None) -> None:
        self.cfg = cfg = cfg or CameraConfig()
        self.width, self.height = cfg.width, cfg.height
        self.fx = self.fy = (cfg.width / 2.0) / math.tan(math.radians(cfg.hfov_deg) / 2.0)
        self.cx = (cfg.width - 1) / 2.0
        self.cy = (cfg.height - 1) / 2.0
        u, v = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height, dtype=np.float64))
        d = np.stack([np.full_like(u, self.fx), -(u - self.cx), -(v - self.cy) * self.fx / self.fy], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        self.dirs = d.astype(np.float32)  # H x W x 3 unit rays in the camera frame

    def intrinsics(self) -> dict:
        """fx, fy, cx, cy, width, height (pixels) of the pinhole model."""
        return {
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "width": int(self.width),
            "height": int(self.height),
        }

    def project(self, pts_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (u, v) of camera-frame points (x forward must be > 0)."""
        x = pts_cam[..., 0]
        return self.cx - self.fx * pts_cam[..., 1] / x, self.cy - self.fy * pts_cam[..., 2] / x

    def measure_cloud(self, rng_m: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """ZED-like XYZ (H x W x 3 float32, camera frame) from the true range along each ray.

        Valid between depth_min_m and depth_max_m, with noise sigma = k * range^2 along the ray. Sky and
        far pixels are NaN (a few +inf), too-near ones -inf, the far side of depth edges NaN (stereo
        occlusion), plus a few random holes. ``rng=None`` gives the noise-free measurement.
        """
        cfg = self.cfg
        r = rng_m.astype(np.float64)
        finite = np.isfinite(r)
        if rng is not None:
            noisy = r + cfg.depth_noise_k_per_m * np.where(finite, r, 0.0) ** 2 * rng.standard_normal(r.shape)
        else:
            noisy = r.copy()
        too_far = ~finite | (noisy > cfg.depth_max_m)
        too_near = finite & (noisy < cfg.depth_min_m)
        holes = np.zeros(r.shape, dtype=bool)
        if cfg.occlusion_jump_rel > 0 and r.shape[1] > 1:
            left, right = r[:, :-1], r[:, 1:]
            edge = np.where(np.isfinite(right), left > right * (1.0 + cfg.occlusion_jump_rel), False)
            shadow = np.zeros_like(holes)
            shadow[:, :-1] = edge
            for k in range(1, cfg.occlusion_width_px):
                shadow[:, : -k - 1] |= edge[:, k:]
            holes |= shadow & finite
        if rng is not None and cfg.dropout_fraction > 0:
            holes |= rng.random(r.shape) < cfg.dropout_fraction
        xyz = (self.dirs * np.where(too_far | too_near, 0.0, noisy)[..., None]).astype(np.float32)
        sentinel = np.full(r.shape, np.nan, dtype=np.float32)
        if rng is not None and cfg.far_inf_fraction > 0:
            sentinel[too_far & (rng.random(r.shape) < cfg.far_inf_fraction)] = np.inf
        sentinel[too_near] = -np.inf
        bad = too_far | too_near | holes
        xyz[bad] = sentinel[bad][:, None]
        return xyz

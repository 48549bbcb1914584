"""Sensor frames -> the network's per-frame inputs, exactly as the data module builds them.

The data module (``seqdeepipc.data.windows``) resizes with ``cv2.INTER_NEAREST`` and converts the ZED
cloud with :func:`seqdeepipc.data.windows.cloud_to_points_depth`. That module imports cv2, PyYAML and
``torch.utils.data``, which the robot need not have, so the two conversions are written here once in
numpy; ``tests/test_runtime.py`` checks that they give the data module's tensors bit for bit.

Colour normalisation is not done here: it lives inside the exported network.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

INVALID_POINTS = ("nan", "authors")
DEPTH_RANGE_M = 40.0
# The authors' nan_to_num of the cloud (authors-code-deepipc.md §9.3), as the data module's "authors" mode.
AUTHORS_NAN_M = 0.0
AUTHORS_POSINF_M = 39.99999
AUTHORS_NEGINF_M = 0.2


class FrameError(ValueError):
    """A sensor frame the runtime cannot use (wrong shape or dtype, NaN colours, no valid point)."""


@lru_cache(maxsize=64)
def nearest_indices(src: int, dst: int) -> np.ndarray:
    """Source indices of a nearest-neighbour resize of a length-``src`` axis to ``dst``.

    OpenCV's ``INTER_NEAREST`` rule: ``min(floor(i * (1 / (dst / src))), src - 1)`` in double precision.
    """
    if src < 1 or dst < 1:
        raise ValueError(f"nearest_indices: sizes must be >= 1, got src={src}, dst={dst}")
    inverse_scale = 1.0 / (float(dst) / float(src))
    idx = np.floor(np.arange(dst, dtype=np.float64) * inverse_scale).astype(np.int64)
    return np.minimum(idx, src - 1)


def resize_nearest(img: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """Nearest resize of an H x W (x C) array to ``size_hw`` by picking rows and columns."""
    h, w = size_hw
    if img.shape[:2] == (h, w):
        return img
    return img[nearest_indices(img.shape[0], h)][:, nearest_indices(img.shape[1], w)]


def cloud_to_points_depth(
    cloud: np.ndarray, invalid_points: str = "nan", depth_range_m: float = DEPTH_RANGE_M
) -> tuple[np.ndarray, np.ndarray]:
    """ZED cloud H x W x 3 (x forward, y left, z up; metres) -> points 2 x H x W, depth 1 x H x W.

    points = (x lateral right = -y_zed, z forward = x_zed); depth = clip(||xyz|| / depth_range_m, 0, 1).
    ``invalid_points="nan"``: a pixel with any non-finite coordinate is NaN in points and depth;
    ``"authors"``: per-coordinate nan -> 0, +inf -> 39.99999, -inf -> 0.2 first (the released loader).
    """
    xyz = np.asarray(cloud, dtype=np.float32)
    if invalid_points == "authors":
        xyz = np.nan_to_num(xyz, nan=AUTHORS_NAN_M, posinf=AUTHORS_POSINF_M, neginf=AUTHORS_NEGINF_M)
    elif invalid_points == "nan":
        invalid = ~np.isfinite(xyz).all(axis=2)
        if invalid.any():
            xyz = xyz.copy()
            xyz[invalid] = np.nan
    else:
        raise ValueError(f"invalid_points must be one of {INVALID_POINTS}, got {invalid_points!r}")
    points = np.stack([-xyz[:, :, 1], xyz[:, :, 0]])
    rng = np.sqrt(np.sum(xyz.astype(np.float64) ** 2, axis=2))
    depth = np.clip(rng / depth_range_m, 0.0, 1.0).astype(np.float32)[None]
    return points.astype(np.float32), depth


def check_rgb(rgb: np.ndarray) -> np.ndarray:
    """An H x W x 3 RGB frame as uint8 (float frames must hold finite 0..255 values)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FrameError(f"rgb must be H x W x 3 (RGB order), got shape {list(a.shape)}")
    if a.dtype == np.uint8:
        return a
    if a.dtype.kind != "f":
        raise FrameError(f"rgb must be uint8 (or float 0..255), got dtype {a.dtype}")
    if not np.isfinite(a).all():
        raise FrameError("rgb has NaN or infinite values")
    if a.min() < 0.0 or a.max() > 255.0:
        raise FrameError(f"rgb float values must lie in 0..255, got [{a.min():.4g}, {a.max():.4g}]")
    # rounding, not truncation: a float frame that came from uint8 survives the round trip exactly
    return np.rint(a).astype(np.uint8)


def check_cloud(cloud: np.ndarray) -> np.ndarray:
    """An H x W x 3 float XYZ cloud with at least one finite point."""
    a = np.asarray(cloud)
    if a.ndim != 3 or a.shape[2] < 3 or a.dtype.kind != "f":
        raise FrameError(f"xyz_cloud must be a float H x W x 3 array (XYZ), got {a.dtype} {list(a.shape)}")
    a = a[:, :, :3]
    if not np.isfinite(a).all(axis=2).any():
        raise FrameError("xyz_cloud has no finite point (all NaN / inf)")
    return a


def prepare_frame(
    rgb: np.ndarray,
    xyz_cloud: np.ndarray | None,
    input_size: tuple[int, int],
    invalid_points: str = "nan",
    depth_range_m: float = DEPTH_RANGE_M,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One sensor frame -> (rgb 1 x 3 x H x W uint8, points 1 x 2 x H x W, depth 1 x 1 x H x W).

    Each input is resized to ``input_size`` with the nearest rule of the data module (the cloud by
    picking pixels before the conversion, as the data module reads it). ``xyz_cloud=None`` (a net that
    reads no cloud) gives empty points and depth. Raises :class:`FrameError` for unusable input.
    """
    h, w = (int(v) for v in input_size)
    image = resize_nearest(check_rgb(rgb), (h, w))
    rgb_t = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]
    if xyz_cloud is None:
        empty = torch.zeros(0)
        return rgb_t, empty, empty
    cloud = check_cloud(xyz_cloud)
    rows = nearest_indices(cloud.shape[0], h)
    cols = nearest_indices(cloud.shape[1], w)
    picked = np.asarray(cloud[rows][:, cols], dtype=np.float32)
    points, depth = cloud_to_points_depth(picked, invalid_points, depth_range_m)
    return rgb_t, torch.from_numpy(points)[None], torch.from_numpy(depth)[None]

"""Sensor frames -> network inputs: nearest resize and the ZED cloud conversion (numpy only).

One definition shared by the data module (training) and the onboard runtime, so preprocessing is
identical in both. Colour normalisation is not here: it lives inside the network.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

# Depth target = range / DEPTH_RANGE_M clipped to [0, 1] (docs/batch.md: "/40"). The authors divide by
# 39.99999 (AUTHORS_DEPTH_RANGE_M), the same number they substitute for +inf.
DEPTH_RANGE_M = 40.0
AUTHORS_DEPTH_RANGE_M = 39.99999
INVALID_POINTS = ("nan", "authors")
# The authors' nan_to_num of the cloud, as the data module's "authors" mode
# (docs/authors_code.md#per-sample-conversions).
AUTHORS_NAN_M = 0.0
AUTHORS_POSINF_M = 39.99999
AUTHORS_NEGINF_M = 0.2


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


def check_cloud(cloud: np.ndarray, path: object, expected_hw: tuple[int, int] | None = None) -> None:
    """Refuse a stored cloud (read from ``path``, which the message names) that is not an H x W x 3 (or
    more channels) float array, or whose H x W is not ``expected_hw``, the frame's image size."""
    if cloud.ndim != 3 or cloud.shape[2] < 3 or cloud.dtype.kind != "f":
        raise ValueError(
            f"{path}: cloud: expected an H x W x 3 float array (XYZ), got dtype {cloud.dtype} shape {cloud.shape}"
        )
    if expected_hw is not None and tuple(cloud.shape[:2]) != tuple(expected_hw):
        raise ValueError(
            f"{path}: cloud: shape {cloud.shape}; expected {tuple(expected_hw)} x 3 like the frame's rgb image"
        )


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

"""Sensor frames -> the network's per-frame inputs, exactly as the data module builds them.

The resize and the cloud conversion are :mod:`seqdeepipc.navigation.frames`, the same functions the data module
uses; ``tests/test_runtime.py`` checks the result equals the data module's tensors bit for bit.

Colour normalisation is not done here: it lives inside the exported network.
"""

from __future__ import annotations

import numpy as np
import torch

from seqdeepipc.navigation.frames import DEPTH_RANGE_M, cloud_to_points_depth, nearest_indices, resize_nearest


class FrameError(ValueError):
    """A sensor frame the runtime cannot use (wrong shape or dtype, NaN colours, no valid point)."""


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

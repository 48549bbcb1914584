"""Input probes for the test: how much a network's outputs owe to one group of its inputs.

``blank_camera`` replaces every camera input the network reads with a frame that shows no scene:

- the RGB becomes one uniform colour, the batch's mean per frame slot and channel;
- the points and the depth become what the data module writes for an invalid pixel: NaN with
  ``invalid_points=nan``, the authors' fill values with ``invalid_points=authors``. That is a depth
  camera that returns nothing, so the BEV is empty.

``blank_current`` blanks only the newest frame of each window (index K - 1 of the B x K camera keys),
with exactly those values, and leaves the K - 1 older frames as they are: what a sequence model owes to
the frame it acts on rather than to its history. At K = 1 it is ``blank_camera``.

The measurements (route points, command, speed) and the labels stay as they are. If a head's test error
does not change under the probe, that head does not use the camera.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from seqdeepipc.navigation.frames import DEPTH_RANGE_M, cloud_to_points_depth


def invalid_pixel(invalid_points: str, depth_range_m: float = DEPTH_RANGE_M) -> tuple[Tensor, Tensor]:
    """The points (2,) and depth (1,) the data module writes for a pixel the camera returned nothing for."""
    nothing = np.full((1, 1, 3), np.nan, dtype=np.float32)
    points, depth = cloud_to_points_depth(nothing, invalid_points, depth_range_m)
    return torch.from_numpy(points[:, 0, 0]), torch.from_numpy(depth[:, 0, 0])


def _filled(like: Tensor, per_channel: Tensor) -> Tensor:
    """``like``'s shape (... x C x H x W), every pixel set to ``per_channel`` (broadcast over the rest)."""
    value = per_channel.to(device=like.device, dtype=like.dtype)
    return value.expand_as(like).contiguous()


def blank_camera(
    inputs: dict[str, Tensor], invalid_points: str, depth_range_m: float = DEPTH_RANGE_M
) -> dict[str, Tensor]:
    """``inputs`` with the camera's images blanked (see the module docstring); the other keys unchanged."""
    out = dict(inputs)
    if "rgb" in out:
        rgb = out["rgb"]
        mean = rgb.float().mean(dim=(0, -2, -1), keepdim=True)  # per frame slot and channel
        out["rgb"] = _filled(rgb, mean.round() if not rgb.is_floating_point() else mean)
    points, depth = invalid_pixel(invalid_points, depth_range_m)
    for key, value in (("points", points), ("depth", depth)):
        if key in out:
            out[key] = _filled(out[key], value.view(-1, 1, 1))
    return out


CAMERA_KEYS = ("rgb", "points", "depth")  # B x K x ...: what the probes blank


def blank_current(
    inputs: dict[str, Tensor], invalid_points: str, depth_range_m: float = DEPTH_RANGE_M
) -> dict[str, Tensor]:
    """``inputs`` with the newest frame of each window blanked as :func:`blank_camera` blanks it."""
    # blank_camera's values are per frame slot, so its frame K - 1 is the newest frame blanked, bit for bit
    blanked = blank_camera(inputs, invalid_points, depth_range_m)
    out = dict(inputs)
    for key in CAMERA_KEYS:
        if key in out:
            out[key] = torch.cat([inputs[key][:, :-1], blanked[key][:, -1:]], dim=1)
    return out


# name -> probe(inputs, invalid_points, depth_range_m); the names ``probe=`` and test sets accept
PROBES: dict[str, Callable[..., dict[str, Tensor]]] = {
    "blank_camera": blank_camera,
    "blank_current": blank_current,
}


def check_probe(probe: str | None) -> str | None:
    if probe is not None and probe not in PROBES:
        raise ValueError(f"probe must be one of {list(PROBES)} or null, got {probe!r}")
    return probe


def make_probe(
    probe: str | None, invalid_points: str, depth_range_m: float = DEPTH_RANGE_M
) -> Callable[[dict[str, Tensor]], dict[str, Tensor]] | None:
    """The named probe bound to the data's invalid-pixel encoding, as a function of the inputs; None for none."""
    if check_probe(probe) is None:
        return None
    return functools.partial(PROBES[probe], invalid_points=invalid_points, depth_range_m=depth_range_m)

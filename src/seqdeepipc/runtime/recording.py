"""A recorded route (the dataset layout) read with the robot's install: numpy, PyYAML and OpenCV.

What a replay needs from a route folder: the frame stems (sorted ``meta/*.yml``), each frame's GNSS fix
and recorded joystick (``meta``), the route points (``<route>_routepoint_list.yml``), the RGB image
(``camera/rgb``, :func:`.files.read_rgb`), the ZED cloud (``camera/depth/cld_interp``, ``np.load``) and
the recording's frame rate (``dataset.yml``); YAML through :func:`.files.read_yaml_file`. The file names
are the data layout's (``seqdeepipc.data.layout``, restated here: the runtime imports nothing of
``seqdeepipc.data``).

Only what the replay uses is checked (per-frame keys and lengths); ``python -m seqdeepipc.data.check``
validates a whole dataset on a machine with the training stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seqdeepipc.navigation.frames import check_cloud
from seqdeepipc.runtime.files import read_rgb, read_yaml_file

METADATA_FILE = "dataset.yml"
META_LATLON = "global_position_latlon"
META_CTRL = "ctrl_lxy_rxy"


def _numbers(value, n: int, path: Path, key: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{path}: field {key!r}: expected a list of {n} numbers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{path}: field {key!r}: expected {n} finite numbers, got {value!r}")
        out.append(float(v))
    return out


@dataclass
class RecordedRoute:
    """The frames of one route folder: stems, fixes (N x 2 degrees), joystick (N x 4), route points."""

    route_dir: Path
    stems: list[str]
    latlon: np.ndarray
    ctrl: np.ndarray
    rp_lats: list[float]
    rp_lons: list[float]

    @property
    def n_frames(self) -> int:
        return len(self.stems)

    @classmethod
    def load(cls, route_dir: str | Path) -> RecordedRoute:
        from seqdeepipc.runtime.navigator import read_route_file

        route_dir = Path(route_dir)
        meta_dir = route_dir / "meta"
        stems = sorted(p.stem for p in meta_dir.glob("*.yml")) if meta_dir.is_dir() else []
        if not stems:
            raise FileNotFoundError(f"{meta_dir}: no frames (expected meta/<stem>.yml per frame)")
        latlon, ctrl = [], []
        for stem in stems:
            path = meta_dir / f"{stem}.yml"
            meta = read_yaml_file(path)
            if not isinstance(meta, dict):
                raise ValueError(f"{path}: expected a mapping of meta fields, got {type(meta).__name__}")
            for key in (META_LATLON, META_CTRL):
                if key not in meta:
                    raise ValueError(f"{path}: field {key!r} missing")
            latlon.append(_numbers(meta[META_LATLON], 2, path, META_LATLON))
            ctrl.append(_numbers(meta[META_CTRL], 4, path, META_CTRL))
        lats, lons = read_route_file(route_dir)
        return cls(route_dir, stems, np.array(latlon), np.array(ctrl), lats, lons)

    def frame_files(self, i: int) -> dict[str, Path]:
        stem = self.stems[i]
        return {
            "rgb": self.route_dir / "camera" / "rgb" / f"{stem}.png",
            "cloud": self.route_dir / "camera" / "depth" / "cld_interp" / f"{stem}.npy",
        }

    def rgb(self, i: int) -> np.ndarray:
        return read_rgb(self.frame_files(i)["rgb"])

    def cloud(self, i: int, expected_hw: tuple[int, int] | None = None) -> np.ndarray:
        """The ZED cloud (x forward, y left, z up; metres) as float32 H x W x 3."""
        path = self.frame_files(i)["cloud"]
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing cloud file")
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise ValueError(
                f"{path}: cloud: cannot read as .npy ({e}); expected an H x W x 3 float array"
            ) from None
        check_cloud(arr, path, expected_hw)
        return np.ascontiguousarray(arr[:, :, :3], dtype=np.float32)


def recorded_frame_rate(route_dir: str | Path) -> float | None:
    """``frame_rate_hz`` of the dataset root above ``route_dir`` (its ``dataset.yml``), or None."""
    path = Path(route_dir).parent.parent / METADATA_FILE
    if not path.is_file():
        return None
    meta = read_yaml_file(path)
    rate = meta.get("frame_rate_hz") if isinstance(meta, dict) else None
    if rate is None:
        return None
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
        raise ValueError(f"{path}: field 'frame_rate_hz' must be a positive number, got {rate!r}")
    return float(rate)

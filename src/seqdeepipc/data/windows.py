"""K-frame windows over routes: the authors' sampling, a pickle-free index cache and the Dataset.

Sampling (docs/authors_code.md#sampling, ``Go2_Data``): for a route of N sorted frames the loader runs
``for i in range(bearing_gap, N - (K-1)*seq_gap - n_waypoints*wp_gap)``; the upper bound is
**exclusive** (Python ``range``), so the last start is N - (K-1)*seq_gap - n_waypoints*wp_gap - 1 and
its last waypoint frame is exactly N - 1. A window starting at i has input frames
i, i+seq_gap, ..., current = i + (K-1)*seq_gap, and waypoint frames current + k*wp_gap, k = 1..N.
The start at ``bearing_gap`` is the authors' (it does not depend on K). Windows never cross routes.

The index (targets of every window) is cached as JSON under ``<root>/.seqdeepipc_cache/``, keyed by the
sampling parameters (file name) and by the names, sizes and mtimes of the route files (inside), so
editing, touching or adding a file rebuilds it.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from seqdeepipc.data import layout
from seqdeepipc.data.route import DataError, Problem, Route, inspect_route, read_cloud, read_rgb, read_seg
from seqdeepipc.errors import InputError
from seqdeepipc.navigation import geo
from seqdeepipc.navigation.frames import (  # noqa: F401  (re-exported: the data module's public names)
    AUTHORS_DEPTH_RANGE_M,
    AUTHORS_NAN_M,
    AUTHORS_NEGINF_M,
    AUTHORS_POSINF_M,
    DEPTH_RANGE_M,
    INVALID_POINTS,
    cloud_to_points_depth,
    nearest_indices,
    resize_nearest,
)

SPEED_UNITS = ("mps", "authors_kmh_x25")
RP_TRACK_FROM = ("route_start", "first_window")
CACHE_DIR_NAME = ".seqdeepipc_cache"
CACHE_VERSION = 1

# Raw trainId -> class id: trainId + 1, 255 (ignore) wraps to 0 = none, as the authors' uint8 "+ 1".
SEG_LUT = ((np.arange(256) + 1) % 256).astype(np.int64)


class SkippedRouteWarning(UserWarning):
    """A route too short for a single window: counted in ``skipped`` and not an error."""


# ---------------------------------------------------------------------------------------------
# sampling
# ---------------------------------------------------------------------------------------------


def window_starts(
    n_frames: int,
    seq_len: int = 3,
    seq_gap: int = 3,
    wp_gap: int = 5,
    n_waypoints: int = 5,
    bearing_gap: int = 5,
) -> range:
    """Start frames of the windows of a route with ``n_frames`` frames (authors' exclusive bound)."""
    return range(bearing_gap, n_frames - (seq_len - 1) * seq_gap - n_waypoints * wp_gap)


@dataclass(frozen=True)
class FrameTargets:
    """Per-frame quantities derived from a route's meta arrays (all length N = frames of the route).

    ``route_points`` is N x 2 x 2 (rp1, rp2) in the local frame; frames before the tracker's start
    frame are NaN and their ``command`` is -1 (never part of a window).
    """

    bearing: np.ndarray  # radians, clockwise from north (geo "paper" convention)
    speed: np.ndarray
    route_points: np.ndarray
    command: np.ndarray


@dataclass(frozen=True)
class WindowParams:
    """Everything that decides which windows exist and their targets (the cache key)."""

    seq_len: int = 3
    seq_gap: int = 3
    wp_gap: int = 5
    n_waypoints: int = 5
    bearing_gap: int = 5
    rp_close: float = geo.GO2_RP_CLOSE_M
    tau1: float = geo.GO2_TAU1_M
    tau2: float = geo.GO2_TAU2_M
    command_priority: str = "left_first"
    speed_unit: str = "mps"
    geo_constants: str = "wgs84"
    frame_rate_hz: float = geo.GO2_FRAME_RATE_HZ
    bearing_hold: bool = True
    rp_track_from: str = "route_start"

    def __post_init__(self) -> None:
        for name in ("seq_len", "seq_gap", "wp_gap", "n_waypoints", "bearing_gap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")
        choices = {
            "command_priority": ("left_first", "right_first"),
            "speed_unit": SPEED_UNITS,
            "geo_constants": ("wgs84", "authors"),
            "rp_track_from": RP_TRACK_FROM,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InputError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not self.frame_rate_hz > 0 or not self.rp_close > 0:
            raise InputError(
                f"frame_rate_hz and rp_close must be > 0, got {self.frame_rate_hz}, {self.rp_close}"
            )

    @property
    def min_frames(self) -> int:
        """Frames a route needs for one window."""
        return self.bearing_gap + (self.seq_len - 1) * self.seq_gap + self.n_waypoints * self.wp_gap + 1

    def starts(self, n_frames: int) -> range:
        return window_starts(
            n_frames, self.seq_len, self.seq_gap, self.wp_gap, self.n_waypoints, self.bearing_gap
        )

    def input_frames(self, start: int) -> list[int]:
        return [start + k * self.seq_gap for k in range(self.seq_len)]

    def current_frame(self, start: int) -> int:
        return start + (self.seq_len - 1) * self.seq_gap

    def waypoint_frames(self, start: int) -> list[int]:
        c = self.current_frame(start)
        return [c + k * self.wp_gap for k in range(1, self.n_waypoints + 1)]

    def track_from(self) -> int:
        """First frame the route tracker sees: 0, or the first window's current frame (authors)."""
        return 0 if self.rp_track_from == "route_start" else self.current_frame(self.bearing_gap)

    def targets(self, route: Route) -> FrameTargets:
        """Bearing, speed, route points and command of every frame of ``route``.

        The route tracker is stateful: it walks the frames in order from :meth:`track_from` on (the
        authors start it at the first window's current frame; from frame 0 the robot's view online).
        """
        bearing = route.bearing(self.bearing_gap, self.bearing_hold, self.geo_constants)
        speed = route.speed(self.bearing_gap, self.frame_rate_hz, self.speed_unit, self.geo_constants)
        n = route.n_frames
        rp = np.full((n, 2, 2), np.nan)
        command = np.full(n, -1, dtype=np.int64)
        start = self.track_from()
        if start < n:
            lat, lon = route.latlon[start:, 0], route.latlon[start:, 1]
            rp[start:] = geo.route_points_along(
                lat, lon, bearing[start:], route.rp_lats, route.rp_lons, self.rp_close, self.geo_constants
            )
            command[start:] = geo.infer_command(
                rp[start:, 0, 0], rp[start:, 1, 0], self.tau1, self.tau2, self.command_priority
            )
        return FrameTargets(bearing, speed, rp, command)

    def digest(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True, default=float)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# the index
# ---------------------------------------------------------------------------------------------

_ARRAY_FIELDS = {
    "route": np.int64,
    "start": np.int64,
    "current": np.int64,
    "waypoints": np.float64,
    "route_points": np.float64,
    "speed": np.float64,
    "command": np.int64,
    "control": np.float64,
    "bearing": np.float64,
    "lat": np.float64,
    "lon": np.float64,
}


@dataclass
class WindowIndex:
    """All windows of a split as arrays (M windows); ``routes``/``stems`` name their frames."""

    routes: list[str]
    stems: list[list[str]]
    route: np.ndarray  # M, index into routes
    start: np.ndarray  # M
    current: np.ndarray  # M
    waypoints: np.ndarray  # M x N x 2, local frame of the current frame
    route_points: np.ndarray  # M x 2 x 2
    speed: np.ndarray  # M
    command: np.ndarray  # M
    control: np.ndarray  # M x 4, [lx, ly, rx, ry]
    bearing: np.ndarray  # M, rad clockwise from north
    lat: np.ndarray  # M
    lon: np.ndarray  # M
    skipped: list[tuple[str, int]] = field(default_factory=list)  # (route, frames) too short for a window

    def __len__(self) -> int:
        return int(self.route.shape[0])

    def per_route(self) -> dict[str, int]:
        counts = np.bincount(self.route, minlength=len(self.routes))
        return {name: int(c) for name, c in zip(self.routes, counts)}

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"routes": self.routes, "stems": self.stems, "skipped": self.skipped}
        out.update({k: getattr(self, k).tolist() for k in _ARRAY_FIELDS})
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any], params: WindowParams) -> WindowIndex:
        shapes = {"waypoints": (-1, params.n_waypoints, 2), "route_points": (-1, 2, 2), "control": (-1, 4)}
        arrays = {}
        for k, dtype in _ARRAY_FIELDS.items():
            a = np.asarray(data[k], dtype=dtype)
            arrays[k] = a.reshape(shapes[k]) if k in shapes else a.reshape(-1)
        return cls(
            routes=list(data["routes"]),
            stems=[list(s) for s in data["stems"]],
            skipped=[(str(n), int(f)) for n, f in data["skipped"]],
            **arrays,
        )


def build_index(routes: list[Route], params: WindowParams) -> WindowIndex:
    """Windows and their targets for already loaded routes (no file reads)."""
    cols: dict[str, list] = {k: [] for k in _ARRAY_FIELDS}
    skipped: list[tuple[str, int]] = []
    for r_idx, route in enumerate(routes):
        starts = np.asarray(params.starts(route.n_frames), dtype=np.int64)
        if starts.size == 0:
            skipped.append((route.name, route.n_frames))
            continue
        t = params.targets(route)
        current = starts + (params.seq_len - 1) * params.seq_gap
        offsets = params.wp_gap * np.arange(1, params.n_waypoints + 1)
        yaw = route.yaw
        xy = route.positions[:, :2]
        waypoints = np.stack([geo.odometry_to_local(xy, yaw, int(c), c + offsets) for c in current])
        cols["route"].append(np.full(starts.size, r_idx))
        cols["start"].append(starts)
        cols["current"].append(current)
        cols["waypoints"].append(waypoints)
        cols["route_points"].append(t.route_points[current])
        cols["speed"].append(t.speed[current])
        cols["command"].append(t.command[current])
        cols["control"].append(route.ctrl[current])
        cols["bearing"].append(t.bearing[current])
        cols["lat"].append(route.latlon[current, 0])
        cols["lon"].append(route.latlon[current, 1])
    empty_shapes = {
        "waypoints": (0, params.n_waypoints, 2),
        "route_points": (0, 2, 2),
        "control": (0, 4),
    }
    arrays = {
        k: (np.concatenate(v) if v else np.zeros(empty_shapes.get(k, (0,)))).astype(_ARRAY_FIELDS[k])
        for k, v in cols.items()
    }
    return WindowIndex(
        routes=[r.name for r in routes], stems=[list(r.stems) for r in routes], skipped=skipped, **arrays
    )


def load_routes(
    root: str | Path, split: str, route_names: list[str] | None = None, check_files: bool = True
) -> tuple[list[Route], list[Problem]]:
    """Load every route of a split (or the named ones); problems of all routes are collected."""
    names = layout.route_names(root, split) if route_names is None else list(route_names)
    routes, problems = [], []
    for name in names:
        route, found = inspect_route(layout.split_dir(root, split) / name, split, check_files)
        problems += found
        if route is not None and not found:
            routes.append(route)
    return routes, problems


def _route_signature(root: Path, split: str, names: list[str]) -> str:
    """Hash of (relative path, size, mtime_ns) of every file the index or the samples depend on."""
    h = hashlib.sha256()
    meta_file = root / layout.METADATA_FILE
    if meta_file.is_file():
        st = meta_file.stat()
        h.update(f"{layout.METADATA_FILE}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    base = layout.split_dir(root, split)
    for name in names:
        route_dir = base / name
        h.update(f"route\0{name}\n".encode())
        folders = [
            route_dir,
            route_dir / "meta",
            layout.rgb_file(route_dir, "x").parent,
            layout.cloud_file(route_dir, "x").parent,
            layout.seg_file(route_dir, "x").parent,
        ]
        for folder in folders:
            try:
                entries = sorted(os.scandir(folder), key=lambda e: e.name)
            except OSError:
                h.update(f"missing\0{folder.relative_to(root)}\n".encode())
                continue
            for e in entries:
                if e.is_file():
                    st = e.stat()
                    rel = os.path.relpath(e.path, root)
                    h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def cache_path(root: str | Path, split: str, params: WindowParams, names: list[str], cache_dir=None) -> Path:
    key = hashlib.sha256((params.digest() + "\0" + "\0".join(names)).encode()).hexdigest()[:16]
    folder = Path(cache_dir) if cache_dir is not None else Path(root) / CACHE_DIR_NAME
    return folder / f"{split}-{key}.json"


def load_index(
    root: str | Path,
    split: str,
    params: WindowParams,
    route_names: list[str] | None = None,
    cache: bool = True,
    cache_dir: str | Path | None = None,
) -> tuple[WindowIndex, bool]:
    """The window index of a split, from the cache when its files are unchanged; (index, cache_hit).

    Raises :class:`DataError` listing every problem of every route when a route is unusable. A route
    with too few frames is skipped with a :class:`SkippedRouteWarning` (also on a cache hit).
    """
    root = Path(root)
    names = layout.route_names(root, split) if route_names is None else list(route_names)
    path = cache_path(root, split, params, names, cache_dir)
    signature = _route_signature(root, split, names) if cache else ""
    index, hit = None, False
    if cache and path.is_file():
        try:
            data = json.loads(path.read_text())
            if data.get("version") == CACHE_VERSION and data.get("signature") == signature:
                index, hit = WindowIndex.from_json(data["index"], params), True
        except (OSError, ValueError, KeyError, TypeError):
            index = None  # unreadable cache: rebuild it
    if index is None:
        routes, problems = load_routes(root, split, names)
        if problems:
            raise DataError(problems, f"{layout.split_dir(root, split)}: routes have problems")
        index = build_index(routes, params)
        if cache:
            _write_cache(path, {"version": CACHE_VERSION, "params": asdict(params), "signature": signature,
                                "index": index.to_json()})  # fmt: skip
    for name, n in index.skipped:
        warnings.warn(
            f"{split}/{name}: {n} frames, fewer than the {params.min_frames} one window needs "
            f"(seq_len={params.seq_len}, seq_gap={params.seq_gap}, wp_gap={params.wp_gap}, "
            f"n_waypoints={params.n_waypoints}, bearing_gap={params.bearing_gap}); route skipped",
            SkippedRouteWarning,
            stacklevel=2,
        )
    return index, hit


def _write_cache(path: Path, data: dict) -> None:
    """Atomic write (parallel builders never see half a file); an unwritable root only warns."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data))
        os.replace(tmp, path)
    except OSError as e:
        warnings.warn(
            f"{path}: cannot write the window index cache ({e}); continuing without it", stacklevel=3
        )


# ---------------------------------------------------------------------------------------------
# per-sample conversions
# ---------------------------------------------------------------------------------------------


def seg_to_classes(seg: np.ndarray) -> np.ndarray:
    """Raw trainIds -> class ids 0..19 (trainId + 1, 255 -> 0) as int64."""
    return SEG_LUT[seg]


def read_frame(
    route_dir: Path,
    stem: str,
    input_size: tuple[int, int],
    invalid_points: str = "nan",
    depth_range_m: float = DEPTH_RANGE_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's network inputs and labels at ``input_size`` (nearest resize of every modality):
    rgb 3 x H x W uint8, points 2 x H x W and depth 1 x H x W float32, seg H x W int64 class ids.

    The only per-frame preprocessing: the raw loader and the packed cache (``data.pack``) both call it.
    """
    rgb_path = layout.rgb_file(route_dir, stem)
    rgb = read_rgb(rgb_path)
    hw = rgb.shape[:2]
    seg_path = layout.seg_file(route_dir, stem)
    seg = read_seg(seg_path)
    if seg.shape != hw:
        raise InputError(
            f"{seg_path}: seg: shape {seg.shape}; expected {hw} like the frame's rgb {rgb_path.name}"
        )
    rows = nearest_indices(hw[0], input_size[0])
    cols = nearest_indices(hw[1], input_size[1])
    cloud = read_cloud(layout.cloud_file(route_dir, stem), rows, cols, expected_hw=hw)
    points, depth = cloud_to_points_depth(cloud, invalid_points, depth_range_m)
    rgb = resize_nearest(rgb, input_size).transpose(2, 0, 1)
    seg = seg_to_classes(resize_nearest(seg, input_size))
    return rgb, points, depth, seg


# ---------------------------------------------------------------------------------------------
# the Dataset
# ---------------------------------------------------------------------------------------------


def resolve_frame_rate(root: str | Path, frame_rate_hz: float | None) -> float:
    """Frame rate: dataset.yml's ``frame_rate_hz`` if present, else the given value, else 1 Hz
    (the authors' ``hz = 1`` for the real recordings, which carry no dataset.yml)."""
    meta = layout.read_metadata(root)
    stored = meta.get("frame_rate_hz")
    if stored is not None:
        stored = float(stored)
        if frame_rate_hz is not None and float(frame_rate_hz) != stored:
            warnings.warn(
                f"{Path(root) / layout.METADATA_FILE}: frame_rate_hz {stored} overrides the given "
                f"{frame_rate_hz}",
                stacklevel=2,
            )
        return stored
    return float(frame_rate_hz) if frame_rate_hz is not None else geo.GO2_FRAME_RATE_HZ


class WindowDataset(Dataset):
    """The windows of one split; ``__getitem__`` returns the docs/batch.md schema without the B axis.

    Keys: rgb K x 3 x H x W uint8 (RGB), points K x 2 x H x W float32, depth K x 1 x H x W float32,
    seg K x H x W int64, route_points 2 x 2, speed (1,), command () int64, waypoints N x 2,
    control (control_dim,), meta dict. Every modality is resized to ``input_size`` with INTER_NEAREST.
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        params: WindowParams | None = None,
        input_size: tuple[int, int] = (128, 256),
        control_dim: int = 3,
        invalid_points: str = "nan",
        depth_range_m: float = DEPTH_RANGE_M,
        route_names: list[str] | None = None,
        cache: bool = True,
        cache_dir: str | Path | None = None,
    ) -> None:
        if control_dim not in (3, 4):
            raise InputError(f"control_dim must be 3 (lx, ly, rx) or 4 (lx, ly, rx, ry), got {control_dim!r}")
        if invalid_points not in INVALID_POINTS:
            raise InputError(f"invalid_points must be one of {INVALID_POINTS}, got {invalid_points!r}")
        h, w = (int(v) for v in input_size)
        if h < 1 or w < 1:
            raise InputError(f"input_size must be (H, W) with positive sizes, got {input_size!r}")
        self.root = Path(root)
        self.split = split
        self.params = params or WindowParams()
        self.input_size = (h, w)
        self.control_dim = control_dim
        self.invalid_points = invalid_points
        self.depth_range_m = float(depth_range_m)
        self.index, self.cache_hit = load_index(self.root, split, self.params, route_names, cache, cache_dir)
        self._split_dir = layout.split_dir(self.root, split)

    def __len__(self) -> int:
        return len(self.index)

    @property
    def skipped(self) -> list[tuple[str, int]]:
        return self.index.skipped

    def _frame(self, route_dir: Path, stem: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return read_frame(route_dir, stem, self.input_size, self.invalid_points, self.depth_range_m)

    def _window_frames(self, route: int, frames: list[int]) -> tuple[np.ndarray, ...]:
        """rgb, points, depth, seg of the frames ``frames`` of route ``route``, stacked (K first).

        The one step a packed cache replaces (``data.packed``); everything else of a sample is shared.
        """
        route_dir = self._split_dir / self.index.routes[route]
        stems = self.index.stems[route]
        parts = [self._frame(route_dir, stems[f]) for f in frames]
        return tuple(np.stack(p) for p in zip(*parts))

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not 0 <= i < len(self):
            raise IndexError(f"window {i} out of range for {len(self)} windows")
        ix, p = self.index, self.params
        r = int(ix.route[i])
        name, stems = ix.routes[r], ix.stems[r]
        rgb, points, depth, seg = self._window_frames(r, p.input_frames(int(ix.start[i])))
        current = int(ix.current[i])
        return {
            "rgb": torch.from_numpy(np.ascontiguousarray(rgb)),
            "points": torch.from_numpy(points),
            "depth": torch.from_numpy(depth),
            "seg": torch.from_numpy(seg),
            "route_points": torch.from_numpy(ix.route_points[i].astype(np.float32)),
            "speed": torch.tensor([ix.speed[i]], dtype=torch.float32),
            "command": torch.tensor(int(ix.command[i]), dtype=torch.int64),
            "waypoints": torch.from_numpy(ix.waypoints[i].astype(np.float32)),
            "control": torch.from_numpy(ix.control[i, : self.control_dim].astype(np.float32)),
            "meta": {
                "route": name,
                "stem": stems[current],
                "frame": current,
                "frames": [stems[f] for f in p.input_frames(int(ix.start[i]))],
                "lat": float(ix.lat[i]),
                "lon": float(ix.lon[i]),
                "bearing": float(ix.bearing[i]),
                "split": self.split,
            },
        }


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack every tensor along a new batch axis; ``meta`` stays a list of dicts."""
    if not samples:
        raise ValueError("collate: expected at least one sample")
    ready = getattr(samples, "stacked", {})  # fields a dataset already stacked (data.packed.StackedSamples)
    batch: dict[str, Any] = {
        k: ready[k] if k in ready else torch.stack([s[k] for s in samples]) for k in samples[0] if k != "meta"
    }
    batch["meta"] = [s["meta"] for s in samples]
    return batch

"""One recorded route: its validated frame list, per-frame meta arrays and the frame-file readers.

A :class:`Route` is what the window index is built from. Loading collects every problem of the
route (file, field, expected form) and raises them together as a :class:`DataError`, so a user fixes
a dataset in one pass instead of one traceback at a time.

A route gives its GNSS bearing and speed (:mod:`seqdeepipc.navigation.geo` on the meta arrays); the
per-frame targets under a window's sampling (route points, command: ``WindowParams.targets``) and the
sampling of windows live in :mod:`seqdeepipc.data.windows`.
"""

from __future__ import annotations

import math
import os
import re
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from seqdeepipc.data import layout
from seqdeepipc.navigation import geo
from seqdeepipc.navigation.frames import check_cloud

SEG_VALID_IDS = tuple(range(19)) + (layout.IGNORE_ID,)  # Cityscapes trainIds 0..18 and 255 = ignore
QUATERNION_NORM_TOL = 1e-3
CTRL_LIMIT = 1.0 + 1e-6  # joystick axes lie in [-1, 1]; a hair of slack for float round trips
_STEM_RE = re.compile(r"^(.*?)(\d+)$")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset: which file, which field, what was expected instead."""

    file: Path
    field: str
    expected: str

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.expected}"


class DataError(ValueError):
    """Every problem found, raised at once. ``problems`` keeps them for programs."""

    def __init__(self, problems: Iterable[Problem], header: str = "the dataset has problems") -> None:
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{header} ({len(self.problems)}):\n{lines}")


# ---------------------------------------------------------------------------------------------
# frame-file readers (shared by the Dataset and data.check)
# ---------------------------------------------------------------------------------------------


def _require_file(path: Path, what: str) -> None:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing {what} file (expected it per the dataset layout)")


def read_rgb(path: Path) -> np.ndarray:
    """An RGB frame as H x W x 3 uint8 in **RGB** order (cv2 decodes BGR; converted here)."""
    path = Path(path)
    _require_file(path, "rgb")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"{path}: rgb: cannot decode; expected an 8-bit colour PNG (corrupt or truncated?)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_seg(path: Path) -> np.ndarray:
    """A segmentation map as H x W uint8 of raw Cityscapes trainIds (0..18, 255 = ignore).

    A 3-channel PNG contributes its first channel as decoded by cv2 (B), as the authors' loader.
    Any other id is bad input and raises, naming the ids found.
    """
    path = Path(path)
    _require_file(path, "seg")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(
            f"{path}: seg: cannot decode; expected an 8-bit PNG of trainIds (corrupt or truncated?)"
        )
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(
            f"{path}: seg: expected an 8-bit single- or 3-channel PNG, "
            f"got dtype {img.dtype} shape {img.shape}"
        )
    ids = img if img.ndim == 2 else img[:, :, 0]
    counts = np.bincount(ids.ravel(), minlength=256)
    bad = np.flatnonzero(counts[19:255]) + 19
    if bad.size:
        raise ValueError(
            f"{path}: seg: class ids {bad[:10].tolist()} found; "
            "expected Cityscapes trainIds 0..18 or 255 (ignore)"
        )
    return np.ascontiguousarray(ids)


# np.load parses the .npy header with ast.literal_eval, whose AST constructor keeps a recursion counter
# that CPython 3.11 does not guard across threads (cpython gh-106905): under the data check's thread
# pool a healthy file sporadically failed with "AST constructor recursion depth mismatch". With
# mmap_mode np.load reads only the header, so one lock around it costs the threads next to nothing.
_NPY_HEADER_LOCK = threading.Lock()


def open_cloud(path: Path) -> np.ndarray:
    """A stored cloud as a read-only memory map (header read and checked, data not yet read)."""
    _require_file(path, "cloud")
    try:
        with _NPY_HEADER_LOCK:
            return np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:  # what numpy raises for truncated or foreign files
        raise ValueError(
            f"{path}: cloud: cannot read as .npy ({e}); expected an H x W x 3 float array"
        ) from None


def read_cloud(
    path: Path,
    rows: np.ndarray | None = None,
    cols: np.ndarray | None = None,
    expected_hw: tuple[int, int] | None = None,
) -> np.ndarray:
    """The ZED point cloud (x forward, y left, z up; metres) as float32 H x W x 3.

    ``rows``/``cols`` pick pixels (a nearest resize) straight from a memory map, so only the rows
    needed are read from disk. ``expected_hw`` is the frame's image size the cloud must match.
    Non-finite values are returned as stored.
    """
    path = Path(path)
    arr = open_cloud(path)
    check_cloud(arr, path, expected_hw)
    try:
        if rows is not None and cols is not None:
            out = arr[np.asarray(rows)][:, np.asarray(cols), :3]
        else:
            out = arr[:, :, :3]
        return np.array(out, dtype=np.float32)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cloud: cannot read the array data ({e}); file truncated?") from None


def cloud_shape(path: Path) -> tuple[int, ...]:
    """Shape of a stored cloud without reading its data (raises like :func:`read_cloud`)."""
    return tuple(open_cloud(Path(path)).shape)


# ---------------------------------------------------------------------------------------------
# meta validation
# ---------------------------------------------------------------------------------------------


def _numbers(value, n: int) -> list[float] | str:
    """The list of ``n`` finite numbers in ``value``, or a description of what is wrong."""
    if not isinstance(value, list | tuple):
        return f"expected a list of {n} numbers, got {type(value).__name__} {value!r}"
    if len(value) != n:
        return f"expected a list of {n} numbers, got {len(value)}"
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"expected a list of {n} numbers, got non-numeric {v!r}"
        if not math.isfinite(v):
            return f"expected {n} finite numbers, got {v!r}"
        out.append(float(v))
    return out


def check_stems(route_dir: Path, stems: list[str]) -> list[Problem]:
    """Frame names must be numbered alike (same prefix, same digit count) so sorted = time order."""
    meta_dir = route_dir / "meta"
    problems: list[Problem] = []
    parsed = [_STEM_RE.match(s) for s in stems]
    unnumbered = [s for s, m in zip(stems, parsed) if m is None]
    if unnumbered:
        problems.append(
            Problem(meta_dir, "frame names", f"expected numbered names like 00012.yml, got {unnumbered[:5]}")
        )
        return problems
    prefixes = sorted({m.group(1) for m in parsed})
    widths = sorted({len(m.group(2)) for m in parsed})
    if len(prefixes) > 1:
        problems.append(Problem(meta_dir, "frame names", f"expected one name prefix, got {prefixes[:5]}"))
    if len(widths) > 1:
        problems.append(
            Problem(
                meta_dir,
                "frame names",
                f"expected zero-padded numbers of one width (sorted order = time order), got widths {widths}",
            )
        )
    numbers = [int(m.group(2)) for m in parsed]
    seen: dict[int, str] = {}
    duplicates = []
    for number, stem in zip(numbers, stems):
        if number in seen:
            duplicates.append(f"{seen[number]!r} and {stem!r}")
        seen.setdefault(number, stem)
    if duplicates:
        problems.append(
            Problem(
                meta_dir,
                "frame names",
                f"duplicate frame numbers: {', '.join(duplicates[:5])}; expected unique",
            )
        )
    for a, b, sa, sb in zip(numbers, numbers[1:], stems, stems[1:]):
        if b < a:
            problems.append(
                Problem(
                    meta_dir,
                    "frame names",
                    f"non-monotonic frame numbers in sorted order: {sa!r} then {sb!r}; expected increasing",
                )
            )
            break
    return problems


# ---------------------------------------------------------------------------------------------
# the route
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)  # arrays inside: identity, not element-wise equality
class Route:
    """One route folder, validated. Arrays are float64, one row per frame in ``stems`` order."""

    dir: Path
    split: str | None
    stems: tuple[str, ...]
    positions: np.ndarray  # N x 3, odometry (x forward at start, y left, z up), metres
    quaternions: np.ndarray  # N x 4, xyzw
    latlon: np.ndarray  # N x 2, degrees
    ctrl: np.ndarray  # N x 4, joystick [lx, ly, rx, ry]
    rp_lats: np.ndarray  # route points with the goal last
    rp_lons: np.ndarray

    @property
    def name(self) -> str:
        return self.dir.name

    @property
    def n_frames(self) -> int:
        return len(self.stems)

    @property
    def yaw(self) -> np.ndarray:
        """Odometry yaw per frame (radians), from the quaternions."""
        return np.asarray(geo.quaternion_yaw(self.quaternions), dtype=np.float64).reshape(-1)

    def frame_files(self, index: int) -> dict[str, Path]:
        return layout.frame_files(self.dir, self.stems[index])

    @classmethod
    def load(cls, route_dir: str | Path, split: str | None = None, check_files: bool = True) -> Route:
        """Load and validate; raise :class:`DataError` listing every problem of the route."""
        route, problems = inspect_route(route_dir, split, check_files)
        if problems:
            raise DataError(problems, f"route {Path(route_dir)} has problems")
        assert route is not None
        return route

    def bearing(
        self, gap: int = geo.GO2_GAP_BEARING, hold: bool = True, constants: str = "wgs84"
    ) -> np.ndarray:
        """GNSS bearing at each frame from fix i-gap to fix i (rad, clockwise from north).

        ``hold=True`` keeps the last valid bearing where the two fixes coincide (robot standing);
        ``hold=False`` is the authors' loader, which takes the formula's atan2(0, 0) = 0 (north) there.
        """
        lat, lon = self.latlon[:, 0], self.latlon[:, 1]
        if hold:
            return geo.bearing_series(lat, lon, gap, constants=constants)
        out = np.zeros(self.n_frames)
        if self.n_frames > gap:
            out[gap:] = geo.bearing(lat[:-gap], lon[:-gap], lat[gap:], lon[gap:])
            out[:gap] = out[gap]
        return out

    def speed(
        self,
        gap: int = geo.GO2_GAP_BEARING,
        frame_rate_hz: float = geo.GO2_FRAME_RATE_HZ,
        unit: str = "mps",
        constants: str = "wgs84",
    ) -> np.ndarray:
        """GNSS speed at each frame from fix i-gap to fix i.

        ``unit`` "mps" (correct) or "authors_kmh_x25" (the released loader's value,
        docs/authors_code.md#speed).
        """
        if self.n_frames <= gap:
            return np.zeros(self.n_frames)
        return geo.speed_from_fixes(self.latlon[:, 0], self.latlon[:, 1], gap, frame_rate_hz, constants, unit)


def _file_names(d: Path) -> set[str]:
    try:
        return set(os.listdir(d))
    except OSError:
        return set()


def inspect_route(
    route_dir: str | Path, split: str | None = None, check_files: bool = True
) -> tuple[Route | None, list[Problem]]:
    """Read a route folder and list its problems; the Route is None when its meta is unusable.

    Checks: the route-point list (>= 2 points incl. last_point), frame names, every meta file (keys,
    lengths, numbers, finite, ranges) and, with ``check_files``, that every frame has its rgb, cloud
    and seg files. Image contents are not read here (``data.check`` does that).
    """
    route_dir = Path(route_dir)
    problems: list[Problem] = []
    if not route_dir.is_dir():
        return None, [Problem(route_dir, "route", "expected a route folder")]

    rp_lats: list[float] = []
    rp_lons: list[float] = []
    rp_path = layout.routepoint_file(route_dir)
    if not rp_path.is_file():
        problems.append(Problem(rp_path, "route points", "missing; expected the route's routepoint_list.yml"))
    else:
        try:
            rp_lats, rp_lons = layout.read_routepoints(route_dir)
        except Exception as e:  # ValueError from layout, yaml errors for broken YAML
            problems.append(Problem(rp_path, "route points", str(e).removeprefix(f"{rp_path}: ")))
        else:
            if not all(map(math.isfinite, rp_lats + rp_lons)):
                problems.append(Problem(rp_path, "route points", "expected finite latitudes and longitudes"))

    stems = layout.frame_stems(route_dir)
    if not stems:
        problems.append(Problem(route_dir / "meta", "frames", "expected meta/<stem>.yml files, found none"))
        return None, problems
    problems += check_stems(route_dir, stems)

    n = len(stems)
    arrays = {key: np.full((n, length), np.nan) for key, length in layout.META_KEYS.items()}
    for i, stem in enumerate(stems):
        path = layout.meta_file(route_dir, stem)
        try:
            meta = layout.read_yaml(path)
        except Exception as e:
            problems.append(
                Problem(path, "yaml", f"expected a YAML mapping of meta keys ({e.__class__.__name__})")
            )
            continue
        for key, length in layout.META_KEYS.items():
            if key not in meta:
                problems.append(Problem(path, key, f"missing; expected a list of {length} numbers"))
                continue
            values = _numbers(meta[key], length)
            if isinstance(values, str):
                problems.append(Problem(path, key, values))
                continue
            arrays[key][i] = values
        problems += _check_ranges(path, arrays, i)

    if check_files:
        problems += _check_frame_files(route_dir, stems)

    route = Route(
        dir=route_dir,
        split=split,
        stems=tuple(stems),
        positions=arrays["local_position_xyz"],
        quaternions=arrays["local_orientation_xyzw"],
        latlon=arrays["global_position_latlon"],
        ctrl=arrays["ctrl_lxy_rxy"],
        rp_lats=np.asarray(rp_lats, dtype=np.float64),
        rp_lons=np.asarray(rp_lons, dtype=np.float64),
    )
    return route, problems


def _check_ranges(path: Path, arrays: dict[str, np.ndarray], i: int) -> list[Problem]:
    out = []
    q = arrays["local_orientation_xyzw"][i]
    if np.isfinite(q).all() and abs(float(np.linalg.norm(q)) - 1.0) > QUATERNION_NORM_TOL:
        out.append(
            Problem(
                path, "local_orientation_xyzw", f"expected a unit quaternion, norm {np.linalg.norm(q):.4g}"
            )
        )
    lat, lon = arrays["global_position_latlon"][i]
    if np.isfinite(lat) and not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        out.append(
            Problem(path, "global_position_latlon", f"expected [lat, lon] in degrees, got [{lat}, {lon}]")
        )
    c = arrays["ctrl_lxy_rxy"][i]
    if np.isfinite(c).all() and np.abs(c).max() > CTRL_LIMIT:
        out.append(Problem(path, "ctrl_lxy_rxy", f"expected values in [-1, 1], got {c.tolist()}"))
    return out


def _check_frame_files(route_dir: Path, stems: list[str]) -> list[Problem]:
    """Every frame has its three camera files (existence only; one listdir per folder)."""
    problems = []
    for modality, path_of in (
        ("rgb", layout.rgb_file),
        ("cloud", layout.cloud_file),
        ("seg", layout.seg_file),
    ):
        folder = path_of(route_dir, "x").parent
        present = _file_names(folder)
        missing = [s for s in stems if path_of(route_dir, s).name not in present]
        if missing:
            shown = ", ".join(missing[:5]) + (f", ... ({len(missing)} in all)" if len(missing) > 5 else "")
            problems.append(
                Problem(
                    folder,
                    modality,
                    f"missing for frames {shown}; "
                    f"expected one {path_of(route_dir, 'x').suffix} per meta/<stem>.yml",
                )
            )
    return problems

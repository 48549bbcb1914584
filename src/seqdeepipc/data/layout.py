"""The on-disk format of a Seq-DeepIPC dataset root (the authors' Go2 layout).

One place that knows file names, so the synthetic writer, the reader and the checker agree::

    <root>/dataset.yml                                  # optional metadata (format version, generator, camera)
    <root>/{train_routes,val_routes,test_routes}/<route>/
        <route>_routepoint_list.yml                     # route_point: {latitude: [...], longitude: [...]}
                                                        # last_point:  {latitude: .., longitude: ..}
        meta/<stem>.yml                                 # per-frame meta, keys in META_KEYS
        camera/rgb/<stem>.png                           # 8-bit colour image (cv2 reads BGR)
        camera/depth/cld_interp/<stem>.npy              # H x W x 3 float XYZ, x forward, y left, z up (m)
        camera/seg/map/<stem>.png                       # 8-bit Cityscapes trainIds 0..18, 255 = ignore

The frame list of a route is ``sorted(meta/*.yml)`` as in the authors' loader.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from seqdeepipc.errors import InputError
from seqdeepipc.labels import CLASS_NAMES, IGNORE_ID, N_CLASSES, PALETTE, class_index  # noqa: F401

FORMAT_VERSION = 1
METADATA_FILE = "dataset.yml"
SPLITS = ("train", "val", "test")
# The ids a seg map holds (camera/seg/map) are the label vocabulary's (seqdeepipc.labels), imported above:
# N_CLASSES, IGNORE_ID, CLASS_NAMES, PALETTE, class_index are part of the format.

# Per-frame meta keys and their lengths.
META_KEYS = {
    "local_position_xyz": 3,  # VIO odometry position, metres (odometry frame: x forward at start, y left)
    "local_orientation_xyzw": 4,  # VIO orientation quaternion
    "global_position_latlon": 2,  # GNSS fix, degrees
    "ctrl_lxy_rxy": 4,  # joystick [lx, ly, rx, ry] in [-1, 1]; negative lx / rx = left
}


def split_dir(root: str | Path, split: str) -> Path:
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return Path(root) / f"{split}_routes"


def route_names(root: str | Path, split: str) -> list[str]:
    d = split_dir(root, split)
    return sorted(p.name for p in d.iterdir() if p.is_dir()) if d.is_dir() else []


def routepoint_file(route_dir: Path) -> Path:
    return route_dir / f"{route_dir.name}_routepoint_list.yml"


def meta_file(route_dir: Path, stem: str) -> Path:
    return route_dir / "meta" / f"{stem}.yml"


def rgb_file(route_dir: Path, stem: str) -> Path:
    return route_dir / "camera" / "rgb" / f"{stem}.png"


def cloud_file(route_dir: Path, stem: str) -> Path:
    return route_dir / "camera" / "depth" / "cld_interp" / f"{stem}.npy"


def seg_file(route_dir: Path, stem: str) -> Path:
    return route_dir / "camera" / "seg" / "map" / f"{stem}.png"


def frame_stems(route_dir: Path) -> list[str]:
    """Frame stems in the authors' order: sorted names of ``meta/*.yml``."""
    meta = route_dir / "meta"
    return sorted(p.stem for p in meta.glob("*.yml")) if meta.is_dir() else []


def frame_files(route_dir: Path, stem: str) -> dict[str, Path]:
    return {
        "meta": meta_file(route_dir, stem),
        "rgb": rgb_file(route_dir, stem),
        "cloud": cloud_file(route_dir, stem),
        "seg": seg_file(route_dir, stem),
    }


def write_yaml(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None))


def read_yaml(path: Path) -> dict:
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    with open(path) as f:
        data = yaml.load(f, Loader=loader)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a YAML mapping, got {type(data).__name__}")
    return data


def write_routepoints(route_dir: Path, lats: list[float], lons: list[float]) -> None:
    """The authors' route file: intermediate points plus a separate ``last_point`` (the goal)."""
    write_yaml(
        routepoint_file(route_dir),
        {
            "route_point": {
                "latitude": [float(v) for v in lats[:-1]],
                "longitude": [float(v) for v in lons[:-1]],
            },
            "last_point": {"latitude": float(lats[-1]), "longitude": float(lons[-1])},
        },
    )


def read_routepoints(route_dir: Path) -> tuple[list[float], list[float]]:
    """Route points as (lats, lons) with ``last_point`` appended, as the authors' loader does.

    Raises ValueError naming the file and field when the list is malformed or has fewer than two points.
    """
    path = routepoint_file(route_dir)
    data = read_yaml(path)
    try:
        rp = data["route_point"]
        lats = [float(v) for v in (rp.get("latitude") or [])]
        lons = [float(v) for v in (rp.get("longitude") or [])]
        last = data["last_point"]
        lats.append(float(last["latitude"]))
        lons.append(float(last["longitude"]))
    except (KeyError, TypeError, AttributeError) as e:
        raise InputError(
            f"{path}: field {e} missing or malformed; expected route_point: {{latitude: [..], longitude: [..]}} "
            "and last_point: {latitude: .., longitude: ..}"
        ) from None
    if len(lats) != len(lons):
        raise InputError(
            f"{path}: route_point.latitude has {len(lats) - 1} entries, longitude {len(lons) - 1}"
        )
    if len(lats) < 2:
        raise InputError(
            f"{path}: expected at least 2 route points (including last_point), found {len(lats)}"
        )
    return lats, lons


def write_metadata(root: str | Path, **fields) -> None:
    write_yaml(Path(root) / METADATA_FILE, {"format_version": FORMAT_VERSION, **fields})


def read_metadata(root: str | Path) -> dict:
    """The dataset's metadata, or ``{}`` for a root without one (the real recordings have none).

    A root written by a newer format is refused; an older one says which conversion to run.
    """
    path = Path(root) / METADATA_FILE
    if not path.exists():
        return {}
    meta = read_yaml(path)
    version = meta.get("format_version")
    if not isinstance(version, int):
        raise InputError(f"{path}: field format_version missing or not an integer")
    if version > FORMAT_VERSION:
        raise InputError(
            f"{path}: format_version {version} is newer than this seqdeepipc reads ({FORMAT_VERSION}); upgrade seqdeepipc"
        )
    if version < FORMAT_VERSION:
        raise InputError(
            f"{path}: format_version {version} is older than {FORMAT_VERSION}; "
            "regenerate it with `python -m seqdeepipc.synthetic`"
        )
    return meta

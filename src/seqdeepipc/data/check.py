"""Validate a dataset root and report every problem at once.

    python -m seqdeepipc.data.check root=ROOT [stats=true] [quick=true | full=true] [workers=N]

Default: the metadata file, every route-point list and meta file, and every rgb / cloud / seg file is
decoded (shape, dtype, class ids). ``quick=true`` checks meta and file presence only; ``full=true`` also
loads every window (K = 3) through the Dataset exactly as training does. ``stats=true`` prints routes,
frames and windows per split for K = 1, 2, 3, class frequencies, control and speed ranges and the
command distribution. Exit status 0 when the root is usable for training, 1 with the report otherwise.
"""

from __future__ import annotations

import os
import sys
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import MISSING

from seqdeepipc.config import hydra_main
from seqdeepipc.data import layout
from seqdeepipc.data.route import Problem, Route, inspect_route, read_cloud, read_rgb, read_seg
from seqdeepipc.data.windows import (
    SEG_LUT,
    WindowDataset,
    WindowParams,
    build_index,
    resolve_frame_rate,
)
from seqdeepipc.errors import InputError
from seqdeepipc.navigation import geo
from seqdeepipc.navigation.geo import COMMAND_NAMES

SEQ_LENS = (1, 2, 3)
DEFAULT_SEQ_LEN = 3


@dataclass
class FrameStats:
    """Sums over the decoded frames of a split."""

    frames: int = 0
    class_pixels: np.ndarray = field(default_factory=lambda: np.zeros(layout.N_CLASSES, np.int64))
    cloud_pixels: int = 0
    invalid_cloud_pixels: int = 0
    sizes: set[tuple[int, int]] = field(default_factory=set)


@dataclass
class Report:
    root: Path
    problems: list[Problem] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def usable(self) -> bool:
        return not self.problems


def _problem_from_error(e: Exception, path: Path, field_name: str) -> Problem:
    """Turn a reader's "path: field: expected ..." message into a Problem."""
    msg = str(e)
    prefix = f"{path}: "
    msg = msg.removeprefix(prefix)
    msg = msg.removeprefix(f"{field_name}: ")
    return Problem(path, field_name, msg)


def check_frame(route: Route, i: int) -> tuple[list[Problem], dict[str, Any]]:
    """Decode one frame's three files; problems and per-frame counts."""
    files = route.frame_files(i)
    problems: list[Problem] = []
    out: dict[str, Any] = {}
    rgb = seg = cloud = None
    for name, reader in (("rgb", read_rgb), ("seg", read_seg), ("cloud", read_cloud)):
        try:
            value = reader(files[name])
        except FileNotFoundError:
            continue  # inspect_route already listed the missing files of the route
        except (ValueError, OSError) as e:
            problems.append(_problem_from_error(e, files[name], name))
            continue
        if name == "rgb":
            rgb = value
        elif name == "seg":
            seg = value
        else:
            cloud = value
    if rgb is not None:
        hw = rgb.shape[:2]
        out["size"] = hw
        if seg is not None and seg.shape != hw:
            problems.append(
                Problem(files["seg"], "seg", f"shape {seg.shape}; expected {hw} like the frame's rgb")
            )
        if cloud is not None and cloud.shape[:2] != hw:
            problems.append(
                Problem(
                    files["cloud"], "cloud", f"shape {cloud.shape}; expected {hw} x 3 like the frame's rgb"
                )
            )
    if seg is not None:
        out["classes"] = np.bincount(SEG_LUT[seg].ravel(), minlength=layout.N_CLASSES)
    if cloud is not None:
        out["cloud_pixels"] = int(cloud.shape[0] * cloud.shape[1])
        out["invalid"] = int((~np.isfinite(cloud).all(axis=2)).sum())
    return problems, out


def _decode_routes(routes: list[Route], workers: int, progress: bool) -> tuple[list[Problem], FrameStats]:
    jobs = [(r, i) for r in routes for i in range(r.n_frames)]
    stats = FrameStats()
    problems: list[Problem] = []
    if not jobs:
        return problems, stats
    from tqdm import tqdm

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        results = pool.map(lambda job: check_frame(*job), jobs)
        for found, counts in tqdm(results, total=len(jobs), desc="frames", disable=not progress, leave=False):
            problems += found
            stats.frames += 1
            if "classes" in counts:
                stats.class_pixels += counts["classes"]
            if "cloud_pixels" in counts:
                stats.cloud_pixels += counts["cloud_pixels"]
                stats.invalid_cloud_pixels += counts["invalid"]
            if "size" in counts:
                stats.sizes.add(tuple(counts["size"]))
    return problems, stats


def route_geometry(route: Route) -> tuple[np.ndarray, np.ndarray]:
    """(route point spacings, GNSS fix distances to the polyline first fix -> route points -> last point), m.

    How sparse the route points are and how far the walk strays from their polyline: on the real rig tens
    of metres and metres (map points at the junctions), in a world whose route points trace the walk ~0.
    """
    fix = route.latlon[np.isfinite(route.latlon).all(1)]
    if len(fix) == 0 or route.rp_lats.size == 0:
        return np.zeros(0), np.zeros(0)
    lat0, lon0 = fix[0]
    x, y = geo.to_local(np.r_[lat0, route.rp_lats], np.r_[lon0, route.rp_lons], lat0, lon0, 0.0)
    poly = np.stack([np.atleast_1d(x), np.atleast_1d(y)], -1)
    step = np.hypot(*np.diff(poly, axis=0).T)
    poly = poly[np.r_[True, step > 1e-3]]  # a route file may start with the start itself
    gx, gy = geo.to_local(fix[:, 0], fix[:, 1], lat0, lon0, 0.0)
    track = np.stack([np.atleast_1d(gx), np.atleast_1d(gy)], -1)
    dist = geo.distance_to_polyline(track, poly) if len(poly) >= 2 else np.hypot(*(track - poly[0]).T)
    return step[step > 1e-3], dist


def _range(a: np.ndarray) -> list[float] | None:
    a = np.asarray(a, dtype=np.float64)
    return [float(a.min()), float(a.max())] if a.size else None


def check_root(
    root: str | Path,
    quick: bool = False,
    full: bool = False,
    workers: int | None = None,
    progress: bool = False,
    frame_rate_hz: float | None = None,
) -> Report:
    """Validate ``root``; every problem is collected into the returned :class:`Report`."""
    root = Path(root)
    report = Report(root)
    if not root.is_dir():
        report.problems.append(
            Problem(root, "root", "expected a dataset folder with {train,val,test}_routes/")
        )
        return report
    try:
        metadata = layout.read_metadata(root)
        rate = resolve_frame_rate(root, frame_rate_hz)
    except Exception as e:
        report.problems.append(_problem_from_error(e, root / layout.METADATA_FILE, "dataset.yml"))
        metadata, rate = {}, float(frame_rate_hz or 1.0)
    if not metadata:
        report.notes.append(f"{root / layout.METADATA_FILE}: absent (a real recording); frame rate {rate} Hz")
    workers = workers if workers is not None else min(4, os.cpu_count() or 1)

    routes_by_split: dict[str, list[Route]] = {}
    for split in layout.SPLITS:
        names = layout.route_names(root, split)
        if not names:
            report.notes.append(f"{layout.split_dir(root, split)}: no routes")
        routes = []
        for name in names:
            route, found = inspect_route(layout.split_dir(root, split) / name, split, check_files=True)
            report.problems += found
            if route is not None:
                routes.append(route)
        routes_by_split[split] = routes
    if not any(layout.route_names(root, s) for s in layout.SPLITS):
        report.problems.append(
            Problem(root, "splits", "expected route folders under train_routes/, val_routes/, test_routes/")
        )

    frame_stats: dict[str, FrameStats] = {}
    if not quick:
        for split, routes in routes_by_split.items():
            found, frame_stats[split] = _decode_routes(routes, workers, progress)
            report.problems += found

    stats: dict[str, Any] = {"frame_rate_hz": rate, "metadata": metadata, "splits": {}}
    for split, routes in routes_by_split.items():
        split_stats: dict[str, Any] = {"routes": len(routes), "frames": int(sum(r.n_frames for r in routes))}
        # windows only of routes whose meta is complete (the others are already reported)
        usable = [
            r
            for r in routes
            if r.rp_lats.size >= 2
            and all(np.isfinite(a).all() for a in (r.positions, r.quaternions, r.latlon, r.ctrl))
        ]
        for k in SEQ_LENS:
            params = WindowParams(seq_len=k, frame_rate_hz=rate)
            index = build_index(usable, params) if usable else None
            split_stats[f"windows_k{k}"] = len(index) if index is not None else 0
            if index is not None and k == DEFAULT_SEQ_LEN:
                split_stats["skipped_routes_k3"] = [f"{n} ({f} frames)" for n, f in index.skipped]
                split_stats["commands_k3"] = {
                    name: int((index.command == v).sum()) for v, name in enumerate(COMMAND_NAMES)
                }
                split_stats["speed_mps_k3"] = _range(index.speed)
                for n, f in index.skipped:
                    report.notes.append(
                        f"{split}/{n}: {f} frames, fewer than the {params.min_frames} a K=3 window needs; "
                        "skipped"
                    )
        if usable:
            geometry = [route_geometry(r) for r in usable]
            spacing = np.concatenate([g[0] for g in geometry])
            off = np.concatenate([g[1] for g in geometry])
            if spacing.size and off.size:
                split_stats["route_point_spacing_m"] = [
                    round(float(np.median(spacing)), 2),
                    int(spacing.size),
                ]
                split_stats["gnss_off_route_points_m"] = [
                    round(float(np.median(off)), 3),
                    round(float(np.percentile(off, 90)), 3),
                ]
        if routes:
            ctrl = np.concatenate([r.ctrl for r in routes])
            split_stats["control_ranges"] = {
                name: _range(ctrl[:, j]) for j, name in enumerate(("lx", "ly", "rx", "ry"))
            }
        fs = frame_stats.get(split)
        if fs is not None and fs.frames:
            total = max(1, int(fs.class_pixels.sum()))
            split_stats["class_frequency"] = {
                layout.CLASS_NAMES[c]: round(float(fs.class_pixels[c]) / total, 6)
                for c in range(layout.N_CLASSES)
            }
            split_stats["invalid_cloud_fraction"] = round(
                fs.invalid_cloud_pixels / max(1, fs.cloud_pixels), 6
            )
            split_stats["image_sizes"] = sorted(list(s) for s in fs.sizes)
        stats["splits"][split] = split_stats
    report.stats = stats
    if not report.problems and stats["splits"]["train"].get(f"windows_k{DEFAULT_SEQ_LEN}", 0) == 0:
        report.problems.append(
            Problem(
                layout.split_dir(root, "train"),
                "windows",
                f"expected at least one K={DEFAULT_SEQ_LEN} training window",
            )
        )

    if full and not report.problems:
        report.problems += _load_every_window(root, rate, progress)
    return report


def _load_every_window(root: Path, rate: float, progress: bool) -> list[Problem]:
    """Run every K=3 window of every split through the Dataset (the training path)."""
    from tqdm import tqdm

    problems = []
    for split in layout.SPLITS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = WindowDataset(
                root, split, WindowParams(seq_len=DEFAULT_SEQ_LEN, frame_rate_hz=rate), cache=False
            )
        for i in tqdm(range(len(ds)), desc=f"{split} windows", disable=not progress, leave=False):
            try:
                ds[i]
            except (ValueError, OSError) as e:
                problems.append(Problem(layout.split_dir(root, split), f"window {i}", str(e)))
    return problems


def format_report(report: Report, show_stats: bool) -> str:
    lines = []
    if report.problems:
        lines.append(f"{report.root}: {len(report.problems)} problem(s):")
        lines += [f"  - {p}" for p in report.problems]
    for note in report.notes:
        lines.append(f"note: {note}")
    s = report.stats.get("splits", {})
    if s:
        counts = ", ".join(
            f"{split} {v['routes']} routes / {v['frames']} frames / {v.get('windows_k3', 0)} windows"
            for split, v in s.items()
        )
        lines.append(f"K=3: {counts}")
    if show_stats and report.stats:
        lines.append(_format_stats(report.stats))
    lines.append(f"{report.root}: " + ("OK, usable" if report.usable else "NOT usable"))
    return "\n".join(lines)


def _format_stats(stats: dict[str, Any]) -> str:
    out = [f"frame rate: {stats['frame_rate_hz']} Hz"]
    for split, v in stats["splits"].items():
        out.append(f"[{split}] routes {v['routes']}, frames {v['frames']}")
        out.append("  windows: " + ", ".join(f"K={k} {v.get(f'windows_k{k}', 0)}" for k in SEQ_LENS))
        if "commands_k3" in v:
            out.append("  commands (K=3): " + ", ".join(f"{n} {c}" for n, c in v["commands_k3"].items()))
        if v.get("speed_mps_k3"):
            lo, hi = v["speed_mps_k3"]
            out.append(f"  speed (K=3 windows): {lo:.3f} .. {hi:.3f} m/s")
        if "route_point_spacing_m" in v:
            (sp, n), (med, p90) = v["route_point_spacing_m"], v["gnss_off_route_points_m"]
            out.append(
                f"  route points: median spacing {sp:.1f} m ({n} gaps, first fix -> route points -> last point); "
                f"GNSS track from that polyline: median {med:.2f} m, p90 {p90:.2f} m"
            )
        for name, r in (v.get("control_ranges") or {}).items():
            out.append(f"  control {name}: {r[0]:+.3f} .. {r[1]:+.3f}")
        if "class_frequency" in v:
            freq = sorted(v["class_frequency"].items(), key=lambda kv: -kv[1])
            out.append("  classes: " + ", ".join(f"{n} {f:.3f}" for n, f in freq if f > 0))
            out.append(
                f"  invalid cloud pixels: {v['invalid_cloud_fraction']:.4f}; image sizes {v['image_sizes']}"
            )
    return "\n".join(out)


@dataclass
class CheckConfig:
    root: str = MISSING  # the dataset root: the folder holding train_routes/, val_routes/, test_routes/
    stats: bool = False  # also print the dataset's statistics
    quick: bool = False  # meta and file presence only; decode no image
    full: bool = False  # also load every K=3 window through the Dataset
    workers: int | None = None  # decoding threads; null = min(4, cores)
    frame_rate_hz: float | None = None  # the recordings' frame rate, when the root has no dataset.yml


@hydra_main("data.check", schema=CheckConfig)
def main(cfg: CheckConfig) -> int:
    """The report on stdout; the exit status 0 when the root is usable for training, else 1."""
    if cfg.quick and cfg.full:
        raise InputError(
            "quick=true and full=true: choose one (quick checks less than the default, full more)"
        )
    if cfg.workers is not None and cfg.workers < 1:
        raise InputError(f"workers={cfg.workers}: expected at least 1 decoding thread")
    report = check_root(
        cfg.root, quick=cfg.quick, full=cfg.full, workers=cfg.workers, progress=sys.stderr.isatty(),
        frame_rate_hz=cfg.frame_rate_hz,
    )  # fmt: skip
    print(format_report(report, cfg.stats))
    return 0 if report.usable else 1


if __name__ == "__main__":
    main()

"""Drive the runtime over a recorded route.

``python -m seqdeepipc.runtime.replay ARTIFACT ROUTE_DIR [out=DIR]``

Every frame of the route (dataset layout) goes through :meth:`Navigator.step` as the robot would see
it: the RGB image, the ZED cloud, the GNSS fix and the frame's stamp (index / frame rate); the speed
is left to the runtime's GNSS estimate, as in training. Writes ``trace.csv`` (stamp, predicted and
recorded control, command, route points, fallback reason per frame), ``trace.png`` (predicted vs
recorded controls over time and the path on a local map) and ``summary.json`` (control MAE over the
frames the runtime controlled, fallbacks by reason) to ``out`` (default ``<artifact dir>/replay/<route>``).

The route is read by :mod:`.recording` (PNG frames by OpenCV, YAML by PyYAML), so a replay runs on the
robot's install (torch, numpy, PyYAML, OpenCV); the plot needs matplotlib and is skipped with a message
without it.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from seqdeepipc.navigation import geo
from seqdeepipc.runtime.artifact import Artifact, load_artifact
from seqdeepipc.runtime.gnss import MIN_BASELINE_M
from seqdeepipc.runtime.navigator import Navigator
from seqdeepipc.runtime.recording import METADATA_FILE, RecordedRoute, recorded_frame_rate

USAGE = (
    "usage: python -m seqdeepipc.runtime.replay ARTIFACT ROUTE_DIR "
    "[out=DIR] [max_frames=N] [min_baseline_m=M] [plot=false]"
)


@dataclass
class ReplayResult:
    """Per-frame rows, the files written and the summary numbers."""

    rows: list[dict[str, Any]]
    control_channels: list[str]
    ctrl_mae: float
    controlled: int
    fallbacks: dict[str, int]
    files: dict[str, Path] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "frames": len(self.rows),
            "controlled": self.controlled,
            "ctrl_mae": self.ctrl_mae,
            "fallbacks": self.fallbacks,
            "control_channels": self.control_channels,
        }


def _route_frame_rate(route_dir: Path, manifest_rate: float) -> float:
    """The recording's frame rate (its dataset.yml), else the trained one from the manifest."""
    stored = recorded_frame_rate(route_dir)
    if stored is None:
        return manifest_rate
    if float(stored) != manifest_rate:
        warnings.warn(
            f"{route_dir.parent.parent / METADATA_FILE}: recorded at {stored} Hz, "
            f"the network was trained at {manifest_rate} Hz; "
            "the runtime still spaces frames by the trained seconds",
            stacklevel=3,
        )
    return float(stored)


def replay(
    artifact: Artifact | str | Path,
    route_dir: str | Path,
    out: str | Path | None = None,
    max_frames: int | None = None,
    min_baseline_m: float = MIN_BASELINE_M,
    plot: bool = True,
) -> ReplayResult:
    """Replay ``route_dir`` through a fresh :class:`Navigator`; write the trace (see the module docstring)."""
    art = artifact if isinstance(artifact, Artifact) else load_artifact(artifact)
    route_dir = Path(route_dir)
    route = RecordedRoute.load(route_dir)
    rate = _route_frame_rate(route_dir, float(art.manifest["timing"]["frame_rate_hz"]))
    nav = Navigator(art, (route.rp_lats, route.rp_lons), min_baseline_m=min_baseline_m)
    channels = list(art.manifest["control"]["channels"])
    c = len(channels)
    n = route.n_frames if max_frames is None else min(route.n_frames, int(max_frames))
    rows: list[dict[str, Any]] = []
    for i in range(n):
        rgb = route.rgb(i)
        cloud = route.cloud(i, expected_hw=rgb.shape[:2]) if nav.reads_cloud else None
        lat, lon = route.latlon[i]
        u, diag = nav.step(rgb, cloud, (float(lat), float(lon)), None, i / rate)
        recorded = route.ctrl[i, :c]
        row: dict[str, Any] = {"frame": i, "stem": route.stems[i], "stamp": i / rate, "lat": lat, "lon": lon}
        for name, v in zip(channels, u):
            row[f"pred_{name}"] = float(v) if diag["fallback"] is None else math.nan
        for name, v in zip(channels, recorded):
            row[f"rec_{name}"] = float(v)
        rp = diag.get("route_points")
        row.update(
            command=diag.get("command", ""),
            rp1_x=rp[0][0] if rp else math.nan,
            rp1_y=rp[0][1] if rp else math.nan,
            rp2_x=rp[1][0] if rp else math.nan,
            rp2_y=rp[1][1] if rp else math.nan,
            bearing_deg=diag.get("bearing_deg") if diag.get("bearing_deg") is not None else math.nan,
            speed=diag.get("speed", math.nan),
            branch=diag.get("branch", ""),
            fallback=diag["fallback"] or "",
        )
        rows.append(row)
    controlled = [r for r in rows if not r["fallback"]]
    errors = [np.mean([abs(r[f"pred_{k}"] - r[f"rec_{k}"]) for k in channels]) for r in controlled]
    result = ReplayResult(
        rows=rows,
        control_channels=channels,
        ctrl_mae=float(np.mean(errors)) if errors else math.nan,
        controlled=len(controlled),
        fallbacks=dict(Counter(r["fallback"] for r in rows if r["fallback"])),
    )
    out_dir = Path(out) if out is not None else art.path.parent / "replay" / route_dir.name
    out_dir.mkdir(parents=True, exist_ok=True)
    result.files["csv"] = write_trace(rows, out_dir / "trace.csv")
    summary = {**result.summary(), "route": str(route_dir), "artifact": str(art.path), "frame_rate_hz": rate}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    result.files["summary"] = out_dir / "summary.json"
    if plot:
        path = plot_trace(
            rows, channels, route.rp_lats, route.rp_lons, out_dir / "trace.png", art.manifest["name"]
        )
        if path is not None:
            result.files["plot"] = path
    return result


def write_trace(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["frame"])
        writer.writeheader()
        writer.writerows(rows)
    return path


def plot_trace(rows, channels, rp_lats, rp_lons, path: Path, title: str) -> Path | None:
    """Predicted vs recorded controls over time (fallback frames shaded) and the path on a local map."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("replay: matplotlib not installed; no plot written", file=sys.stderr)
        return None
    t = np.array([r["stamp"] for r in rows])
    fallback = np.array([bool(r["fallback"]) for r in rows])
    fig = plt.figure(figsize=(12, 2.2 * len(channels) + 1))
    grid = fig.add_gridspec(len(channels), 2, width_ratios=[2.2, 1])
    for k, name in enumerate(channels):
        ax = fig.add_subplot(grid[k, 0])
        ax.plot(t, [r[f"rec_{name}"] for r in rows], color="0.3", label="recorded")
        ax.plot(t, [r[f"pred_{name}"] for r in rows], color="tab:red", label="runtime")
        for i in np.flatnonzero(fallback):
            ax.axvspan(
                t[i] - 0.5 * (t[1] - t[0] if len(t) > 1 else 1),
                t[i] + 0.5 * (t[1] - t[0] if len(t) > 1 else 1),
                color="0.9",
                lw=0,
            )
        ax.set_ylabel(name)
        if k == 0:
            ax.legend(loc="upper right", fontsize=8)
            ax.set_title(f"{title}: control (grey band = fallback, zero command)")
    ax.set_xlabel("time (s)")
    lat0, lon0 = rows[0]["lat"], rows[0]["lon"]
    east, north = geo.enu_offset([r["lat"] for r in rows], [r["lon"] for r in rows], lat0, lon0)
    rp_e, rp_n = geo.enu_offset(rp_lats, rp_lons, lat0, lon0)
    ax = fig.add_subplot(grid[:, 1])
    ax.plot(east, north, color="tab:blue", label="path")
    ax.scatter(np.asarray(east)[fallback], np.asarray(north)[fallback], s=8, color="0.6", label="fallback")
    ax.scatter(rp_e, rp_n, marker="x", color="tab:orange", label="route points")
    ax.scatter(
        [np.asarray(rp_e).reshape(-1)[-1]],
        [np.asarray(rp_n).reshape(-1)[-1]],
        marker="*",
        s=120,
        color="tab:green",
        label="goal",
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=8)
    ax.set_title("path (local map)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def parse_args(argv: Sequence[str]) -> dict[str, Any]:
    """``ARTIFACT ROUTE_DIR`` and ``key=value`` options (out, max_frames, min_baseline_m, plot)."""
    positional = [a for a in argv if "=" not in a]
    options = dict(a.split("=", 1) for a in argv if "=" in a)
    unknown = sorted(set(options) - {"out", "max_frames", "min_baseline_m", "plot"})
    if len(positional) != 2 or unknown:
        raise SystemExit(USAGE + (f"\nunknown options: {unknown}" if unknown else ""))
    return {
        "artifact": positional[0],
        "route_dir": positional[1],
        "out": options.get("out"),
        "max_frames": int(options["max_frames"]) if "max_frames" in options else None,
        "min_baseline_m": float(options.get("min_baseline_m", MIN_BASELINE_M)),
        "plot": options.get("plot", "true").lower() not in ("0", "false", "no"),
    }


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(f"{__doc__.strip()}\n\n{USAGE}")
        return 0
    args = parse_args(argv)
    result = replay(**args)
    s = result.summary()
    print(f"{s['frames']} frames, {s['controlled']} controlled, control MAE {s['ctrl_mae']:.4f}")
    for reason, count in sorted(s["fallbacks"].items()):
        print(f"  fallback {reason}: {count}")
    for kind, path in result.files.items():
        print(f"{kind:8s} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

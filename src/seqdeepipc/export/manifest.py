"""The artifact's ``manifest.json``: everything the runtime (or a C++ user) needs besides the graph. Its
format, version and file name are the reader's (:mod:`seqdeepipc.runtime.artifact`)."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch
from torch import nn

from seqdeepipc.export.source import Source
from seqdeepipc.navigation import control
from seqdeepipc.nets import count_parameters
from seqdeepipc.nets.blocks import IMAGENET_MEAN, IMAGENET_STD
from seqdeepipc.runtime.artifact import MANIFEST_FORMAT, MANIFEST_VERSION, sha256_file

CONTROL_CHANNELS = {3: ["x", "y", "theta"], 4: ["lx", "ly", "rx", "ry"]}
# The recorded joystick (meta ctrl_lxy_rxy) channel each control channel is trained on.
RECORDED_CHANNELS = {3: ["lx", "ly", "rx"], 4: ["lx", "ly", "rx", "ry"]}


def controller_of(tasks: Sequence[str], control_dim: int) -> str | None:
    """``"blend"`` (waypoints + control head), ``"pid_only"`` (waypoints), ``"mlp_only"`` (control head)."""
    if control_dim not in CONTROL_CHANNELS:
        return None  # DeepIPC's wheelchair preset (steering, throttle): no legged control mapping
    if "waypoints" in tasks:
        return "blend" if "control" in tasks else "pid_only"
    return "mlp_only" if "control" in tasks else None


def control_policy(source: Source) -> control.ControlPolicy | None:
    """The runtime's controller for this network, built as the offline evaluation builds it."""
    c = int(source.input_spec["control_dim"])
    controller = controller_of(source.net.tasks, c)
    if controller is None:
        return None
    return control.ControlPolicy(
        variant=str(source.protocol["blend_policy"]),
        control_dim=c,
        controller=controller,
        turn_sign=float(source.protocol["turn_sign"]),
    )


def control_section(source: Source) -> dict[str, Any]:
    c = int(source.input_spec["control_dim"])
    policy = control_policy(source)
    section: dict[str, Any] = {
        "dim": c,
        "channels": CONTROL_CHANNELS.get(c, [f"u{i}" for i in range(c)]),
        "recorded_channels": RECORDED_CHANNELS.get(c),
        "controller": None if policy is None else controller_of(source.net.tasks, c),
        "blend_policy": str(source.protocol["blend_policy"]),
        "turn_sign": float(source.protocol["turn_sign"]),
        "pid_reset_per_route": bool(source.protocol["pid_reset_per_route"]),
    }
    if policy is not None:
        pid, blender = policy.pid, policy.blender
        section["policy"] = blender.policy
        section["pid"] = control.pid_constants(pid)
        section["blend"] = {
            "eps": blender.eps,
            "w_pid_lat": blender.w_pid_lat,
            "w_pid_lon": blender.w_pid_lon,
        }
    return section


def git_commit() -> dict[str, Any]:
    """The commit of the source tree the exporter runs from (read-only git calls), or nulls."""
    repo = Path(__file__).resolve().parents[3]  # src/seqdeepipc/export/manifest.py -> the tree
    try:
        sha = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": sha or None, "git_dirty": bool(dirty)}


def output_shapes(net: nn.Module, spec: Mapping[str, Any]) -> dict[str, list[Any]]:
    h, w = spec["input_size"]
    c = int(spec["control_dim"])
    shapes = {
        "seg": ["B", "K", 20, h, w],
        "depth": ["B", "K", 1, h, w],
        "waypoints": ["B", int(net.config.get("n_waypoints", spec["n_waypoints"])), 2],
        "control": ["B", c],
    }
    projector = getattr(net, "bev_projector", None)
    if projector is not None:
        shapes["bev"] = ["B", "K", projector.n_classes, projector.rows, projector.cols]
    return {t: shapes[t] for t in net.tasks if t in shapes}


def build_manifest(source: Source, name: str) -> dict[str, Any]:
    """Everything the runtime (or a C++ user) needs besides the graph. ``files``/``parity`` come later."""
    from seqdeepipc.labels import CLASS_NAMES, PALETTE

    net, spec = source.net, source.input_spec
    k = int(spec["seq_len"])
    rate = float(source.frame_rate_hz)
    h, w = (int(v) for v in spec["input_size"])
    preprocess = getattr(net, "preprocess", None)
    speed_dim = int(getattr(net, "speed_dim", 0) or 1)
    warmup_frames = int(spec["bearing_gap"]) + (k - 1) * int(spec["seq_gap"])
    projector = getattr(net, "bev_projector", None)
    return {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "name": name,
        "model": net.name,
        "variant": source.variant,
        "net_config": dict(net.config),
        "tasks": list(net.tasks),
        "input_keys": list(net.input_keys),
        "seq_len": k,
        "timing": {
            "frame_rate_hz": rate,
            "frame_period_s": 1.0 / rate,
            "seq_gap": int(spec["seq_gap"]),
            "seq_gap_s": int(spec["seq_gap"]) / rate,
            "bearing_gap": int(spec["bearing_gap"]),
            "bearing_gap_s": int(spec["bearing_gap"]) / rate,
            # the first window of a route in training: bearing_gap + (K-1) * seq_gap
            "warmup_frames": warmup_frames,
            "warmup_s": warmup_frames / rate,
        },
        "input": {
            "size": [h, w],
            "batch": {
                "rgb": {"shape": ["B", k, 3, h, w], "dtype": "uint8"},
                "points": {"shape": ["B", k, 2, h, w], "dtype": "float32"},
                "depth": {"shape": ["B", k, 1, h, w], "dtype": "float32"},
                "route_points": {"shape": ["B", 2, 2], "dtype": "float32"},
                "speed": {"shape": ["B", speed_dim], "dtype": "float32"},
                "command": {"shape": ["B"], "dtype": "int64"},
            },
            "rgb": {"channel_order": "RGB", "dtype": "uint8", "range": [0, 255], "resize": "nearest"},
            "normalisation": {
                "inside_network": True,
                "rgb_order": None if preprocess is None else preprocess.order,
                "rgb_scale": None if preprocess is None else preprocess.scale,
                "flip_to_bgr": None if preprocess is None else bool(preprocess.flip_to_bgr),
                "divide_255": None if preprocess is None else bool(preprocess.divide_255),
                "mean": list(IMAGENET_MEAN) if preprocess is not None and preprocess.normalise else None,
                "std": list(IMAGENET_STD) if preprocess is not None and preprocess.normalise else None,
            },
            "points": {
                "channels": ["x_lateral_right_m", "z_forward_m"],
                "from_zed_cloud": "x_lateral = -y_zed, z_forward = x_zed (ZED x forward, y left, z up)",
                "invalid_points": source.data["invalid_points"],
            },
            "depth": {
                "formula": "clip(||xyz|| / depth_range_m, 0, 1)",
                "depth_range_m": source.data["depth_range_m"],
            },
            "speed": {"dim": speed_dim, "unit": source.data["speed_unit"]},
            "command": {"0": "straight", "1": "left", "2": "right"},
        },
        "outputs": output_shapes(net, spec),
        "classes": {"names": list(CLASS_NAMES), "palette": [list(c) for c in PALETTE]},
        "bev": None
        if projector is None
        else {
            "grid": projector.grid,
            "rows": projector.rows,
            "cols": projector.cols,
            "forward_m": projector.forward_m,
            "lateral_m": projector.lateral_m,
            "indexing": "round" if projector.round_to_nearest else "floor",
            "row_0": "farthest",
        },
        "control": control_section(source),
        "navigation": {
            "geo_constants": source.data["geo_constants"],
            "bearing_convention": "clockwise from north (forward azimuth)",
            "bearing_hold": bool(source.data["bearing_hold"]),
            "rp_close": float(source.data["rp_close"]),
            "tau1": float(source.data["tau1"]),
            "tau2": float(source.data["tau2"]),
            "command_priority": source.data["command_priority"],
            "rp_track_from": source.data["rp_track_from"],
            "wp_gap": int(spec["wp_gap"]),
            "n_waypoints": int(spec["n_waypoints"]),
        },
        "source": {
            "path": str(source.path.resolve()),
            "kind": source.kind,
            "sha256": sha256_file(source.path),
            "mlflow_run_id": source.mlflow_run_id,
            "dataset_fingerprint": source.dataset_fingerprint,
            **git_commit(),
        },
        "torch_version": torch.__version__,
        "parameters": {
            "trainable": count_parameters(net),
            "total": count_parameters(net, trainable_only=False),
        },
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """``manifest.json`` as written beside the graph (indented, keys in order)."""
    path.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")

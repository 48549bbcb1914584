"""Export a trained network for the robot.

``python -m seqdeepipc.export ckpt_path=... [format=[torchscript,onnx]] [out_dir=...]``

Writes ``<name>.ts`` (``torch.jit.script`` of the eval-mode float32 network: ``forward(batch)``, the
per-frame ``encode_frame`` and the decision step ``decide``), ``manifest.json`` beside it (also embedded
in the ``.ts``) and, where the network allows and ``onnx`` + ``onnxruntime`` are installed, ``<name>.onnx``
of the full K-frame forward. Every file is checked against the eager network on a realistic non-zero
batch (max abs diff <= ``tolerance``, 1e-5) before it is written: a file that fails is refused.
The PID and blend are not in the graph (their state lives in the onboard runtime); their constants
are in the manifest. The files are logged to the training run in MLflow when the checkpoint names one.

Sources: a training checkpoint (``.ckpt`` with the ``seqdeepipc`` section, see :mod:`seqdeepipc.bundle`)
or a net file (``nets.checkpoints.save_net`` format, e.g. an authors' checkpoint converted with
``python -m seqdeepipc.nets.convert``), whose K, gaps and frame rate come from the ``net_file`` section
of ``conf/export.yaml`` and whose variant is inferred from its switches.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import warnings
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence

import torch
from torch import Tensor, nn

from seqdeepipc import control
from seqdeepipc.bundle import BUNDLE_KEY, read_checkpoint
from seqdeepipc.checkpoint_io import load_checkpoint
from seqdeepipc.nets import count_parameters, load_net, variant_options
from seqdeepipc.nets.blocks import IMAGENET_MEAN, IMAGENET_STD
from seqdeepipc.runtime.artifact import MANIFEST_FILE, MANIFEST_FORMAT, MANIFEST_VERSION, sha256_file

FORMATS = ("torchscript", "onnx")
TOLERANCE = 1e-5
ONNX_OPSET = 18
CONTROL_CHANNELS = {3: ["x", "y", "theta"], 4: ["lx", "ly", "rx", "ry"]}
# The recorded joystick (meta ctrl_lxy_rxy) channel each control channel is trained on.
RECORDED_CHANNELS = {3: ["lx", "ly", "rx"], 4: ["lx", "ly", "rx", "ry"]}
# Data settings the runtime needs, with the data module's defaults (Go2DataModule).
DATA_DEFAULTS: Dict[str, Any] = {
    "invalid_points": "nan",
    "depth_range_m": 40.0,
    "speed_unit": "mps",
    "geo_constants": "wgs84",
    "command_priority": "left_first",
    "rp_close": 1.0,
    "tau1": 1.0,
    "tau2": 2.0,
    "bearing_hold": True,
    "rp_track_from": "route_start",
}
SPEC_KEYS = ("seq_len", "seq_gap", "wp_gap", "n_waypoints", "bearing_gap", "input_size", "control_dim")
PROTOCOL_KEYS = ("blend_policy", "turn_sign", "pid_reset_per_route")


class ParityError(RuntimeError):
    """An exported graph does not reproduce the eager network: nothing was written."""


@dataclass
class Source:
    """What an export starts from: the eval-mode float32 network and everything needed to feed it."""

    net: nn.Module
    path: Path
    kind: str  # "training_checkpoint" or "net_file"
    variant: str
    input_spec: Dict[str, Any]
    frame_rate_hz: float
    data: Dict[str, Any]
    protocol: Dict[str, Any]
    mlflow_run_id: str | None = None
    tracking_uri: str | None = None
    dataset_fingerprint: str | None = None


@dataclass
class ExportResult:
    """The files written (format -> path), the manifest, and what was skipped or logged."""

    out_dir: Path
    files: Dict[str, Path]
    manifest: Dict[str, Any]
    skipped: Dict[str, str] = field(default_factory=dict)
    mlflow_logged: bool = False


# ------------------------------------------------------------------------------------------- sources
def _frame_rate_from_data(data: Mapping[str, Any], where: str) -> float:
    """The frame rate the training data module used (dataset.yml wins, as in ``resolve_frame_rate``)."""
    from seqdeepipc.data import layout

    root = data.get("root")
    if root and (Path(str(root)) / layout.METADATA_FILE).is_file():
        stored = layout.read_metadata(root).get("frame_rate_hz")
        if stored is not None:
            return float(stored)
    if data.get("frame_rate_hz") is not None:
        return float(data["frame_rate_hz"])
    if root and Path(str(root)).is_dir():
        return 1.0  # the data module's default for a root without dataset.yml (the real recordings)
    raise ValueError(
        f"{where}: cannot tell the training frame rate: the dataset root {root!r} is not on this machine and "
        "the checkpoint stores no frame_rate_hz; pass frame_rate_hz=<Hz> (the synthetic data is 4 Hz)"
    )


def source_from_checkpoint(path: str | Path, frame_rate_hz: float | None = None) -> Source:
    """A training checkpoint (Lightning ``.ckpt`` with the ``seqdeepipc`` bundle)."""
    from seqdeepipc.bundle import load

    path = Path(path)
    info = read_checkpoint(path)[BUNDLE_KEY]
    for key in ("net_name", "net_config", "input_spec", "protocol"):
        if key not in info:
            raise ValueError(f"{path}: the '{BUNDLE_KEY}' section lacks field {key!r}")
    config = info.get("config") or {}
    data = dict(config.get("data") or {})
    variant = config.get("variant")
    variant_name = variant.get("name") if isinstance(variant, Mapping) else variant
    spec = dict(info["input_spec"])
    missing = [k for k in SPEC_KEYS if k not in spec]
    if missing:
        raise ValueError(f"{path}: input_spec lacks {missing}")
    if frame_rate_hz is None:
        frame_rate_hz = spec.get("frame_rate_hz")
    if frame_rate_hz is None:
        frame_rate_hz = _frame_rate_from_data(data, str(path))
    logger = config.get("logger") or {}
    return Source(
        net=load(path),
        path=path,
        kind="training_checkpoint",
        variant=str(variant_name or _infer_variant(info["net_name"], info["net_config"], str(path))),
        input_spec=spec,
        frame_rate_hz=float(frame_rate_hz),
        data={k: data.get(k, v) for k, v in DATA_DEFAULTS.items()},
        protocol={k: info["protocol"][k] for k in PROTOCOL_KEYS},
        mlflow_run_id=info.get("mlflow_run_id"),
        tracking_uri=logger.get("tracking_uri"),
        dataset_fingerprint=info.get("dataset"),
    )


def _infer_variant(name: str, config: Mapping[str, Any], where: str) -> str:
    for variant in ("paper", "authors"):
        if all(config.get(k) == v for k, v in variant_options(name, variant).items()):
            return variant
    raise ValueError(
        f"{where}: the net's switches match neither variant=paper nor variant=authors "
        f"({ {k: config.get(k) for k in variant_options(name, 'paper')} }); "
        "pass net_file.variant=<paper|authors>"
    )


def source_from_net_file(
    path: str | Path,
    spec: Mapping[str, Any],
    presets: Mapping[str, Mapping[str, Any]],
    variant: str | None = None,
) -> Source:
    """A ``save_net`` file (e.g. converted from the authors' format), which carries no input spec.

    ``spec``: seq_len, seq_gap, wp_gap, n_waypoints, bearing_gap, input_size, frame_rate_hz (the
    ``net_file`` section of ``conf/export.yaml``). ``presets``: variant name -> its settings (the
    ``conf/variant/*.yaml`` files) for the data and control switches. ``variant`` None = inferred from
    the net's switches.
    """
    path = Path(path)
    net = load_net(path).eval()
    name = variant or _infer_variant(net.name, net.config, str(path))
    if name not in presets:
        raise ValueError(f"{path}: variant {name!r} unknown; expected one of {sorted(presets)}")
    required = [k for k in SPEC_KEYS if k != "control_dim"] + ["frame_rate_hz"]
    missing = [k for k in required if spec.get(k) is None]
    if missing:
        raise ValueError(f"{path}: a net file carries no input spec, and net_file lacks {missing}")
    input_spec = {k: spec[k] for k in required if k != "frame_rate_hz"}
    input_spec["input_size"] = [int(v) for v in spec["input_size"]]
    input_spec["control_dim"] = int(net.config.get("control_dim", 3))
    input_spec["n_waypoints"] = int(net.config.get("n_waypoints", spec["n_waypoints"]))  # the net's own
    settings = presets[name]
    return Source(
        net=net,
        path=path,
        kind="net_file",
        variant=name,
        input_spec=input_spec,
        frame_rate_hz=float(spec["frame_rate_hz"]),
        data={k: settings.get(k, v) for k, v in DATA_DEFAULTS.items()},
        protocol={k: settings[k] for k in PROTOCOL_KEYS},
    )


def is_training_checkpoint(path: str | Path) -> bool:
    """True for a file with the ``seqdeepipc`` bundle section, False for a net file.

    A file that is no readable PyTorch dict at all (missing, cut short, foreign) is refused here, by name.
    """
    what = "a training checkpoint (.ckpt) or a seqdeepipc net file (ckpt_path=)"
    return BUNDLE_KEY in load_checkpoint(path, what=what, remedy="re-copy it, or re-run training")


# ------------------------------------------------------------------------------------------ manifest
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


def control_section(source: Source) -> Dict[str, Any]:
    c = int(source.input_spec["control_dim"])
    policy = control_policy(source)
    section: Dict[str, Any] = {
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
        section["pid"] = {
            "turn_gains": [pid.turn.kp, pid.turn.ki, pid.turn.kd],
            "speed_gains": [pid.speed.kp, pid.speed.ki, pid.speed.kd],
            "window": pid.turn.n,
            "err_angle_mul": pid.err_angle_mul,
            "des_speed_mul": pid.des_speed_mul,
            "max_throttle": pid.max_throttle,
            "turn_sign": pid.turn_sign,
        }
        section["blend"] = {
            "eps": blender.eps,
            "w_pid_lat": blender.w_pid_lat,
            "w_pid_lon": blender.w_pid_lon,
        }
    return section


def git_commit() -> Dict[str, Any]:
    """The commit of the source tree the exporter runs from (read-only git calls), or nulls."""
    repo = Path(__file__).resolve().parents[2]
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


def output_shapes(net: nn.Module, spec: Mapping[str, Any]) -> Dict[str, List[Any]]:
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


def build_manifest(source: Source, name: str) -> Dict[str, Any]:
    """Everything the runtime (or a C++ user) needs besides the graph. ``files``/``parity`` come later."""
    from seqdeepipc.data.layout import CLASS_NAMES, PALETTE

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


# -------------------------------------------------------------------------------------------- parity
def parity_batch(manifest: Mapping[str, Any], batch_size: int = 3, seed: int = 0) -> Dict[str, Tensor]:
    """A realistic non-zero batch: random uint8 images, a ground plane of points with sky (NaN) rows,
    depth from those points, route points ahead, walking speeds and every command."""
    g = torch.Generator().manual_seed(seed)
    k = int(manifest["seq_len"])
    h, w = manifest["input"]["size"]
    b = int(batch_size)
    rgb = torch.randint(0, 256, (b, k, 3, h, w), dtype=torch.uint8, generator=g)
    lateral = torch.rand(b, k, h, w, generator=g) * 16.0 - 8.0
    forward = torch.rand(b, k, h, w, generator=g) * 15.0 + 0.5
    height = torch.rand(b, k, h, w, generator=g) * 2.0 - 0.5
    points = torch.stack([lateral, forward], dim=2)
    depth = torch.sqrt(lateral**2 + forward**2 + height**2) / float(
        manifest["input"]["depth"]["depth_range_m"]
    )
    depth = depth.clamp(0.0, 1.0).unsqueeze(2)
    sky = max(1, h // 8)
    if manifest["input"]["points"]["invalid_points"] == "nan":
        points[..., :sky, :] = float("nan")
        depth[..., :sky, :] = float("nan")
    else:  # the authors' loader: NaN -> 0 m
        points[..., :sky, :] = 0.0
        depth[..., :sky, :] = 0.0
    rp = torch.stack([torch.rand(b, generator=g) * 6.0 - 3.0, torch.rand(b, generator=g) * 8.0 + 2.0], dim=1)
    route_points = torch.stack([rp, rp * 2.0], dim=1)
    speed_dim = int(manifest["input"]["speed"]["dim"])
    return {
        "rgb": rgb,
        "points": points,
        "depth": depth,
        "route_points": route_points,
        "speed": torch.rand(b, speed_dim, generator=g) * 1.2 + 0.2,
        "command": torch.arange(b, dtype=torch.int64) % 3,
    }


def compare_outputs(expected: Mapping[str, Tensor], got: Mapping[str, Tensor]) -> Dict[str, float]:
    """Max abs difference per output; inf where keys, shapes or NaN positions differ."""
    diffs: Dict[str, float] = {}
    for key in sorted(set(expected) | set(got)):
        if key not in expected or key not in got:
            diffs[key] = math.inf
            continue
        a = torch.as_tensor(expected[key]).detach().to(torch.float64)
        b = torch.as_tensor(got[key]).detach().to(torch.float64)
        if a.shape != b.shape or not torch.equal(torch.isnan(a), torch.isnan(b)):
            diffs[key] = math.inf
            continue
        mask = ~torch.isnan(a)
        diffs[key] = float((a[mask] - b[mask]).abs().max()) if bool(mask.any()) else 0.0
    return diffs


def check_parity(
    what: str, expected: Mapping[str, Tensor], got: Mapping[str, Tensor], tolerance: float
) -> Dict:
    diffs = compare_outputs(expected, got)
    worst = max(diffs.values()) if diffs else math.inf
    if not worst <= tolerance:
        bad = {k: v for k, v in diffs.items() if not v <= tolerance}
        raise ParityError(
            f"{what} does not match the eager network: max abs diff per output {bad} "
            f"> tolerance {tolerance}; "
            "nothing was written"
        )
    return {"max_abs_diff": worst, "per_output": diffs, "tolerance": tolerance}


# ----------------------------------------------------------------------------------------- exporters
def script_net(net: nn.Module) -> torch.jit.ScriptModule:
    """``torch.jit.script`` of the network (its ``forward``, ``encode_frame`` and ``decide``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        return torch.jit.script(net)


class OnnxForward(nn.Module):
    """The full K-frame forward with positional tensor inputs (the net's input keys) and tuple outputs."""

    def __init__(self, net: nn.Module, input_keys: Sequence[str], output_keys: Sequence[str]) -> None:
        super().__init__()
        self.net = net
        self.input_keys = list(input_keys)
        self.output_keys = list(output_keys)

    def forward(self, *inputs: Tensor):
        out = self.net(dict(zip(self.input_keys, inputs)))
        return tuple(out[k] for k in self.output_keys)


def onnx_missing() -> str | None:
    """Why ONNX export cannot run here, or None when onnx, onnxruntime and onnxscript import."""
    missing = []
    for module in ("onnx", "onnxruntime", "onnxscript"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        return f"ONNX skipped: {', '.join(missing)} not installed (pip install onnx onnxruntime onnxscript)"
    return None


def export_onnx(net: nn.Module, batch: Mapping[str, Tensor], path: Path) -> Dict[str, Any]:
    """Write the ONNX graph of the full forward for this batch shape (B, K fixed); returns its description."""
    keys = list(net.input_keys)
    with torch.no_grad():
        outputs = list(net(dict(batch)).keys())
    wrapper = OnnxForward(net, keys, outputs).eval()
    args = tuple(batch[k] for k in keys)
    errors = []
    # torch.export (dynamo) first; the TorchScript-based exporter traces past the nets' data-dependent
    # input checks (e.g. the command range check), which torch.export cannot guard on.
    for exporter, dynamo in (("dynamo", True), ("torchscript", False)):
        try:
            with warnings.catch_warnings(), _quiet():
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    wrapper,
                    args,
                    str(path),
                    input_names=keys,
                    output_names=outputs,
                    opset_version=ONNX_OPSET,
                    dynamo=dynamo,
                )
        except Exception as e:
            errors.append(f"{exporter}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            path.unlink(missing_ok=True)
            continue
        return {
            "inputs": keys,
            "outputs": outputs,
            "opset": ONNX_OPSET,
            "exporter": exporter,
            "shapes": {k: list(batch[k].shape) for k in keys},
        }
    raise RuntimeError("; ".join(errors))


@contextlib.contextmanager
def _quiet():
    """Silence the ONNX exporter's progress prints (it writes to stdout)."""
    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
        yield


def onnx_part(
    net: nn.Module,
    batch: Mapping[str, Tensor],
    expected: Mapping[str, Tensor],
    tmp: Path,
    final_name: str,
    tolerance: float,
    require: bool,
) -> tuple[Dict[str, Any], Dict[str, Any] | None]:
    """Export and check the ONNX graph into ``tmp``: (manifest files entry, parity entry or None).

    The entry is ``{"file": final_name, ...}`` when the graph passed, else ``{"status": "skipped" |
    "refused", "reason": ...}`` and ``tmp`` is removed (raised instead when ``require``).
    """
    reason = onnx_missing()
    status = "skipped"
    description = None
    if reason is None:
        try:
            description = export_onnx(net, batch, tmp)
        except Exception as e:  # the exporters cannot express the network
            reason = f"ONNX skipped: the exporter failed on {net.name} ({type(e).__name__}: {e})"[:2000]
    parity = None
    if description is not None:
        got = run_onnx(tmp, batch, description)
        try:
            parity = check_parity("the ONNX graph (onnxruntime)", expected, got, tolerance)
        except ParityError as e:
            if require:
                raise
            reason, status = f"ONNX refused: {e}", "refused"
            parity = {"per_output": compare_outputs(expected, got), "tolerance": tolerance}
    if reason is not None:
        tmp.unlink(missing_ok=True)
        if require:
            raise RuntimeError(reason)
        return {"status": status, "reason": reason}, parity
    return {"file": final_name, **description}, parity


def run_onnx(path: Path, batch: Mapping[str, Tensor], description: Mapping[str, Any]) -> Dict[str, Tensor]:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {k: batch[k].numpy() for k in description["inputs"]}
    results = session.run(list(description["outputs"]), feeds)
    return {k: torch.from_numpy(v) for k, v in zip(description["outputs"], results)}


# ---------------------------------------------------------------------------------------------- main
def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def export(
    source: Source,
    out_dir: str | Path,
    name: str | None = None,
    formats: Sequence[str] = FORMATS,
    tolerance: float = TOLERANCE,
    parity_batch_size: int = 3,
    log_to_mlflow: bool = True,
    require_onnx: bool = False,
) -> ExportResult:
    """Script (and ONNX-export) ``source.net``, check parity, write the artifact; see the module docstring.

    A TorchScript file that fails the parity check raises :class:`ParityError` and nothing is written. An
    ONNX graph that cannot be made or fails the check is not written either; the manifest says why
    (``files.onnx.status`` "skipped" or "refused") and the TorchScript artifact is still written, unless
    ``require_onnx`` makes that an error too.
    """
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or "torchscript" not in formats:
        raise ValueError(
            f"format must list torchscript (and optionally onnx), from {FORMATS}; got {list(formats)}"
        )
    net = source.net.float().eval()
    name = name or f"{net.name}_K{int(source.input_spec['seq_len'])}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = build_manifest(source, name)
    batch = parity_batch(manifest, parity_batch_size)
    with torch.no_grad():
        expected = net(batch)
    manifest_core = json.dumps(manifest, default=str)

    ts_final, ts_tmp = out_dir / f"{name}.ts", out_dir / f".{name}.ts.tmp"
    onnx_final, onnx_tmp = out_dir / f"{name}.onnx", out_dir / f".{name}.onnx.tmp"
    files: Dict[str, Any] = {}
    parity: Dict[str, Any] = {}
    skipped: Dict[str, str] = {}
    try:
        scripted = script_net(net)
        scripted.save(str(ts_tmp), _extra_files={MANIFEST_FILE: manifest_core})
        loaded = torch.jit.load(str(ts_tmp))
        # optimized_execution(False): no profiling runs (seconds on a big graph); the same kernels on the CPU
        with torch.no_grad(), torch.jit.optimized_execution(False):
            parity["torchscript"] = check_parity("the TorchScript file", expected, loaded(batch), tolerance)
        files["torchscript"] = {"file": ts_final.name}
        if "onnx" in formats:
            entry, onnx_parity = onnx_part(
                net, batch, expected, onnx_tmp, onnx_final.name, tolerance, require_onnx
            )
            files["onnx"] = entry
            if onnx_parity is not None:
                parity["onnx"] = onnx_parity
            if "reason" in entry:
                skipped["onnx"] = entry["reason"]
                warnings.warn(entry["reason"], stacklevel=2)
        parity["batch"] = {k: list(v.shape) for k, v in batch.items()}
    except BaseException:
        for tmp in (ts_tmp, onnx_tmp):
            tmp.unlink(missing_ok=True)
        raise
    os.replace(ts_tmp, ts_final)
    written = {"torchscript": ts_final}
    if "onnx" in files and "file" in files["onnx"]:
        os.replace(onnx_tmp, onnx_final)
        written["onnx"] = onnx_final
    for fmt, path in written.items():
        files[fmt].update({"sha256": sha256_file(path), "bytes": path.stat().st_size})
    manifest["files"] = files
    manifest["parity"] = parity
    _write_json(out_dir / MANIFEST_FILE, manifest)
    written["manifest"] = out_dir / MANIFEST_FILE
    result = ExportResult(out_dir=out_dir, files=written, manifest=manifest, skipped=skipped)
    if log_to_mlflow:
        result.mlflow_logged = log_artifacts(source, list(written.values()))
    return result


def log_artifacts(source: Source, paths: Sequence[Path]) -> bool:
    """Log the files under ``export/`` of the training run the checkpoint names; False when it names none."""
    if not source.mlflow_run_id:
        return False
    if not source.tracking_uri:
        warnings.warn(
            f"{source.path}: names MLflow run {source.mlflow_run_id} but no logger.tracking_uri; not logged",
            stacklevel=2,
        )
        return False
    from mlflow.tracking import MlflowClient

    from seqdeepipc.tracking import store_uri

    client = MlflowClient(store_uri(str(source.tracking_uri)))
    for path in paths:
        client.log_artifact(source.mlflow_run_id, str(path), "export")
    return True


def source_from_config(cfg) -> Source:
    """The export source a Hydra config names (``ckpt_path``; ``net_file`` for net files)."""
    from omegaconf import OmegaConf

    from seqdeepipc.config import CONF_DIR

    path = Path(str(cfg.ckpt_path))  # is_training_checkpoint refuses a missing or unreadable file by name
    rate = cfg.get("frame_rate_hz")
    if is_training_checkpoint(path):
        return source_from_checkpoint(path, None if rate is None else float(rate))
    spec = OmegaConf.to_container(cfg.net_file, resolve=True)
    if rate is not None:
        spec["frame_rate_hz"] = float(rate)
    presets = {
        v: OmegaConf.to_container(OmegaConf.load(CONF_DIR / "variant" / f"{v}.yaml"), resolve=True)
        for v in ("paper", "authors")
    }
    variant = spec.pop("variant", None)
    return source_from_net_file(path, spec, presets, variant)


def parse_formats(value) -> List[str]:
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return [str(v) for v in value]


def main_from_config(cfg) -> ExportResult:
    source = source_from_config(cfg)
    name = cfg.get("name") or f"{source.net.name}_K{int(source.input_spec['seq_len'])}"
    out_dir = Path(str(cfg.out_dir)) if cfg.get("out_dir") else Path(str(cfg.export_root)) / name
    result = export(
        source,
        out_dir,
        name=name,
        formats=parse_formats(cfg.format),
        tolerance=float(cfg.tolerance),
        log_to_mlflow=bool(cfg.mlflow),
        require_onnx=bool(cfg.get("require_onnx", False)),
    )
    for fmt, path in result.files.items():
        diff = result.manifest["parity"].get(fmt, {}).get("max_abs_diff")
        print(f"{fmt:12s} {path}" + ("" if diff is None else f"  (parity max abs diff {diff:.2e})"))
    for fmt, reason in result.skipped.items():
        print(f"{fmt:12s} {reason}")
    if result.mlflow_logged:
        print(f"logged to MLflow run {source.mlflow_run_id} under export/")
    runtimes = cfg.get("check_runtimes")
    if runtimes:  # measured portability: load + forward under each runtime torch (manifest "portability")
        from seqdeepipc.runtime.portability import measure_and_record

        section = measure_and_record(out_dir, [str(p) for p in runtimes])
        result.manifest["portability"] = section
        for entry in section["checked"]:
            state = "loaded" if entry.get("reproduced") else f"refused: {entry.get('error')}"
            print(f"{'runtime':12s} torch {entry.get('torch')}: {state}")
        print(f"{'runtime':12s} oldest torch that loads it: {section['oldest_loaded']}")
    return result


def _hydra_main() -> None:
    from seqdeepipc.config import hydra_main

    @hydra_main("export")
    def main(cfg) -> None:
        main_from_config(cfg)

    main()


if __name__ == "__main__":
    _hydra_main()

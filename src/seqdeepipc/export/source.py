"""What an export starts from: a training checkpoint (``.ckpt`` with the ``seqdeepipc`` section, read by
:mod:`seqdeepipc.nets.bundle`) or a net file (``nets.checkpoints.save_net`` format), as a :class:`Source`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch import nn

from seqdeepipc.errors import InputError
from seqdeepipc.nets import load_net, variant_options
from seqdeepipc.nets.bundle import BUNDLE_KEY, read_checkpoint
from seqdeepipc.nets.checkpoint_io import load_checkpoint

# Data settings the runtime needs, with the data module's defaults (Go2DataModule).
DATA_DEFAULTS: dict[str, Any] = {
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


@dataclass
class Source:
    """What an export starts from: the eval-mode float32 network and everything needed to feed it."""

    net: nn.Module
    path: Path
    kind: str  # "training_checkpoint" or "net_file"
    variant: str
    input_spec: dict[str, Any]
    frame_rate_hz: float
    data: dict[str, Any]
    protocol: dict[str, Any]
    mlflow_run_id: str | None = None
    tracking_uri: str | None = None
    dataset_fingerprint: str | None = None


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
    raise InputError(
        f"{where}: cannot tell the training frame rate: the dataset root {root!r} is not on this machine and "
        "the checkpoint stores no frame_rate_hz; pass frame_rate_hz=<Hz> (the synthetic data is 4 Hz)"
    )


def source_from_checkpoint(path: str | Path, frame_rate_hz: float | None = None) -> Source:
    """A training checkpoint (Lightning ``.ckpt`` with the ``seqdeepipc`` bundle)."""
    from seqdeepipc.nets.bundle import load

    path = Path(path)
    info = read_checkpoint(path)[BUNDLE_KEY]
    for key in ("net_name", "net_config", "input_spec", "protocol"):
        if key not in info:
            raise InputError(f"{path}: the '{BUNDLE_KEY}' section lacks field {key!r}")
    config = info.get("config") or {}
    data = dict(config.get("data") or {})
    variant = config.get("variant")
    variant_name = variant.get("name") if isinstance(variant, Mapping) else variant
    spec = dict(info["input_spec"])
    missing = [k for k in SPEC_KEYS if k not in spec]
    if missing:
        raise InputError(f"{path}: input_spec lacks {missing}")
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
    raise InputError(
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
        raise InputError(f"{path}: variant {name!r} unknown; expected one of {sorted(presets)}")
    required = [k for k in SPEC_KEYS if k != "control_dim"] + ["frame_rate_hz"]
    missing = [k for k in required if spec.get(k) is None]
    if missing:
        raise InputError(f"{path}: a net file carries no input spec, and net_file lacks {missing}")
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

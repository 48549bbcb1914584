"""Write the artifact :mod:`seqdeepipc.runtime.artifact` reads: ``<name>.ts`` (``torch.jit.script`` of the
eval-mode float32 network), ``manifest.json`` beside it (also embedded in the ``.ts``) and, optionally,
``<name>.onnx``; every file passes the parity check before it is written. ``heads="drive"`` scripts the
network without its training-only decoders and ``optimize`` freezes / converts it (:mod:`.drive`)."""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from seqdeepipc.errors import InputError
from seqdeepipc.export.drive import export_net, heads_section, outputs_of, restrict, script_for_export
from seqdeepipc.export.manifest import build_manifest, write_json
from seqdeepipc.export.onnx import onnx_part
from seqdeepipc.export.parity import TOLERANCE, check_parity
from seqdeepipc.export.publish import log_artifacts
from seqdeepipc.export.source import Source
from seqdeepipc.nets import count_parameters
from seqdeepipc.runtime.artifact import MANIFEST_FILE, sha256_file
from seqdeepipc.runtime.batch import parity_batch

FORMATS = ("torchscript", "onnx")


@dataclass
class ExportResult:
    """The files written (format -> path), the manifest, and what was skipped or logged."""

    out_dir: Path
    files: dict[str, Path]
    manifest: dict[str, Any]
    skipped: dict[str, str] = field(default_factory=dict)
    mlflow_logged: bool = False


def script_net(net: nn.Module) -> torch.jit.ScriptModule:
    """``torch.jit.script`` of the network (its ``forward``, ``encode_frame`` and ``decide``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        return torch.jit.script(net)


def default_name(source: Source, heads: str = "full") -> str:
    """``<model>_K<K>``, with ``_drive`` for a drive artifact."""
    name = f"{source.net.name}_K{int(source.input_spec['seq_len'])}"
    return name if heads == "full" else f"{name}_{heads}"


def export(
    source: Source,
    out_dir: str | Path,
    name: str | None = None,
    formats: Sequence[str] = FORMATS,
    tolerance: float = TOLERANCE,
    parity_batch_size: int = 3,
    log_to_mlflow: bool = True,
    require_onnx: bool = False,
    heads: str = "full",
    optimize: Sequence[str] = (),
) -> ExportResult:
    """Script (and ONNX-export) ``source.net``, check parity, write the artifact; see the module docstring.

    ``heads``: ``"full"`` (every output, the default) or ``"drive"`` (without the decoders that feed only
    a training loss; its outputs are checked against the full network's same outputs; default name
    ``<model>_K<K>_drive``). ``optimize``: some of ``freeze``, ``fold``, ``channels_last``
    (:func:`seqdeepipc.export.drive.script_for_export`); the manifest's ``heads`` section says both.

    A TorchScript file that fails the parity check raises :class:`ParityError` and nothing is written. An
    ONNX graph that cannot be made or fails the check is not written either; the manifest says why
    (``files.onnx.status`` "skipped" or "refused") and the TorchScript artifact is still written, unless
    ``require_onnx`` makes that an error too.
    """
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or "torchscript" not in formats:
        raise InputError(
            f"format must list torchscript (and optionally onnx), from {FORMATS}; got {list(formats)}"
        )
    source_net = source.net.float().eval()
    net = export_net(source_net, heads)
    section = heads_section(source_net, heads, optimize)
    name = name or default_name(source, heads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = build_manifest(source, name)
    manifest["heads"] = section
    if heads != "full":  # the outputs and the parameters of what the file holds
        manifest["outputs"] = restrict(manifest["outputs"], section["outputs"])
        manifest["parameters"] = {
            "trainable": count_parameters(net),
            "total": count_parameters(net, trainable_only=False),
        }
    batch = parity_batch(manifest, parity_batch_size)
    with torch.no_grad():
        # the eager full network's outputs: a drive artifact must give the same ones
        expected = restrict(source_net(batch), outputs_of(net))
    manifest_core = json.dumps(manifest, default=str)

    ts_final, ts_tmp = out_dir / f"{name}.ts", out_dir / f".{name}.ts.tmp"
    onnx_final, onnx_tmp = out_dir / f"{name}.onnx", out_dir / f".{name}.onnx.tmp"
    files: dict[str, Any] = {}
    parity: dict[str, Any] = {}
    skipped: dict[str, str] = {}
    try:
        scripted = script_net(net) if not section["optimize"] else script_for_export(net, section["optimize"])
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
    write_json(out_dir / MANIFEST_FILE, manifest)
    written["manifest"] = out_dir / MANIFEST_FILE
    result = ExportResult(out_dir=out_dir, files=written, manifest=manifest, skipped=skipped)
    if log_to_mlflow:
        folder = "export" if heads == "full" else f"export/{heads}"  # a drive artifact beside the full one
        result.mlflow_logged = log_artifacts(source, list(written.values()), folder)
    return result

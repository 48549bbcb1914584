"""The ONNX graph of the full K-frame forward (where the network allows and onnx + onnxruntime are
installed), checked with onnxruntime against the eager network."""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from seqdeepipc.export.parity import ParityError, check_parity, compare_outputs

ONNX_OPSET = 18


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


def export_onnx(net: nn.Module, batch: Mapping[str, Tensor], path: Path) -> dict[str, Any]:
    """Write the ONNX graph of the full forward for this batch shape (B, K fixed); returns its description."""
    keys = list(net.input_keys)
    with torch.no_grad():
        outputs = list(net(dict(batch)).keys())
    # an ONNX graph's names are unique: a net that reads and predicts a key (aim_mt_si's depth) names the
    # output <key>_out
    names = [f"{k}_out" if k in keys else k for k in outputs]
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
                    output_names=names,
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
            "output_names": names,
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
) -> tuple[dict[str, Any], dict[str, Any] | None]:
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


def run_onnx(path: Path, batch: Mapping[str, Tensor], description: Mapping[str, Any]) -> dict[str, Tensor]:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {k: batch[k].numpy() for k in description["inputs"]}
    results = session.run(list(description.get("output_names", description["outputs"])), feeds)
    return {k: torch.from_numpy(v) for k, v in zip(description["outputs"], results)}

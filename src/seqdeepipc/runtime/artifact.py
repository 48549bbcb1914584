"""Load an exported artifact: ``<name>.ts`` (TorchScript) and the ``manifest.json`` beside it.

Torch and the standard library only. The manifest is also embedded in the ``.ts`` file (extra file
``manifest.json``), so the TorchScript file alone still describes itself.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict

import torch

MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "seqdeepipc-artifact"
MANIFEST_VERSION = 1


@dataclass
class Artifact:
    """A loaded artifact: the scripted network (eval mode) and its manifest."""

    module: torch.jit.ScriptModule
    manifest: Dict[str, Any]
    path: Path

    @property
    def seq_len(self) -> int:
        return int(self.manifest["seq_len"])

    @property
    def input_size(self) -> tuple[int, int]:
        h, w = self.manifest["input"]["size"]
        return int(h), int(w)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _version_tuple(version: str) -> tuple[int, ...]:
    parts = []
    for piece in version.split("+")[0].split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def read_manifest(path: str | Path) -> Dict[str, Any]:
    """The manifest of an artifact folder, ``.ts`` file or ``manifest.json`` (checked format and version)."""
    path = Path(path)
    file = (
        path / MANIFEST_FILE
        if path.is_dir()
        else path.with_name(MANIFEST_FILE)
        if path.suffix != ".json"
        else path
    )
    if not file.is_file():
        raise FileNotFoundError(
            f"{file}: no manifest (an artifact is <name>.ts with manifest.json beside it)"
        )
    try:
        manifest = json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{file}: not valid JSON ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise ValueError(
            f"{file}: field 'format' must be {MANIFEST_FORMAT!r}, got {manifest.get('format')!r}"
        )
    version = manifest.get("version")
    if not isinstance(version, int) or version > MANIFEST_VERSION:
        raise ValueError(
            f"{file}: field 'version' is {version!r}; "
            f"this runtime reads manifest versions <= {MANIFEST_VERSION}"
        )
    for key in ("model", "seq_len", "input", "files", "control", "navigation", "timing"):
        if key not in manifest:
            raise ValueError(f"{file}: field {key!r} missing")
    return manifest


def load_artifact(
    path: str | Path, map_location: str | torch.device = "cpu", verify: bool = True
) -> Artifact:
    """Load the TorchScript network of an artifact (a folder, its ``.ts`` or its ``manifest.json``).

    ``verify`` checks the ``.ts`` file's sha256 against the manifest. A warning says when the artifact
    was written by a newer torch than this one (serialized TorchScript is not forward compatible).
    """
    path = Path(path)
    manifest = read_manifest(path)
    folder = path if path.is_dir() else path.parent
    entry = manifest["files"].get("torchscript")
    if not entry or "file" not in entry:
        raise ValueError(f"{folder / MANIFEST_FILE}: field files.torchscript.file missing")
    ts_file = folder / entry["file"]
    if not ts_file.is_file():
        raise FileNotFoundError(
            f"{ts_file}: the TorchScript file named by {folder / MANIFEST_FILE} is missing"
        )
    if verify and entry.get("sha256") and sha256_file(ts_file) != entry["sha256"]:
        raise ValueError(
            f"{ts_file}: sha256 differs from files.torchscript.sha256 in the manifest (file changed?)"
        )
    exported = str(manifest.get("torch_version", ""))
    if exported and _version_tuple(exported)[:2] > _version_tuple(torch.__version__)[:2]:
        warnings.warn(
            f"{ts_file}: exported with torch {exported}, newer than this torch {torch.__version__}; "
            "TorchScript files are not forward compatible, export with a torch no newer than the robot's",
            stacklevel=2,
        )
    module = torch.jit.load(str(ts_file), map_location=map_location)
    module.eval()
    return Artifact(module=module, manifest=manifest, path=ts_file)

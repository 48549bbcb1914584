"""Load an exported artifact: ``<name>.ts`` (TorchScript) and the ``manifest.json`` beside it.

Torch and the standard library only. The manifest is also embedded in the ``.ts`` file (extra file
``manifest.json``), so the TorchScript file alone still describes itself.
"""

from __future__ import annotations

import hashlib
import json
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from seqdeepipc.errors import InputError

# The writer (seqdeepipc.export.manifest / .artifact) imports these: they are defined here only.
MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "seqdeepipc-artifact"
MANIFEST_VERSION = 1


@dataclass
class Artifact:
    """A loaded artifact: the scripted network (eval mode) and its manifest."""

    module: torch.jit.ScriptModule
    manifest: dict[str, Any]
    path: Path

    @property
    def seq_len(self) -> int:
        return int(self.manifest["seq_len"])

    @property
    def input_size(self) -> tuple[int, int]:
        h, w = self.manifest["input"]["size"]
        return int(h), int(w)

    @property
    def heads(self) -> str:
        """``"full"`` (every output the network has) or ``"drive"`` (without the decoders that feed only a
        training loss); manifests written before the option say nothing and hold the full network."""
        section = self.manifest.get("heads")
        return str(section["kind"]) if isinstance(section, dict) and "kind" in section else "full"

    @property
    def outputs(self) -> list[str]:
        """The output keys of ``decide`` / ``forward`` (manifest ``heads.outputs``, else ``outputs``)."""
        section = self.manifest.get("heads")
        if isinstance(section, dict) and "outputs" in section:
            return [str(k) for k in section["outputs"]]
        return [str(k) for k in self.manifest.get("outputs", {})]


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def version_tuple(version: str) -> tuple[int, ...]:
    """``"2.5.1+cu121"`` -> ``(2, 5, 1)``: the release numbers of a version string, for ordering."""
    parts = []
    for piece in version.split("+")[0].split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of an artifact folder, ``.ts`` file or ``manifest.json`` (checked format and version)."""
    path = Path(path)
    if not path.exists():  # name the path given, not the manifest.json its parent folder would hold
        raise FileNotFoundError(
            f"{path}: no such file or folder; expected an artifact (a folder with <name>.ts and "
            "manifest.json, written by python -m seqdeepipc.export), its .ts or its manifest.json"
        )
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
        raise InputError(f"{file}: not valid JSON ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise InputError(
            f"{file}: field 'format' must be {MANIFEST_FORMAT!r}, got {manifest.get('format')!r}"
        )
    version = manifest.get("version")
    if not isinstance(version, int) or version > MANIFEST_VERSION:
        raise InputError(
            f"{file}: field 'version' is {version!r}; "
            f"this runtime reads manifest versions <= {MANIFEST_VERSION}"
        )
    for key in ("model", "seq_len", "input", "files", "control", "navigation", "timing"):
        if key not in manifest:
            raise InputError(f"{file}: field {key!r} missing")
    return manifest


def load_artifact(
    path: str | Path, map_location: str | torch.device = "cpu", verify: bool = True
) -> Artifact:
    """Load the TorchScript network of an artifact (a folder, its ``.ts`` or its ``manifest.json``).

    ``verify`` checks the ``.ts`` file's size and sha256 against the manifest. A warning says when the
    artifact was written by a newer torch than this one (serialized TorchScript is not forward
    compatible); a file torch cannot load raises :class:`ArtifactLoadError` naming the file, what is
    wrong with it and both torch versions, not torch's C++ trace.
    """
    path = Path(path)
    manifest = read_manifest(path)
    folder = path if path.is_dir() else path.parent
    entry = manifest["files"].get("torchscript")
    if not entry or "file" not in entry:
        raise InputError(f"{folder / MANIFEST_FILE}: field files.torchscript.file missing")
    ts_file = folder / entry["file"]
    if not ts_file.is_file():
        raise FileNotFoundError(
            f"{ts_file}: the TorchScript file named by {folder / MANIFEST_FILE} is missing"
        )
    if verify:
        check_file(ts_file, entry, "files.torchscript", folder / MANIFEST_FILE)
    exported = str(manifest.get("torch_version", ""))
    newer = bool(exported) and version_tuple(exported)[:2] > version_tuple(torch.__version__)[:2]
    if newer:
        warnings.warn(
            f"{ts_file}: exported with torch {exported}, newer than this torch {torch.__version__}; "
            "TorchScript files are not forward compatible, export with a torch no newer than the robot's",
            stacklevel=2,
        )
    try:
        module = torch.jit.load(str(ts_file), map_location=map_location)
    except Exception as e:  # torch's C++ reader raises RuntimeError with a C++ trace; say what it means
        raise ArtifactLoadError(describe_load_failure(ts_file, manifest, e)) from None
    module.eval()
    return Artifact(module=module, manifest=manifest, path=ts_file)


class ArtifactLoadError(RuntimeError):
    """An artifact file that this torch cannot load: names the file, both torch versions and the remedy."""


ZIP_MAGIC = b"PK\x03\x04"
# What a foreign file most likely is, by its first bytes (a TorchScript file is a zip archive).
FILE_MAGIC = {
    b"\x89PNG": "a PNG image",
    b"\xff\xd8\xff": "a JPEG image",
    b"\x80\x02": "a legacy (non-zip) torch.save pickle",
    b"\x93NUMPY": "a numpy .npy array",
    b"\x08": "an ONNX or other protobuf file",
    b"{": "a JSON file",
    b"%PDF": "a PDF document",
}


def check_file(path: Path, entry: dict[str, Any], field: str, manifest_file: Path) -> None:
    """The file's size and sha256 against its manifest entry (``bytes``, ``sha256``); a clear error if not."""
    size = path.stat().st_size
    expected_size = entry.get("bytes")
    if isinstance(expected_size, int) and size != expected_size:
        raise InputError(
            f"{path}: {size} bytes, but {manifest_file} says {field}.bytes = {expected_size}"
            + (" (truncated or incomplete copy?)" if size < expected_size else " (a different file?)")
        )
    expected_sha = entry.get("sha256")
    if expected_sha:
        got = sha256_file(path)
        if got != expected_sha:
            raise InputError(
                f"{path}: sha256 differs from {field}.sha256 in the manifest {manifest_file} "
                f"(file changed?): file {got}, manifest {expected_sha}"
            )


def describe_load_failure(path: Path, manifest: dict[str, Any], error: Exception) -> str:
    """One message for a failed ``torch.jit.load``: what the file is, and which torch wrote and reads it."""
    running = torch.__version__
    exported = str(manifest.get("torch_version") or "unknown")
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(8)
    if not head.startswith(ZIP_MAGIC):
        kind = next((what for magic, what in FILE_MAGIC.items() if head.startswith(magic)), None)
        return (
            f"{path}: not a TorchScript file ({size} bytes; a TorchScript file is a zip archive, this one "
            f"{'looks like ' + kind if kind else 'starts with ' + repr(head)}); "
            "re-export it with python -m seqdeepipc.export"
        )
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except zipfile.BadZipFile as e:
        return (
            f"{path}: damaged TorchScript file ({size} bytes, {e}; truncated or incomplete copy?); "
            "copy the artifact again"
        )
    if not any(n.endswith("/data.pkl") for n in names) or not any("/code/" in n for n in names):
        return f"{path}: a zip archive but not a TorchScript module (no data.pkl / code/ records)"
    reason = _first_line(error)
    if exported != "unknown" and version_tuple(exported)[:2] > version_tuple(running)[:2]:
        return (
            f"{path}: torch {running} cannot load this TorchScript file, exported with torch {exported} "
            f"(manifest torch_version); TorchScript is not forward compatible. Export it under this torch: "
            f"make export CKPT=<checkpoint> TORCH={running.split('+')[0]} (see docs/deploy.md, Portability). "
            f"torch said: {reason}"
        )
    return (
        f"{path}: torch {running} cannot load this TorchScript file (exported with torch {exported}): "
        f"{reason}"
    )


def _first_line(error: Exception) -> str:
    """The informative line of torch's error, without the C++ stack trace that follows it."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    for ln in lines:
        if not ln.startswith(("Exception raised from", "frame #", "Traceback")):
            return ln[:500]
    return type(error).__name__

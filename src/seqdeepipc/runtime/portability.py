"""Which torch releases load and run an artifact, measured; recorded in its ``manifest.json``.

``python -m seqdeepipc.runtime.portability ARTIFACT_DIR [PYTHON ...]`` (default: the interpreters of
``.venv-runtime-*/`` in the current folder, as ``make runtime-check`` leaves them) runs, in each
interpreter, ``torch.jit.load`` of the artifact's ``.ts`` and its full forward on the export's parity
batch (handed over as ``.npz``), and compares the outputs with this interpreter's. Each interpreter needs
torch and numpy only (not this package). The results go to the manifest's ``portability`` section:
the exporting torch, one entry per torch tried (loaded, ran, max abs diff or the exact error) and the
oldest torch that loaded and reproduced the outputs. Nothing is assumed: an untried torch is not listed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch

from seqdeepipc.runtime.artifact import MANIFEST_FILE, read_manifest, version_tuple
from seqdeepipc.runtime.batch import parity_batch

TOLERANCE = 1e-4
# Run in the other interpreter: torch and numpy only; prints one JSON line.
CHILD = r"""
import json, sys
import numpy as np, torch
path, batch_file, out_file = sys.argv[1:4]
result = {"torch": torch.__version__, "loaded": False, "ran": False, "error": None}
def first_lines(e):
    keep = [ln.rstrip() for ln in str(e).splitlines() if ln.strip()]
    keep = [ln for ln in keep if not ln.lstrip().startswith(("frame #", "Exception raised from"))]
    return (type(e).__name__ + ": " + " | ".join(keep[:4]))[:1500]
try:
    module = torch.jit.load(path, map_location="cpu").eval()
    result["loaded"] = True
    batch = {k: torch.from_numpy(v) for k, v in np.load(batch_file).items()}
    torch.set_num_threads(1)
    with torch.no_grad():
        out = module(batch)
    np.savez(out_file, **{k: v.numpy() for k, v in out.items()})
    result["ran"] = True
except Exception as e:
    result["error"] = first_lines(e)
print(json.dumps(result))
"""


def default_pythons(root: str | Path = ".") -> list[Path]:
    return sorted(Path(root).glob(".venv-runtime-*/bin/python"))


def _batch(manifest: dict[str, Any]) -> dict[str, torch.Tensor]:
    return parity_batch(manifest, batch_size=1)  # the batch the export checked the artifact on


def measure(artifact_dir: str | Path, pythons: Sequence[str | Path], timeout_s: float = 900) -> list[dict]:
    """One entry per interpreter: its torch, loaded, ran, max abs diff to this torch's outputs, error."""
    artifact_dir = Path(artifact_dir)
    manifest = read_manifest(artifact_dir)
    ts = artifact_dir / manifest["files"]["torchscript"]["file"]
    batch = _batch(manifest)
    torch.set_num_threads(1)
    with torch.no_grad():
        expected = torch.jit.load(str(ts), map_location="cpu").eval()(batch)
    entries = []
    with tempfile.TemporaryDirectory() as tmp:
        batch_file = Path(tmp) / "batch.npz"
        np.savez(batch_file, **{k: v.numpy() for k, v in batch.items()})
        for i, python in enumerate(pythons):
            out_file = Path(tmp) / f"out{i}.npz"
            env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
            run = subprocess.run(
                [str(python), "-I", "-c", CHILD, str(ts.resolve()), str(batch_file), str(out_file)],
                capture_output=True,
                text=True,
                timeout=timeout_s,
                env=env,
            )
            try:
                entry = json.loads(run.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
                entry = {"torch": None, "loaded": False, "ran": False, "error": " | ".join(tail)[:1500]}
            entry["python"] = str(python)
            if entry.get("ran"):
                got = dict(np.load(out_file))
                diffs = [
                    float(np.nanmax(np.abs(got[k].astype(np.float64) - v.numpy().astype(np.float64))))
                    if k in got and got[k].shape == tuple(v.shape)
                    else float("inf")
                    for k, v in expected.items()
                ]
                entry["max_abs_diff"] = max(diffs) if diffs else 0.0
                entry["reproduced"] = entry["max_abs_diff"] <= TOLERANCE
            entries.append(entry)
    return entries


def record(artifact_dir: str | Path, entries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Merge the entries (by torch version) into ``manifest.json``'s ``portability`` section."""
    path = Path(artifact_dir) / MANIFEST_FILE
    manifest = json.loads(path.read_text())
    section = manifest.get("portability") or {}
    checked = {e["torch"]: e for e in section.get("checked", []) if e.get("torch")}
    for e in entries:
        checked[str(e.get("torch") or e["python"])] = dict(e)
    ordered = sorted(checked.values(), key=lambda e: version_tuple(str(e.get("torch") or "0")))
    good = [e["torch"] for e in ordered if e.get("ran") and e.get("reproduced")]
    refused = [e["torch"] for e in ordered if e.get("torch") and not e.get("loaded")]
    section = {
        "exported_with": manifest.get("torch_version"),
        "checked": ordered,
        "oldest_loaded": good[0] if good else None,
        "refused_by": refused,
        "tolerance": TOLERANCE,
        "measured": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "how": "torch.jit.load + forward on the parity batch in each interpreter (seqdeepipc.runtime.portability)",
    }
    manifest["portability"] = section
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    os.replace(tmp, path)
    return section


def measure_and_record(artifact_dir: str | Path, pythons: Sequence[str | Path]) -> dict[str, Any]:
    return record(artifact_dir, measure(artifact_dir, pythons))


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = "usage: python -m seqdeepipc.runtime.portability ARTIFACT_DIR [PYTHON ...]"
    if any(a in ("-h", "--help") for a in argv):
        print(f"{__doc__.strip()}\n\n{usage}")
        return 0
    if not argv:
        raise SystemExit(usage)
    pythons = argv[1:] or default_pythons()
    if not pythons:
        raise SystemExit("no interpreters given and no .venv-runtime-*/bin/python here (make runtime-check)")
    section = measure_and_record(argv[0], pythons)
    for e in section["checked"]:
        state = (
            f"loaded and ran, max abs diff {e['max_abs_diff']:.2e}"
            if e.get("ran")
            else f"{'loaded, failed to run' if e.get('loaded') else 'refused'}: {e.get('error')}"
        )
        print(f"torch {e.get('torch')}: {state}")
    print(
        f"exported with torch {section['exported_with']}; oldest that loaded it: {section['oldest_loaded']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

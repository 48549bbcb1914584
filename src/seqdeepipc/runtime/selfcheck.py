"""Prove the onboard runtime on the robot's install: torch, numpy, PyYAML, OpenCV and this package, nothing else.

``make runtime-check [TORCH=2.13.0]`` drives it (see docs/deploy.md). Its prepare step, a tiny synthetic
route and a fresh net file, needs the training stack and is a command of the export side
(``python -m seqdeepipc.export.selfcheck out=OUT``); then::

    python -m seqdeepipc.runtime.selfcheck record ARTIFACT ROUTE REF.json   # project venv: the reference run
    python -m seqdeepipc.runtime.selfcheck check ARTIFACT ROUTE REF.json [tolerance=1e-4] [out=RESULT.json] [minimal=true]

``record`` and ``check`` run the same loop: every recorded frame of ``ROUTE`` through
:class:`Navigator.step` (the replay's inputs), keeping the control and the network's outputs per frame,
then :func:`.replay.replay` once (no plot) for its control MAE. ``check`` compares with the reference
(max abs difference per quantity <= ``tolerance``; fallbacks identical) and fails when a module of the
training stack was imported; with ``minimal=true`` (the runtime check's venv) also when one is installed,
or any distribution that is neither the robot's set (:data:`ROBOT_SET`), one of its requirements, this
package nor pip's own tools (:func:`extra_distributions`).
"""

from __future__ import annotations

import json
import math
import re
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

# import names of the training stack: none may be imported by the runtime (PyYAML's yaml and OpenCV's cv2
# are the robot's, see .files)
TRAINING_STACK = (
    "lightning",
    "pytorch_lightning",
    "hydra",
    "omegaconf",
    "mlflow",
    "torchvision",
    "matplotlib",
    "torchmetrics",
)
# the robot's install as pip distributions (any OpenCV build), with everything they require
ROBOT_SET = (
    "torch",
    "numpy",
    "pyyaml",
    "opencv-python-headless",
    "opencv-python",
    "opencv-contrib-python-headless",
    "opencv-contrib-python",
)
# allowed as well, their requirements not: this package (--no-deps) and a venv's own tools
ALSO_ALLOWED = ("seqdeepipc", "pip", "setuptools", "wheel")
TOLERANCE = 1e-4  # float32 kernels of two torch releases on one CPU; the PID integrates the difference
USAGE = (
    "usage: python -m seqdeepipc.runtime.selfcheck record ARTIFACT ROUTE_DIR REF.json\n"
    "       python -m seqdeepipc.runtime.selfcheck check ARTIFACT ROUTE_DIR REF.json "
    "[tolerance=T] [out=RESULT.json] [minimal=true]\n"
    "(the prepare step, a route and a net file to export: python -m seqdeepipc.export.selfcheck out=OUT)"
)


def imported_training_modules() -> list[str]:
    """Top-level training-stack modules in ``sys.modules`` now."""
    roots = {name.split(".")[0] for name in list(sys.modules)}
    return sorted(roots & set(TRAINING_STACK))


def installed_training_modules() -> list[str]:
    """Training-stack modules this interpreter could import (installed); imports none of them."""
    from importlib.util import find_spec

    return sorted(name for name in TRAINING_STACK if find_spec(name) is not None)


def _dist_name(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def extra_distributions() -> list[str]:
    """Installed distributions outside the robot's install: neither in :data:`ROBOT_SET` nor required by
    one of those (transitively; optional extras not followed) nor :data:`ALSO_ALLOWED`."""
    from importlib import metadata

    installed = {}
    for dist in metadata.distributions():
        if dist.metadata["Name"]:
            installed.setdefault(_dist_name(dist.metadata["Name"]), dist)
    allowed = {_dist_name(n) for n in ALSO_ALLOWED}
    todo = [_dist_name(n) for n in ROBOT_SET]
    while todo:
        name = todo.pop()
        if name in allowed:
            continue
        allowed.add(name)
        for requirement in (installed[name].requires or []) if name in installed else []:
            spec, _, marker = requirement.partition(";")
            if "extra" not in marker:
                todo.append(_dist_name(re.match(r"\s*[A-Za-z0-9][A-Za-z0-9._-]*", spec).group(0).strip()))
    return sorted(set(installed) - allowed)


def run_route(artifact_dir: str | Path, route_dir: str | Path) -> dict[str, Any]:
    """Every frame of the route through a fresh Navigator; controls, outputs and fallbacks per frame."""
    from seqdeepipc.runtime.artifact import load_artifact
    from seqdeepipc.runtime.navigator import Navigator
    from seqdeepipc.runtime.recording import RecordedRoute, recorded_frame_rate
    from seqdeepipc.runtime.replay import replay

    torch.set_num_threads(1)  # the same reduction order in both runs
    art = load_artifact(artifact_dir)
    route = RecordedRoute.load(route_dir)
    rate = recorded_frame_rate(route_dir) or float(art.manifest["timing"]["frame_rate_hz"])
    nav = Navigator(art, (route.rp_lats, route.rp_lons))
    frames: list[dict[str, Any]] = []
    for i in range(route.n_frames):
        rgb = route.rgb(i)
        cloud = route.cloud(i, expected_hw=rgb.shape[:2]) if nav.reads_cloud else None
        lat, lon = route.latlon[i]
        u, diag = nav.step(rgb, cloud, (float(lat), float(lon)), None, i / rate)
        frame: dict[str, Any] = {"stem": route.stems[i], "fallback": diag["fallback"]}
        if diag["fallback"] is None:
            frame["control"] = [float(v) for v in u]
            outputs = diag["outputs"]
            if "waypoints" in outputs:
                frame["waypoints"] = outputs["waypoints"].reshape(-1).tolist()
            if "control" in outputs:  # the network's control head, before the PID + blend
                frame["control_head"] = outputs["control"].reshape(-1).tolist()
        frames.append(frame)
    with tempfile.TemporaryDirectory() as tmp:
        summary = replay(art, route_dir, out=tmp, plot=False).summary()
    return {
        "torch": torch.__version__,
        "numpy": np.__version__,
        "artifact": str(art.path),
        "exported_with": art.manifest.get("torch_version"),
        "route": str(route_dir),
        "frames": frames,
        "replay": {"ctrl_mae": summary["ctrl_mae"], "controlled": summary["controlled"]},
        "libraries": libraries(),
    }


def libraries() -> dict[str, str | None]:
    """The versions of PyYAML and OpenCV that read the route's files (None: not imported)."""
    return {
        name: getattr(sys.modules[name], "__version__", "?") if name in sys.modules else None
        for name in ("yaml", "cv2")
    }


def compare(reference: dict[str, Any], got: dict[str, Any], tolerance: float) -> dict[str, Any]:
    """Max abs difference per quantity over the frames, and every mismatch in kind (fallback, length)."""
    problems: list[str] = []
    worst: dict[str, float] = {"control": 0.0, "waypoints": 0.0, "control_head": 0.0}
    ref_frames, frames = reference["frames"], got["frames"]
    if [f["stem"] for f in ref_frames] != [f["stem"] for f in frames]:
        problems.append("the frames differ from the reference's")
    for ref, f in zip(ref_frames, frames):
        if ref["fallback"] != f["fallback"]:
            problems.append(f"frame {f['stem']}: fallback {f['fallback']!r}, reference {ref['fallback']!r}")
            continue
        for name in worst:
            a, b = ref.get(name), f.get(name)
            if a is None and b is None:
                continue
            if a is None or b is None or len(a) != len(b):
                problems.append(f"frame {f['stem']}: {name} present in one run only or of another length")
                continue
            worst[name] = max(worst[name], float(np.max(np.abs(np.asarray(a) - np.asarray(b)))))
    mae_ref, mae = reference["replay"]["ctrl_mae"], got["replay"]["ctrl_mae"]
    mae_diff = abs(mae - mae_ref) if math.isfinite(mae) and math.isfinite(mae_ref) else math.inf
    if not (mae_diff <= tolerance or (math.isnan(mae) and math.isnan(mae_ref))):
        problems.append(f"replay control MAE {mae} vs reference {mae_ref}")
    for name, value in worst.items():
        if not value <= tolerance:
            problems.append(f"{name}: max abs diff {value:.3g} > tolerance {tolerance}")
    controlled = sum(f["fallback"] is None for f in frames)
    if controlled == 0:
        problems.append("no frame was controlled (every frame fell back): nothing was compared")
    return {
        "max_abs_diff": worst,
        "replay_mae_diff": mae_diff,
        "controlled": controlled,
        "problems": problems,
    }


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(f"{__doc__.strip()}\n\n{USAGE}")
        return 0
    positional = [a for a in argv if "=" not in a]
    options = dict(a.split("=", 1) for a in argv if "=" in a)
    command = positional[0] if positional else ""
    known = {"tolerance", "out", "minimal"} if command == "check" else set()
    if command not in ("record", "check") or len(positional) != 4 or set(options) - known:
        raise SystemExit(USAGE)
    if options.get("minimal", "false") not in ("true", "false"):
        raise SystemExit(f"minimal={options['minimal']}: expected true or false\n{USAGE}")
    artifact, route, ref_path = positional[1:]
    result = run_route(artifact, route)
    if command == "record":
        Path(ref_path).parent.mkdir(parents=True, exist_ok=True)
        Path(ref_path).write_text(json.dumps(result) + "\n")
        print(f"reference: {ref_path} (torch {result['torch']}, {_libraries_text(result['libraries'])})")
        return 0
    tolerance = float(options.get("tolerance", TOLERANCE))
    reference = json.loads(Path(ref_path).read_text())
    report = compare(reference, result, tolerance)
    leaked = imported_training_modules()
    if leaked:
        report["problems"].append(f"training-stack modules imported: {leaked}")
    installed, extra = installed_training_modules(), extra_distributions()
    if options.get("minimal") == "true":
        if installed:
            report["problems"].append(
                f"training-stack modules installed: {installed} (minimal=true: torch, numpy, PyYAML, OpenCV only)"
            )
        if extra:
            report["problems"].append(
                f"distributions outside the robot's install: {extra} (minimal=true: torch, numpy, PyYAML, "
                "OpenCV, what they require and this package only)"
            )
    report.update(
        torch=result["torch"],
        reference_torch=reference["torch"],
        exported_with=result["exported_with"],
        libraries=result["libraries"],
        tolerance=tolerance,
        training_modules_imported=leaked,
        training_modules_installed=installed,
        extra_distributions=extra,
        passed=not report["problems"],
    )
    if "out" in options:
        Path(options["out"]).write_text(json.dumps(report, indent=2) + "\n")
    diffs = ", ".join(f"{k} {v:.2e}" for k, v in report["max_abs_diff"].items())
    print(
        f"runtime check, torch {report['torch']} against torch {report['reference_torch']} "
        f"(artifact exported with {report['exported_with']}): {report['controlled']} controlled frames, "
        f"max abs diff {diffs}, replay MAE diff {report['replay_mae_diff']:.2e} (tolerance {tolerance}); "
        f"{_libraries_text(report['libraries'])}; training-stack modules imported: {leaked or 'none'}, "
        f"installed: {installed or 'none'}; other distributions: {extra or 'none'}"
    )
    for problem in report["problems"]:
        print(f"FAILED: {problem}", file=sys.stderr)
    return 0 if report["passed"] else 1


def _libraries_text(libs: dict[str, str | None]) -> str:
    return f"PyYAML {libs.get('yaml')}, OpenCV {libs.get('cv2')}"


if __name__ == "__main__":
    sys.exit(main())

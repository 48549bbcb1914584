"""Prove the onboard runtime on a robot-like install: torch + numpy + this package, nothing else.

``make runtime-check [TORCH=2.13.0]`` drives it (see docs/deploy.md)::

    python -m seqdeepipc.runtime.selfcheck prepare OUT               # project venv: a tiny route + a fresh net file
    python -m seqdeepipc.runtime.selfcheck record ARTIFACT ROUTE REF.json   # project venv: the reference run
    python -m seqdeepipc.runtime.selfcheck check ARTIFACT ROUTE REF.json [tolerance=1e-4] [out=RESULT.json]

``record`` and ``check`` run the same loop: every recorded frame of ``ROUTE`` through
:class:`Navigator.step` (the replay's inputs), keeping the control and the network's outputs per frame,
then :func:`.replay.replay` once (no plot) for its control MAE. ``check`` compares with the reference
(max abs difference per quantity <= ``tolerance``; fallbacks identical) and fails when a module of the
training stack was imported. ``prepare`` alone needs the training stack (synthetic writer, nets).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Sequence

import numpy as np
import torch

TRAINING_STACK = (
    "lightning",
    "pytorch_lightning",
    "hydra",
    "omegaconf",
    "mlflow",
    "cv2",
    "torchvision",
    "yaml",
    "matplotlib",
    "torchmetrics",
)
TOLERANCE = 1e-4  # float32 kernels of two torch releases on one CPU; the PID integrates the difference
USAGE = (
    "usage: python -m seqdeepipc.runtime.selfcheck prepare OUT\n"
    "       python -m seqdeepipc.runtime.selfcheck record ARTIFACT ROUTE_DIR REF.json\n"
    "       python -m seqdeepipc.runtime.selfcheck check ARTIFACT ROUTE_DIR REF.json "
    "[tolerance=T] [out=RESULT.json]"
)
# prepare: one test route of the synthetic world and Seq-DeepIPC at a small input size
PREPARE = {"seed": 0, "frames": 40, "size": (64, 32), "input_size": (32, 64)}


def imported_training_modules() -> List[str]:
    """Top-level training-stack modules in ``sys.modules`` now."""
    roots = {name.split(".")[0] for name in list(sys.modules)}
    return sorted(roots & set(TRAINING_STACK))


def run_route(artifact_dir: str | Path, route_dir: str | Path) -> Dict[str, Any]:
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
    frames: List[Dict[str, Any]] = []
    for i in range(route.n_frames):
        rgb = route.rgb(i)
        cloud = route.cloud(i, expected_hw=rgb.shape[:2]) if nav.reads_cloud else None
        lat, lon = route.latlon[i]
        u, diag = nav.step(rgb, cloud, (float(lat), float(lon)), None, i / rate)
        frame: Dict[str, Any] = {"stem": route.stems[i], "fallback": diag["fallback"]}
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
        "readers": readers(),
    }


def readers() -> Dict[str, str]:
    """Which YAML and PNG readers this install uses (the library, or the runtime's own); imports nothing."""
    from importlib.util import find_spec

    return {
        name: module if find_spec(module) is not None else "seqdeepipc.runtime"
        for name, module in (("yaml", "yaml"), ("png", "cv2"))
    }


def compare(reference: Dict[str, Any], got: Dict[str, Any], tolerance: float) -> Dict[str, Any]:
    """Max abs difference per quantity over the frames, and every mismatch in kind (fallback, length)."""
    problems: List[str] = []
    worst: Dict[str, float] = {"control": 0.0, "waypoints": 0.0, "control_head": 0.0}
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


def prepare(out: str | Path) -> Dict[str, Path]:
    """A tiny test route (synthetic, 40 frames of 64 x 32) and a freshly built net file (training stack)."""
    import warnings

    from seqdeepipc.data.synthetic import generate
    from seqdeepipc.nets import build_net, proposed_model
    from seqdeepipc.nets.checkpoints import save_net

    out = Path(out)
    data = out / "data"
    if not (data / "dataset.yml").is_file():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            generate(data, routes=(0, 0, 1), frames=PREPARE["frames"], size=PREPARE["size"], seed=0,
                     workers=1, progress=False)  # fmt: skip
    torch.manual_seed(PREPARE["seed"])
    h, w = PREPARE["input_size"]
    net = build_net(proposed_model(), bev_rows=h, bev_cols=w).eval()  # a BEV net: its grid = the input
    net_file = save_net(net, out / "net.pt")
    route = next((data / "test_routes").iterdir())
    return {"net_file": net_file, "route": route, "data": data}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(f"{__doc__.strip()}\n\n{USAGE}")
        return 0
    positional = [a for a in argv if "=" not in a]
    options = dict(a.split("=", 1) for a in argv if "=" in a)
    command = positional[0] if positional else ""
    if command == "prepare" and len(positional) == 2 and not options:
        paths = prepare(positional[1])
        print(json.dumps({k: str(v) for k, v in paths.items()}))
        return 0
    if command not in ("record", "check") or len(positional) != 4 or set(options) - {"tolerance", "out"}:
        raise SystemExit(USAGE)
    artifact, route, ref_path = positional[1:]
    result = run_route(artifact, route)
    if command == "record":
        Path(ref_path).parent.mkdir(parents=True, exist_ok=True)
        Path(ref_path).write_text(json.dumps(result) + "\n")
        print(f"reference: {ref_path} (torch {result['torch']}, readers {result['readers']})")
        return 0
    tolerance = float(options.get("tolerance", TOLERANCE))
    reference = json.loads(Path(ref_path).read_text())
    report = compare(reference, result, tolerance)
    leaked = imported_training_modules()
    if leaked:
        report["problems"].append(f"training-stack modules imported: {leaked}")
    report.update(
        torch=result["torch"],
        reference_torch=reference["torch"],
        exported_with=result["exported_with"],
        readers=result["readers"],
        tolerance=tolerance,
        training_modules_imported=leaked,
        passed=not report["problems"],
    )
    if "out" in options:
        Path(options["out"]).write_text(json.dumps(report, indent=2) + "\n")
    diffs = ", ".join(f"{k} {v:.2e}" for k, v in report["max_abs_diff"].items())
    print(
        f"runtime check, torch {report['torch']} against torch {report['reference_torch']} "
        f"(artifact exported with {report['exported_with']}): {report['controlled']} controlled frames, "
        f"max abs diff {diffs}, replay MAE diff {report['replay_mae_diff']:.2e} (tolerance {tolerance}); "
        f"readers {report['readers']}; training-stack modules imported: {leaked or 'none'}"
    )
    for problem in report["problems"]:
        print(f"FAILED: {problem}", file=sys.stderr)
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())

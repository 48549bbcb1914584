"""What a bug report needs: versions, CUDA, threads, the git commit, where configs, runs and data live.

    python -m seqdeepipc.info              # readable
    python -m seqdeepipc.info json=true    # the same, as JSON

Package versions come from installed metadata, so lightning and mlflow are never imported (the command
stays fast; hydra reads the command line); torch is imported for the CUDA facts. The MLflow store and data root are the
defaults the configs resolve to (conf/paths/default.yaml, conf/logger/mlflow.yaml,
conf/data/synthetic.yaml): root = $SEQDEEPIPC_ROOT, else the current working directory.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from seqdeepipc.config import CONF_DIR, default_root_dir, hydra_main

# (label, importable module, distribution names that provide it, first match wins)
PACKAGES = (
    ("torch", "torch", ("torch",)),
    ("torchvision", "torchvision", ("torchvision",)),
    ("lightning", "lightning", ("lightning",)),
    ("hydra-core", "hydra", ("hydra-core",)),
    ("omegaconf", "omegaconf", ("omegaconf",)),
    ("mlflow", "mlflow", ("mlflow", "mlflow-skinny")),
    ("torchmetrics", "torchmetrics", ("torchmetrics",)),
    ("opencv", "cv2", ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless",
                       "opencv-contrib-python")),
    ("numpy", "numpy", ("numpy",)),
)  # fmt: skip
NOT_INSTALLED = "not installed"
UNKNOWN = "unknown"
ENV_VARS = ("SEQDEEPIPC_ROOT", "SEQDEEPIPC_PARENT_RUN_ID", "CUDA_VISIBLE_DEVICES", "MLFLOW_TRACKING_URI")


def package_version(module: str, distributions: tuple[str, ...]) -> str:
    """The installed version of a package, ``"not installed"`` when its module cannot be found."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        return NOT_INSTALLED
    for dist in distributions:
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return f"{UNKNOWN} (module {module} found, no package metadata)"


def package_versions() -> dict[str, str]:
    return {label: package_version(module, dists) for label, module, dists in PACKAGES}


def cuda_info() -> dict:
    """CUDA/cuDNN as torch sees them (torch is imported: that is where these facts live)."""
    if importlib.util.find_spec("torch") is None:
        return {"available": False, "note": "torch not installed"}
    import torch

    info: dict = {
        "available": torch.cuda.is_available(),
        "torch_cuda_version": torch.version.cuda,
        "cudnn_version": torch.backends.cudnn.version() if torch.backends.cudnn.is_available() else None,
        "devices": [],
    }
    if info["available"]:
        for i in range(torch.cuda.device_count()):
            props = torch.cuda.get_device_properties(i)
            info["devices"].append(
                {
                    "index": i,
                    "name": props.name,
                    "memory_gib": round(props.total_memory / 2**30, 2),
                    "capability": f"{props.major}.{props.minor}",
                }
            )
    return info


def cpu_info() -> dict:
    info = {"cpu_count": os.cpu_count()}
    if hasattr(os, "sched_getaffinity"):
        info["usable_cpus"] = len(os.sched_getaffinity(0))
    if importlib.util.find_spec("torch") is not None:
        import torch

        info["torch_threads"] = torch.get_num_threads()
        info["torch_interop_threads"] = torch.get_num_interop_threads()
    return info


def git_state(path: Path) -> dict[str, str | bool]:
    """Commit and dirtiness (tracked files only) of the checkout holding ``path``; "unknown" outside one."""

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", str(path), *args], capture_output=True, text=True, timeout=10, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if not commit:
        return {"commit": UNKNOWN, "dirty": UNKNOWN}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": UNKNOWN if status is None else bool(status)}


def locations() -> dict[str, str | bool]:
    root = default_root_dir()
    log_dir = root / "logs"
    return {
        "config_dir": str(CONF_DIR),
        "config_dir_exists": CONF_DIR.is_dir(),
        "root_dir": str(root),
        "mlflow_tracking_uri": f"sqlite:///{log_dir}/mlflow/mlflow.db",  # conf/logger/mlflow.yaml
        "mlflow_artifact_location": str(log_dir / "mlflow" / "artifacts"),
        "data_root": str(root / "data" / "synthetic"),  # conf/data/synthetic.yaml, the default data
    }


def collect() -> dict:
    """Everything the command prints, as one JSON-ready dict."""
    from seqdeepipc import __version__

    return {
        "seqdeepipc": __version__,
        "python": {"version": platform.python_version(), "implementation": platform.python_implementation(),
                   "executable": sys.executable},
        "platform": {"system": platform.platform(), "machine": platform.machine()},
        "packages": package_versions(),
        "cuda": cuda_info(),
        "cpu": cpu_info(),
        "git": git_state(CONF_DIR.parent),
        "paths": locations(),
        "env": {name: os.environ.get(name) for name in ENV_VARS},
    }  # fmt: skip


def render(info: dict) -> str:
    """The readable form: one section per key, ``name: value`` lines."""
    lines = [f"seqdeepipc {info['seqdeepipc']}"]
    for section, body in info.items():
        if section == "seqdeepipc":
            continue
        lines.append(f"\n[{section}]")
        width = max((len(k) for k in body), default=0)
        for key, value in body.items():
            if key == "devices":
                lines.append(f"  {key:<{width}} : {len(value)}")
                for d in value:
                    lines.append(
                        f"    cuda:{d['index']} {d['name']} {d['memory_gib']} GiB (sm {d['capability']})"
                    )
            else:
                lines.append(f"  {key:<{width}} : {'unset' if value is None else value}")
    return "\n".join(lines)


@dataclass
class InfoConfig:
    json: bool = False  # print the same facts as JSON


@hydra_main("info", schema=InfoConfig)
def main(cfg: InfoConfig) -> None:
    info = collect()
    try:
        print(json.dumps(info, indent=2) if cfg.json else render(info))
    except BrokenPipeError:  # `... | head` closed the pipe: not an error of ours
        sys.stderr.close()


if __name__ == "__main__":
    main()

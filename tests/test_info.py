"""`python -m seqdeepipc.info`: runs, names every fact a bug report needs, JSON parses, stays light."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import yaml

from seqdeepipc import info
from seqdeepipc.config import CONF_DIR

SECTIONS = {"seqdeepipc", "python", "platform", "packages", "cuda", "cpu", "git", "paths", "env"}
PACKAGES = {"torch", "torchvision", "lightning", "hydra-core", "omegaconf", "mlflow", "torchmetrics",
            "opencv", "numpy"}  # fmt: skip


def run_info(*args: str, cwd, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k != "SEQDEEPIPC_ROOT"} | env
    return subprocess.run(
        [sys.executable, "-m", "seqdeepipc.info", *args], cwd=cwd, env=environment,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


@pytest.fixture(scope="module")
def as_json(tmp_path_factory):
    """One json=true run from a folder outside the checkout with SEQDEEPIPC_ROOT unset."""
    cwd = tmp_path_factory.mktemp("cwd")
    done = run_info("json=true", cwd=cwd)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), cwd


def test_json_holds_every_section_and_package(as_json):
    data, _ = as_json
    assert set(data) == SECTIONS
    assert set(data["packages"]) == PACKAGES
    assert data["packages"]["numpy"] == __import__("numpy").__version__
    assert {"available", "torch_cuda_version", "cudnn_version", "devices"} <= set(data["cuda"])
    assert len(data["cuda"]["devices"]) == (
        __import__("torch").cuda.device_count() if data["cuda"]["available"] else 0
    )
    assert data["cpu"]["cpu_count"] == os.cpu_count() and data["cpu"]["torch_threads"] >= 1
    assert set(data["git"]) == {"commit", "dirty"}
    assert data["python"]["version"] == ".".join(map(str, sys.version_info[:3]))


def test_paths_default_to_the_working_directory(as_json):
    data, cwd = as_json
    root = cwd.resolve()
    assert data["paths"]["config_dir"] == str(CONF_DIR)
    assert data["paths"]["mlflow_tracking_uri"] == f"sqlite:///{root}/logs/mlflow/mlflow.db"
    assert data["paths"]["data_root"] == str(root / "data" / "synthetic")
    assert data["env"]["SEQDEEPIPC_ROOT"] is None


def test_readable_output_and_root_from_the_environment(tmp_path):
    done = run_info(cwd=tmp_path, SEQDEEPIPC_ROOT=str(tmp_path / "proj"))
    assert done.returncode == 0, done.stderr
    for key in (
        "[packages]",
        "torch",
        "hydra-core",
        "[cuda]",
        "available",
        "cudnn_version",
        "[cpu]",
        "torch_threads",
        "[git]",
        "commit",
        "dirty",
        "config_dir",
        "mlflow_tracking_uri",
        "data_root",
    ):
        assert key in done.stdout  # fmt: skip
    assert f"sqlite:///{tmp_path / 'proj'}/logs/mlflow/mlflow.db" in done.stdout
    assert f"data_root                : {tmp_path / 'proj' / 'data' / 'synthetic'}" in done.stdout


def test_heavy_frameworks_are_not_imported(tmp_path):
    """Lightning and MLflow stay out (hydra reads the command line, as in every command)."""
    code = (
        "import sys, io, contextlib; from seqdeepipc import info\n"
        "with contextlib.redirect_stdout(io.StringIO()): info.main(info.InfoConfig(json=True))\n"
        "print(sorted(m for m in ('lightning', 'mlflow', 'pytorch_lightning') if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_versions_and_git_outside_a_checkout(tmp_path):
    assert info.package_version("no_such_module_for_info_test", ("no-such-dist",)) == "not installed"
    assert info.package_version("seqdeepipc", ("no-such-dist",)).startswith(
        "unknown (module seqdeepipc found"
    )
    assert info.package_version("numpy", ("no-such-dist", "numpy")) == __import__("numpy").__version__
    assert info.git_state(tmp_path) == {"commit": "unknown", "dirty": "unknown"}


def test_defaults_match_the_configs():
    """info hard-codes what the configs resolve to; these are the templates it mirrors."""
    paths = yaml.safe_load((CONF_DIR / "paths" / "default.yaml").read_text())
    logger = yaml.safe_load((CONF_DIR / "logger" / "mlflow.yaml").read_text())
    data = yaml.safe_load((CONF_DIR / "data" / "synthetic.yaml").read_text())
    train = yaml.safe_load((CONF_DIR / "train.yaml").read_text())
    assert paths["root_dir"] == "${oc.env:SEQDEEPIPC_ROOT,${hydra:runtime.cwd}}"
    assert paths["log_dir"] == "${paths.root_dir}/logs" and paths["data_dir"] == "${paths.root_dir}/data"
    assert logger["tracking_uri"] == "sqlite:///${paths.log_dir}/mlflow/mlflow.db"
    assert logger["artifact_location"] == "${paths.log_dir}/mlflow/artifacts"
    assert data["root"] == "${paths.data_dir}/synthetic" and {"data": "synthetic"} in train["defaults"]

"""The wheel as a user installs it (not editable): it carries the configs, and a smoke training run from an
empty folder writes its logs and MLflow store there, not next to the installed package."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "src" / "seqdeepipc" / "conf"


def run(*cmd, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SEQDEEPIPC_ROOT")}
    return subprocess.run([str(c) for c in cmd], check=True, capture_output=True, text=True, env=env, **kw)


@pytest.mark.slow
def test_wheel_installs_and_trains_from_an_empty_folder(tmp_path, synthetic_root):
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", tmp_path / "dist", REPO)
    (wheel,) = (tmp_path / "dist").glob("seqdeepipc-*.whl")
    shipped = {n for n in zipfile.ZipFile(wheel).namelist() if n.startswith("seqdeepipc/conf/")}
    expected = {f"seqdeepipc/conf/{p.relative_to(CONF).as_posix()}" for p in CONF.rglob("*.yaml")}
    assert len(expected) > 30 and shipped == expected

    # A fresh venv: the training stack comes from this interpreter's site-packages through a .pth line (its
    # own .pth files, the editable install among them, are not read that way); the package only from the wheel.
    venv = tmp_path / "venv"
    run(sys.executable, "-m", "venv", venv)
    python = venv / "bin" / "python"
    venv_site = Path(
        run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip()
    )
    (venv_site / "training_stack.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    run(python, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel)

    work = tmp_path / "empty"
    work.mkdir()
    where = run(python, "-c", "import seqdeepipc.config as c; print(c.CONF_DIR)", cwd=work).stdout.strip()
    assert Path(where) == venv_site / "seqdeepipc" / "conf"

    run(python, "-m", "seqdeepipc.train", "model=seq_deepipc", "seq=1", "profile=smoke", f"data.root={synthetic_root}",
        cwd=work, timeout=600)  # fmt: skip
    (result,) = (work / "logs" / "runs").glob("seq_deepipc-K1-s0-paper/*/result.json")
    metrics = json.loads(result.read_text())["metrics"]
    assert {"test/seg_iou", "test/ctrl_mae"} <= set(metrics)
    assert (work / "logs" / "mlflow" / "mlflow.db").is_file()
    written = {p.name for p in (venv_site / "seqdeepipc").rglob("*")}
    assert not {"logs", "outputs", "mlruns", "mlflow.db", "result.json"} & written

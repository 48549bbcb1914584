"""``python -m <command> --help`` works for every entry point of the package: exit status 0 and a text
that names the command's main options. The entry points are found in the source (a ``__main__.py`` or an
``if __name__ == "__main__":`` block), so a new command is covered with no edit here; they run one
after the other in one interpreter."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
MAIN_BLOCK = re.compile(r"^if __name__ == [\"']__main__[\"']:", re.M)
# What the help of a command must mention (its main options); a command not listed must still print
# some lines and exit 0.
MAIN_OPTIONS = {
    "seqdeepipc.bench": ["models", "seq", "what", "device", "out", "quick", "size"],
    "seqdeepipc.gpu_check": ["device", "models", "tiny", "budget", "out"],
    "seqdeepipc.learning_check": ["models", "jobs", "seq", "trainer"],
    "seqdeepipc.demo": ["training override", "seq=3", "profile=demo"],
    "seqdeepipc.train": ["model", "seq", "seed", "variant", "profile", "data"],
    "seqdeepipc.evaluate": ["ckpt_path", "data"],
    "seqdeepipc.pretrain": ["model", "steps", "data"],
    "seqdeepipc.closed_loop": ["artifact", "routes", "episodes", "policy"],
    "seqdeepipc.compare": ["sweep_dir"],
    "seqdeepipc.export": ["ckpt_path", "format"],
    "seqdeepipc.sweep": ["model", "seq"],  # the training config's help (a sweep is train -m)
    "seqdeepipc.info": ["json"],
    "seqdeepipc.ui_check": ["out", "chromium", "keep", "timeout"],
    "seqdeepipc.data.check": ["root", "stats", "quick", "full", "workers"],
    "seqdeepipc.data.pack": ["root", "size", "workers", "float16", "seq", "check", "training config"],
    "seqdeepipc.synthetic": ["out", "routes", "frames", "size", "realism", "effects", "world"],
    "seqdeepipc.synthetic.preview": ["out", "seed", "frames", "width"],
    "seqdeepipc.synthetic.map_figure": ["out", "seed", "split", "index", "width"],
    "seqdeepipc.data.view": ["root", "route", "split", "seq", "windows", "indices", "ckpt", "size"],
    "seqdeepipc.nets": ["names", "study", "option", "rgb_encoder"],
    "seqdeepipc.nets.convert": ["src", "dst", "layout", "to_authors"],
    "seqdeepipc.study.test_sets": ["sweep_dir", "sets", "seq", "metrics", "reference", "n_perm"],
    "seqdeepipc.study.closed_loop_cells": ["sweep_dir", "redo", "closed-loop override"],
    "seqdeepipc.study.trees_cells": ["sweep_dir", "n_boot", "route-bootstrap"],
    "seqdeepipc.compare.ui_links": ["tracking_uri", "ui", "port", "experiment"],
    "seqdeepipc.study.scene_probe": ["training override", "data.root"],
    "seqdeepipc.study.label_reader": ["view", "coords", "steps", "batch", "training override"],
    "seqdeepipc.runtime.replay": ["ARTIFACT", "ROUTE_DIR", "out="],
    "seqdeepipc.runtime.selfcheck": ["prepare", "record", "check"],
    "seqdeepipc.runtime.portability": ["ARTIFACT_DIR", "PYTHON"],
}


def entry_points() -> list[str]:
    """Every ``python -m`` module of the package: packages with a ``__main__.py``, modules with a main block."""
    found = []
    for path in sorted((SRC / "seqdeepipc").rglob("*.py")):
        if path.name == "__main__.py":
            found.append(".".join(path.parent.relative_to(SRC).parts))
        elif path.name != "__init__.py" and MAIN_BLOCK.search(path.read_text(encoding="utf-8")):
            found.append(".".join(path.with_suffix("").relative_to(SRC).parts))
    return found


# Runs every ``--help`` in ONE fresh interpreter, one after the other, as ``python -m`` would (runpy with
# run_name="__main__"): the shared imports (torch, hydra, lightning) load once instead of once a command.
RUNNER = """
import contextlib, io, json, runpy, sys, warnings
results = {}
for module in sys.argv[1:]:
    out = io.StringIO()
    code = 0
    sys.argv = [module, "--help"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        except SystemExit as exit:
            code = exit.code if isinstance(exit.code, int) else (0 if exit.code is None else 1)
        except BaseException as err:
            import traceback
            traceback.print_exc(file=out)
            code = 1
    try:
        from hydra.core.global_hydra import GlobalHydra
        GlobalHydra.instance().clear()
    except ImportError:
        pass
    results[module] = [code, out.getvalue()]
print("\\n" + json.dumps(results))
"""


@pytest.fixture(scope="module")
def helps() -> dict[str, tuple[int, str]]:
    env = dict(os.environ, PYTHONPATH=str(SRC), HYDRA_FULL_ERROR="1", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER, *entry_points()],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {m: (rc, out) for m, (rc, out) in json.loads(proc.stdout.strip().splitlines()[-1]).items()}


def test_entry_points_are_found():
    modules = entry_points()
    assert {"seqdeepipc.bench", "seqdeepipc.train", "seqdeepipc.closed_loop", "seqdeepipc.nets"} <= set(
        modules
    )
    assert not any(m.endswith(".__main__") for m in modules)


def test_every_command_has_a_help(helps):
    failed = {m: out[-2000:] for m, (rc, out) in helps.items() if rc != 0}
    assert not failed, f"--help exited non-zero: {failed}"
    for module, (_, out) in helps.items():
        assert len(out.strip().splitlines()) >= 3, f"{module} --help says too little:\n{out}"
        missing = [o for o in MAIN_OPTIONS.get(module, []) if o not in out]
        assert not missing, f"{module} --help does not mention {missing}:\n{out}"
        assert "Traceback" not in out, f"{module} --help:\n{out}"

"""``seqdeepipc``: the package's commands in one place (the console script of pyproject's
``[project.scripts]``).

    seqdeepipc                      # the commands and what each does
    seqdeepipc <command> [args...]  # the same as python -m seqdeepipc.<command> [args...], in this process

Every command takes ``key=value`` arguments over its Hydra config (``seqdeepipc <command> --help`` lists
its keys and their defaults; a typed one for the commands without config groups); the onboard runtime's
torch-only tools (``runtime.*``) keep their own small parser. The list below is checked against the package's entry points by tests/test_cli.py.
"""

from __future__ import annotations

import importlib.util
import runpy
import sys
from collections.abc import Sequence

# command (python -m seqdeepipc.<command>) -> what it does, in the order a study uses them
COMMANDS = {
    "synthetic": "write the synthetic dataset (make data)",
    "synthetic.preview": "one synthetic frame, clean and with each sensor-realism effect (a PNG)",
    "synthetic.map_figure": "what a synthetic route is made of: its top-down map and a sidestep view",
    "data.check": "validate a dataset root and report every problem at once",
    "data.pack": "pack a dataset into the training cache ahead of training",
    "data.view": "draw what the loader feeds a network, window by window, with a checkpoint's predictions",
    "nets": "list the registered models (names=true: comma-separated, for the Makefile)",
    "nets.convert": "convert an authors' state dict into a seqdeepipc net file, or back",
    "pretrain": "pretrain a model's RGB encoder on the training frames (segmentation and depth)",
    "train": "train and test one configuration (model=, seq=, seed=, variant=, profile=)",
    "evaluate": "test a checkpoint on a dataset's test routes",
    "sweep": "train a grid (train -m), then the comparison tables; resume= a sweep folder (make sweep)",
    "compare": "the comparison tables of a sweep or of MLflow runs",
    "compare.ui_links": "print the MLflow UI's direct links (make ui)",
    "learning_check": "every model beside trivial baselines and no-camera trees (make learn)",
    "demo": "the main job: train Seq-DeepIPC K=3 quickly, test, compare, export (make demo)",
    "study.test_sets": "test a sweep's cells on other test sets and compare K on each",
    "study.closed_loop_cells": "the closed-loop score of every finished cell of a sweep",
    "study.trees_cells": "the no-camera trees as rows of a sweep, and each camera cell's gain over them",
    "study.scene_probe": "no-camera trees with and without the scene's truth",
    "study.label_reader": "what a net reading a perfect segmentation learns to drive at a budget",
    "closed_loop": "walk an exported policy through the synthetic world and score it",
    "export": "TorchScript (+ ONNX) artifact of a checkpoint for the robot",
    "export.selfcheck": "make runtime-check's inputs: a synthetic route and a fresh net file",
    "runtime.replay": "run an artifact over a recorded route through the onboard runtime",
    "runtime.selfcheck": "record / check the onboard runtime's outputs on a route (make runtime-check)",
    "runtime.portability": "check an exported artifact in other Python environments",
    "bench": "speed benchmarks of every model and K (make bench)",
    "gpu_check": "the prepared GPU check: first step, throughput, training, export, benchmarks (make gpu-check)",
    "ui_check": "headless Chromium opens the MLflow UI links; screenshots (make ui-check)",
    "info": "what a bug report needs: versions, CUDA, threads, git commit, paths",
}
PROG = "seqdeepipc"


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [
        f"usage: {PROG} <command> [key=value ...]   (= python -m seqdeepipc.<command> ...)",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {purpose}" for name, purpose in COMMANDS.items()]
    lines += ["", f"{PROG} <command> --help lists a command's keys and their defaults."]
    return "\n".join(lines)


def run(command: str, argv: Sequence[str] = ()) -> int:
    """``python -m seqdeepipc.<command> <argv>`` in this process; returns its exit status (0 when it ends
    without one). ``sys.argv`` is put back, and Hydra's global state cleared before and after."""
    from hydra.core.global_hydra import GlobalHydra

    module = f"seqdeepipc.{command}"
    saved = sys.argv
    sys.argv = [module, *argv]
    GlobalHydra.instance().clear()
    try:
        # the file, run as __main__ (as python -m does): by path, so that no import hook (pytest's takes
        # modules named test_*) stands between
        runpy.run_path(_source(module), run_name="__main__")
        return 0
    except SystemExit as done:
        code = done.code
        if code is None or isinstance(code, int):
            return code or 0
        print(code, file=sys.stderr)  # SystemExit("message"): Python prints it and exits with 1
        return 1
    finally:
        sys.argv = saved
        GlobalHydra.instance().clear()


def _source(module: str) -> str:
    """The file ``python -m <module>`` runs: the module's, or its package's ``__main__.py``."""
    spec = importlib.util.find_spec(module)
    if spec is not None and spec.submodule_search_locations:
        spec = importlib.util.find_spec(f"{module}.__main__")
    if spec is None or not spec.origin:
        raise ModuleNotFoundError(f"no module {module}")
    return spec.origin


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        try:
            print(usage())
        except BrokenPipeError:  # `seqdeepipc | head` closed the pipe: not an error of ours
            sys.stderr.close()
        return 0
    command, rest = args[0], args[1:]
    if command not in COMMANDS:
        print(f"{PROG}: error: no command {command!r}; `{PROG}` lists them", file=sys.stderr)
        return 2
    return run(command, rest)

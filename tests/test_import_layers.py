"""Imports run one way: pyproject.toml's import contracts hold, and docs/design.md documents exactly them.

The contracts (``[tool.importlinter]``; ``make lint`` runs ``lint-imports``): the layers commands ->
services -> core -> base -> errors, runtime importing navigation and errors only, and no cycles between
the package's top-level modules. docs/design.md's "Dependencies" section lists the layers in a marked
block; the tests here keep that block and the contracts equal, and show the layer contract refusing an
uphill import hidden in a function body.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")
pytest.importorskip("importlinter", reason="import-linter is a dev dependency (pip install -e '.[dev]')")

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "seqdeepipc"
DESIGN = ROOT / "docs" / "design.md"
MARKER = "<!-- import-layers:"
RUNTIME_LINE = "runtime imports only"
LINT = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"


def contracts() -> dict[str, dict]:
    """The import contracts of pyproject.toml, by id."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert config["root_package"] == "seqdeepipc"
    return {c["id"]: c for c in config["contracts"]}


def contract_layers() -> list[set[str]]:
    """The layer contract's layers, top first, each as its set of top-level module names."""
    layers = contracts()["layers"]
    assert layers["containers"] == ["seqdeepipc"]
    return [{name.strip() for name in re.split(r"[:|]", layer)} for layer in layers["layers"]]


def doc_block(text: str) -> list[tuple[str, set[str]]]:
    """The ``name: module module ...`` lines of the fenced block after docs/design.md's marker."""
    assert text.count(MARKER) == 1, f"docs/design.md must hold one {MARKER} ... --> marker"
    after = text.split(MARKER, 1)[1].split("\n", 1)[1]
    fence = re.match(r"```\w*\n(.*?)\n```", after, re.S)
    assert fence, "the marker must be followed by a fenced block"
    lines = []
    for line in fence.group(1).splitlines():
        name, sep, modules = line.partition(":")
        assert sep, f"docs/design.md layers block: {line!r} is not 'name: modules'"
        lines.append((name.strip(), set(modules.split())))
    return lines


def top_level_modules() -> set[str]:
    """Every top-level module and subpackage of the package, as the tree holds them."""
    names = {p.stem for p in SRC.glob("*.py") if not p.name.startswith("__")}
    return names | {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}


def lint(cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", LINT, "--no-cache", "--no-logo"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_import_contracts_hold():
    done = lint(ROOT)
    assert done.returncode == 0, f"lint-imports failed:\n{done.stdout}\n{done.stderr}"
    assert "0 broken" in done.stdout


def test_design_doc_lists_the_contract_layers():
    block = doc_block(DESIGN.read_text())
    layers = [modules for name, modules in block if name != RUNTIME_LINE]
    assert [name for name, _ in block if name != RUNTIME_LINE] == [
        "commands",
        "services",
        "core",
        "base",
        "errors",
    ]
    assert layers == contract_layers(), (
        "docs/design.md's layers block and pyproject.toml's layer contract differ: "
        f"{layers} != {contract_layers()}"
    )


def test_every_top_level_module_sits_in_one_layer():
    layers = contract_layers()
    assert contracts()["layers"].get("exhaustive") is True
    placed = [name for layer in layers for name in layer]
    assert len(placed) == len(set(placed)), "a module is in two layers"
    assert set(placed) == top_level_modules(), (
        f"not in a layer: {sorted(top_level_modules() - set(placed))}; "
        f"in a layer, not in the tree: {sorted(set(placed) - top_level_modules())}"
    )


def test_runtime_may_import_only_what_the_doc_says():
    allowed = dict(doc_block(DESIGN.read_text()))[RUNTIME_LINE]
    assert allowed == {"navigation", "errors"}
    runtime = contracts()["runtime"]
    assert runtime["source_modules"] == ["seqdeepipc.runtime"]
    forbidden = set(runtime["forbidden_modules"])
    assert forbidden == {f"seqdeepipc.{m}" for m in top_level_modules() - {"runtime"} - allowed}
    assert "seqdeepipc.export" in forbidden  # export depends on runtime, not the reverse
    # the one exception left (docs/design.md names it): selfcheck's prepare step, nothing else
    ignored = runtime.get("ignore_imports", []) + runtime.get("ignored_imports", [])
    assert all(line.startswith("seqdeepipc.runtime.selfcheck -> ") for line in ignored)


def test_an_uphill_import_in_a_function_body_breaks_the_layers(tmp_path):
    shutil.copytree(SRC, tmp_path / "seqdeepipc", ignore=shutil.ignore_patterns("__pycache__", "conf"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    blocks = tmp_path / "seqdeepipc" / "nets" / "blocks.py"
    blocks.write_text(blocks.read_text() + "\n\ndef _uphill():\n    from seqdeepipc.training import losses\n")
    done = lint(tmp_path, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path)})
    assert done.returncode != 0
    assert "seqdeepipc.nets is not allowed to import seqdeepipc.training" in done.stdout
    assert "seqdeepipc.nets.blocks -> seqdeepipc.training.losses" in done.stdout

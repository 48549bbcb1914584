"""README's "Layout" section equals the package tree: every top-level module and subpackage of
src/seqdeepipc is listed, nothing listed is missing, and each file a line names exists where it says."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "seqdeepipc"
NAME = re.compile(r"[\w.]+(?:\.py|/)")


def layout_block(readme: str) -> list[str]:
    """The lines of the fenced block under ``## Layout``."""
    section = readme.split("\n## Layout\n", 1)[1]
    return section.split("```", 2)[1].splitlines()[1:]  # the first line is the fence's language tag


def listed(lines: list[str], root: str = "src/seqdeepipc/") -> dict[str, list[str]]:
    """Entries under ``root`` -> the file names its description mentions (``a.py``, ``b/``).

    A line is ``  <names>  <description>``: the names are the tokens before the first run of two spaces.
    """
    entries: dict[str, list[str]] = {}
    inside = False
    for line in lines:
        if not line.startswith(" "):
            inside = line.strip() == root
            continue
        if inside:
            names, _, description = line.strip().partition("  ")
            for name in names.split():
                entries[name] = NAME.findall(description) if name.endswith("/") else []
    return entries


def tree() -> set[str]:
    return {
        p.name + ("/" if p.is_dir() else "")
        for p in SRC.iterdir()
        if not p.name.startswith(("__", ".")) and (p.is_dir() or p.suffix == ".py")
    }


def test_layout_lists_exactly_the_package_tree():
    entries = listed(layout_block((REPO / "README.md").read_text()))
    assert set(entries) == tree(), (
        f"README layout: missing {sorted(tree() - set(entries))}, not in the tree {sorted(set(entries) - tree())}"
    )
    for folder, files in entries.items():
        missing = [f for f in files if not (SRC / folder / f.rstrip("/")).exists()]
        assert not missing, f"README layout: {folder} names {missing}, which {folder} does not hold"


def test_the_layout_parser_reads_names_and_descriptions():
    lines = [
        "src/seqdeepipc/",
        "  a.py b.py      entry points",
        "  nets/   blocks.py, sub/ and more",
        "tests/",
    ]
    assert listed(lines) == {"a.py": [], "b.py": [], "nets/": ["blocks.py", "sub/"]}

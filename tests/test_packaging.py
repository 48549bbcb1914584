"""Dependency ranges: pyproject.toml holds ranges, constraints/ the two tested ends of them.

One fact lives in two places: the lower bounds in pyproject.toml are the pins in constraints/oldest.txt
(the set `make test-oldest` runs the suite against), and constraints/tested.txt (what `make install`
and CI install) must lie inside the ranges.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")

ROOT = Path(__file__).resolve().parents[1]
# The extras `make test-oldest` installs ('.[dev]', which holds onnx's packages too): their bounds are tested
OLDEST_EXTRAS = ("dev", "onnx")


def read_pins(path: Path) -> dict[str, Version]:
    """``name==version`` lines of a pip constraints file (comments and blank lines skipped)."""
    pins: dict[str, Version] = {}
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        specs = list(req.specifier)
        if len(specs) != 1 or specs[0].operator != "==" or "*" in specs[0].version:
            raise ValueError(f"{path}:{number}: expected one exact pin 'name==version', got {line!r}")
        name = canonicalize_name(req.name)
        if name in pins:
            raise ValueError(f"{path}:{number}: {req.name} is pinned twice")
        pins[name] = Version(specs[0].version)
    return pins


def declared(extras: tuple[str, ...] | None = None) -> dict[str, list[Requirement]]:
    """The direct dependencies of pyproject.toml (core and the given extras, default all), by canonical name."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lines = list(project["dependencies"])
    for name, extra in project.get("optional-dependencies", {}).items():
        if extras is None or name in extras:
            lines.extend(extra)
    reqs: dict[str, list[Requirement]] = {}
    for line in lines:
        req = Requirement(line)
        reqs.setdefault(canonicalize_name(req.name), []).append(req)
    return reqs


def lower_bound(req: Requirement) -> Version | None:
    bounds = [Version(s.version) for s in req.specifier if s.operator in (">=", ">")]
    return max(bounds) if bounds else None


def test_core_dependencies_are_ranges_not_pins():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = [Requirement(line) for line in project["dependencies"]]
    assert {canonicalize_name(r.name) for r in core} >= {"torch", "torchvision", "lightning", "mlflow"}
    pinned = [str(r) for r in core if any(s.operator in ("==", "===") for s in r.specifier)]
    assert pinned == []


def test_every_dependency_has_a_lower_bound():
    missing = [str(r) for reqs in declared().values() for r in reqs if lower_bound(r) is None]
    assert missing == []


def test_lower_bounds_are_the_oldest_tested_pins():
    oldest = read_pins(ROOT / "constraints" / "oldest.txt")
    reqs = declared(OLDEST_EXTRAS)
    assert sorted(oldest) == sorted(reqs), (
        f"constraints/oldest.txt must pin the core and {'/'.join(OLDEST_EXTRAS)} dependencies, only those"
    )
    for name, group in reqs.items():
        for req in group:  # a package listed in two extras has the same bound in both
            assert lower_bound(req) == oldest[name], f"{req}: lower bound is not oldest.txt's {oldest[name]}"
            assert req.specifier.contains(oldest[name], prereleases=True), f"{req} excludes {oldest[name]}"


def test_the_installed_set_lies_inside_the_ranges():
    tested = read_pins(ROOT / "constraints" / "tested.txt")
    reqs = declared()
    assert {"torch", "torchvision"} <= set(tested)
    for name, version in tested.items():
        assert name in reqs, f"constraints/tested.txt pins {name}, which pyproject.toml does not declare"
        for req in reqs[name]:
            assert req.specifier.contains(version, prereleases=True), f"{req} excludes tested {version}"


def test_read_pins_names_the_file_and_line_of_a_range(tmp_path):
    bad = tmp_path / "c.txt"
    bad.write_text("# header\ntorch==2.5.1\nnumpy>=1.24\n")
    with pytest.raises(
        ValueError, match=r"c\.txt:3: expected one exact pin 'name==version', got 'numpy>=1.24'"
    ):
        read_pins(bad)
    bad.write_text("torch==2.5.1  # comment\nTorch==2.6\n")
    with pytest.raises(ValueError, match=r"c\.txt:2: Torch is pinned twice"):
        read_pins(bad)
    good = tmp_path / "ok.txt"
    good.write_text("Hydra_Core==1.3.2\n\ntorch==2.5.1  # why\n")
    assert read_pins(good) == {"hydra-core": Version("1.3.2"), "torch": Version("2.5.1")}

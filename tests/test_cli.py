"""The one command style: the ``seqdeepipc`` console script lists every command and runs it in-process;
the typed configs of :func:`seqdeepipc.config.hydra_main` (``schema=``) refuse a wrong key or type at
compose, in one line; the one size reader; no argparse outside the runtime."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from seqdeepipc import cli
from seqdeepipc.config import (
    bracket_values,
    command_argv,
    compose_app,
    parse_size,
    pass_through,
    schema_lists,
    store_schema,
)
from seqdeepipc.errors import InputError
from seqdeepipc.nets.registry import list_models
from test_cli_help import entry_points

ROOT = Path(__file__).resolve().parents[1]


def test_the_console_script_is_declared():
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"seqdeepipc": "seqdeepipc.cli:main"}


def test_the_list_holds_every_command_once():
    assert sorted(f"seqdeepipc.{name}" for name in cli.COMMANDS) == sorted(entry_points())
    assert all(purpose and not purpose.endswith(".") for purpose in cli.COMMANDS.values())


def test_no_arguments_print_the_commands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for name, purpose in cli.COMMANDS.items():
        assert re.search(rf"^  {re.escape(name)} +{re.escape(purpose)}$", out, re.M), name


def test_an_unknown_command_is_one_line_and_status_2(capsys):
    assert cli.main(["no_such_command", "x=1"]) == 2
    assert (
        capsys.readouterr().err
        == "seqdeepipc: error: no command 'no_such_command'; `seqdeepipc` lists them\n"
    )


def test_a_command_runs_in_process_with_its_arguments(capsys):
    saved = list(sys.argv)
    assert cli.main(["nets", "names=true", "study=true"]) == 0
    assert capsys.readouterr().out.strip() == ",".join(list_models(study_only=True))
    assert sys.argv == saved
    assert cli.main(["nets", "names=maybe"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("seqdeepipc.nets: error: ") and "names=maybe" in err[0]


@pytest.mark.parametrize(
    "args, expected",
    [
        (["option=route_point_scale", "by_cost=true"], "blind,seq_deepipc,deepipc"),  # make study's CPU grid
        (["option=route_point_scale"], "blind,deepipc,seq_deepipc"),  # the registry's order
        (["camera=false"], "blind"),
        (["proposed=true"], "seq_deepipc"),
    ],
)
def test_the_registry_picks_the_makefile_reads(capsys, args, expected):
    assert cli.main(["nets", "names=true", *args]) == 0
    assert capsys.readouterr().out.strip() == expected


def test_no_argparse_outside_the_runtime():
    """The runtime's torch-only tools keep their own small parser; every other command is a hydra_main."""
    package = ROOT / "src" / "seqdeepipc"
    found = [
        str(path.relative_to(package))
        for path in package.rglob("*.py")
        if path.relative_to(package).parts[0] != "runtime"
        and re.search(r"^\s*(import argparse|from argparse )", path.read_text(encoding="utf-8"), re.M)
    ]
    assert found == []


# ------------------------------------------------------------------------------------------ sizes
@pytest.mark.parametrize(
    ("value", "size"),
    [("128x256", (128, 256)), ("32X64", (32, 64)), ("8×12", (8, 12)), ([144, 256], (144, 256))],
)
def test_a_size_is_height_by_width(value, size):
    assert parse_size(value) == size


@pytest.mark.parametrize("value", ["128", "128x", "0x64", "axb", "1x2x3", [1], 128, None])
def test_a_bad_size_is_refused_by_its_key(value):
    with pytest.raises(InputError, match=r"^frame_size=.*: expected a size H x W \(rows x columns\), e\.g\."):
        parse_size(value, "frame_size")


# ------------------------------------------------------------------------------------------ typed configs
@dataclass
class Example:
    PASSTHROUGH = "train"
    root: str = "data"  # a path
    seq: list[int] = field(default_factory=lambda: [1, 3])
    names: list[str] | None = None
    sets: dict[str, str] = field(default_factory=dict)
    workers: int = 2
    train: list[str] = field(default_factory=list)


def test_list_fields_take_a_bare_value_and_a_comma_list():
    assert schema_lists(Example) == ["seq", "names", "train"]
    keys = schema_lists(Example)
    assert bracket_values(["seq=3", "seq=1,3", "names=", "names=null", "seq=[2]", "root=a,b"], keys) == [
        "seq=[3]", "seq=[1,3]", "names=[]", "names=null", "seq=[2]", "root=a,b",
    ]  # fmt: skip


def test_other_keys_pass_through_quoted():
    argv = ["seq=1", "model=aim_mt", "data.root=/a b", "workers=3", "filter=x = 'y'", "hydra.run.dir=.", "-m"]
    assert pass_through(argv, ["seq", "workers"], "train") == [
        "seq=1", "workers=3", "hydra.run.dir=.", "-m",
        "train=['model=aim_mt','data.root=/a b','filter=x = \\'y\\'']",
    ]  # fmt: skip


@pytest.fixture
def example(tmp_path, monkeypatch):
    """``example``: a typed command whose YAML lists its schema and the plain Hydra settings."""
    import seqdeepipc.config as config

    (tmp_path / "example.yaml").write_text("defaults:\n  - example_schema\n  - plain\n  - _self_\n")
    (tmp_path / "plain.yaml").write_text((config.TOOLS_CONF_DIR / "plain.yaml").read_text())
    monkeypatch.setattr(config, "TOOLS_CONF_DIR", tmp_path)
    store_schema("example", Example)
    return "example"


def test_a_typed_config_composes_its_lists_dicts_and_passed_overrides(example):
    argv = ["seq=3", "+sets.clean=data/x@blank_camera", "model=huang", "seq_gap=${x}"]
    assert command_argv(example, argv)[-1] == "train=['model=huang','seq_gap=\\${x}']"
    cfg = compose_app(example, argv)
    assert list(cfg.seq) == [3] and dict(cfg.sets) == {"clean": "data/x@blank_camera"}
    assert list(cfg.train) == ["model=huang", "seq_gap=${x}"]
    assert dict(compose_app(example, ["sets={a:x,b:y}"]).sets) == {"a": "x", "b": "y"}


def test_a_wrong_type_is_refused_at_compose(example):
    from hydra.errors import ConfigCompositionException
    from omegaconf.errors import ValidationError

    with pytest.raises(ConfigCompositionException, match="Error merging override workers=two") as info:
        compose_app(example, ["workers=two"])
    assert isinstance(info.value.__cause__, ValidationError)


def test_a_command_line_error_is_one_line_with_status_2(tmp_path):
    """Run as a user runs it: an unknown key, a wrong type, a value Hydra cannot parse, a missing one."""
    env_path = str(ROOT / "src")
    for argv, message in (
        (["name=true"], "name=true: no such key; the keys are names, study, option, rgb_encoder"),
        (["names=maybe"], "names=maybe: Value 'maybe' is not a valid bool"),
        (["names"], "Error parsing override 'names': missing EQUAL"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "seqdeepipc.nets", *argv],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"},
        )
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("seqdeepipc.nets: error: "), done.stderr
        assert message in lines[0]
    assert list(tmp_path.iterdir()) == []  # no outputs/, no .hydra/, no log file

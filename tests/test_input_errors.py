"""Bad input reads as one message, a bug as a traceback (:func:`seqdeepipc.config.hydra_main`, the rule
in :mod:`seqdeepipc.errors`).

The commands run as a new user runs them, ``python -m seqdeepipc.<command> ...``, one interpreter each
(about 4 s for closed_loop and export; evaluate, train and compare import more and are marked slow),
one of each family: a missing input file or folder reads as one line naming it, exit status 2. Every
command is a ``hydra_main``; the typed ones (``schema=``) also refuse an unknown key or a wrong type at
compose in one line (tests/test_cli.py). The rest runs in this process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from seqdeepipc import errors
from seqdeepipc.config import hydra_main
from seqdeepipc.errors import InputError, describe, input_error

PACKAGE_DIR = Path(errors.__file__).resolve().parent


def run_command(tmp_path: Path, module: str, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "SEQDEEPIPC_TRACEBACK")}
    env["SEQDEEPIPC_ROOT"] = str(tmp_path)  # logs/ under the test's folder
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def assert_one_message(proc: subprocess.CompletedProcess, command: str, *names: str) -> str:
    """Exit status 2 and stderr one line, ``<command>: error: ...``, naming every one of ``names``."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{command}: error: "), proc.stderr
    for name in names:
        assert name in lines[0]
    return lines[0]


# (command, arguments, what the message names); {tmp} is the test's folder
COMMANDS = [
    (
        "seqdeepipc.closed_loop",
        ["artifact={tmp}/no_such_folder"],
        ["{tmp}/no_such_folder: no such file or folder"],
    ),
    ("seqdeepipc.export", ["ckpt_path=missing.ckpt"], ["missing.ckpt: no such file"]),
    ("seqdeepipc.gpu_check", ["device=tpu"], ["device='tpu': expected cuda or cpu"]),
    (
        "seqdeepipc.nets.convert",
        ["src={tmp}/none.pth", "dst={tmp}/out.pt", "layout=aim_mt"],
        ["{tmp}/none.pth: no such file"],
    ),
    ("seqdeepipc.data.pack", ["root={tmp}/no_data"], ["root={tmp}/no_data: dataset root not found"]),
    ("seqdeepipc.data.view", ["root={tmp}/no_data"], ["{tmp}/no_data: dataset root not found"]),
    (
        "seqdeepipc.study.test_sets",
        ["sweep_dir={tmp}/no_sweep", "sets.clean={tmp}/no_data"],
        ["test set clean: {tmp}/no_data has no test_routes/ folder"],
    ),
    pytest.param(
        "seqdeepipc.evaluate",
        ["ckpt_path=missing.ckpt"],
        ["missing.ckpt: no such file"],
        marks=pytest.mark.slow,
    ),
    pytest.param(
        "seqdeepipc.train", ["ckpt_path=missing.ckpt"], ["missing.ckpt: no such file"], marks=pytest.mark.slow
    ),
    pytest.param(
        "seqdeepipc.compare",
        ["sweep_dir={tmp}/no_sweep"],
        ["sweep_dir={tmp}/no_sweep: no such folder"],
        marks=pytest.mark.slow,
    ),  # fmt: skip
]


@pytest.mark.parametrize(("command", "args", "names"), COMMANDS)
def test_a_command_refuses_bad_input_in_one_line(tmp_path, command, args, names):
    proc = run_command(tmp_path, command, *(a.format(tmp=tmp_path) for a in args))
    line = assert_one_message(proc, command, *(n.format(tmp=tmp_path) for n in names))
    assert f"{tmp_path}/manifest.json" not in line  # closed_loop named the folder's parent's manifest once


# ------------------------------------------------------------------------------------------ in process
@pytest.fixture
def hydra_command(tmp_path, monkeypatch):
    """``run(raising, *args)``: ``python -m seqdeepipc.export <args> ckpt_path=x.ckpt`` in this process, its ``main_from_config``
    replaced by ``raising`` (monkeypatched); Hydra's global state and logging left as they were."""
    from hydra.core.global_hydra import GlobalHydra

    from seqdeepipc.export import command

    def run(raising: BaseException, *args: str):
        def fail(cfg):
            run.jobs += 1
            raise raising

        monkeypatch.setattr(command, "main_from_config", fail)
        argv = ["seqdeepipc.export", *args, "ckpt_path=x.ckpt", "hydra/job_logging=none",
                "hydra/hydra_logging=none", f"hydra.run.dir={tmp_path}/run", f"hydra.sweep.dir={tmp_path}/sweep"]  # fmt: skip
        monkeypatch.setattr(sys, "argv", argv)
        GlobalHydra.instance().clear()
        try:
            command.main()
        finally:
            GlobalHydra.instance().clear()

    run.jobs = 0  # the jobs that ran
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.delenv("SEQDEEPIPC_TRACEBACK", raising=False)
    return run


def test_an_input_error_exits_2_with_one_line(hydra_command, capsys):
    with pytest.raises(SystemExit) as done:
        hydra_command(InputError("ckpt_path=x.ckpt: not a checkpoint"))
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err == "seqdeepipc.export: error: ckpt_path=x.ckpt: not a checkpoint\n"


def test_a_bug_keeps_its_traceback(hydra_command, capsys):
    """A TypeError is a bug: Hydra prints its traceback and exits with 1 (or, under a debugger or a
    coverage tracer, re-raises it)."""
    try:
        hydra_command(TypeError("unsupported operand type(s) for +: 'int' and 'str'"))
    except SystemExit as done:
        assert done.code == 1
        err = capsys.readouterr().err
        assert "Traceback" in err and "TypeError: unsupported operand" in err
        assert "error:" not in err
    except TypeError:
        pass  # the exception itself
    else:
        pytest.fail("the TypeError vanished")


def test_a_plain_value_error_is_a_bug(hydra_command, capsys):
    with pytest.raises((SystemExit, ValueError)) as done:
        hydra_command(ValueError("weights and inputs differ in shape"))
    assert not isinstance(done.value, SystemExit) or done.value.code == 1
    assert "seqdeepipc.export: error:" not in capsys.readouterr().err


@pytest.mark.parametrize("variable", ["SEQDEEPIPC_TRACEBACK", "HYDRA_FULL_ERROR"])
def test_the_traceback_on_request(hydra_command, capsys, monkeypatch, variable):
    monkeypatch.setenv(variable, "1")
    with pytest.raises((SystemExit, InputError)) as done:
        hydra_command(InputError("ckpt_path=x.ckpt: not a checkpoint"))
    if isinstance(done.value, SystemExit):  # SEQDEEPIPC_TRACEBACK: Hydra's short traceback
        assert done.value.code == 1 and "Traceback" in capsys.readouterr().err
    # HYDRA_FULL_ERROR=1: Hydra re-raises it whole


def test_a_multirun_job_is_left_to_hydra(hydra_command, capsys):
    """A job of a multirun is not ended by an exit: Hydra records it and runs the others."""
    with pytest.raises((SystemExit, InputError)) as done:
        hydra_command(InputError("ckpt_path=x.ckpt: not a checkpoint"), "-m", "tolerance=1e-4,1e-3")
    err = capsys.readouterr().err
    assert not isinstance(done.value, SystemExit) or done.value.code == 1
    assert "seqdeepipc.export: error:" not in err
    assert hydra_command.jobs == 2  # the first job's error did not end the sweep


def test_a_call_with_a_config_raises_the_error_itself():
    @hydra_main("export")
    def task(cfg):
        raise InputError(f"ckpt_path={cfg.ckpt_path}: no such file")

    with pytest.raises(InputError, match="ckpt_path=x.ckpt: no such file"):
        task(OmegaConf.create({"ckpt_path": "x.ckpt"}))


# ------------------------------------------------------------------------------------------ the rule
def raised(fn) -> BaseException:
    try:
        fn()
    except BaseException as exc:  # noqa: BLE001 - the test looks at whatever it was
        return exc
    pytest.fail("nothing raised")


def test_the_project_s_input_errors_are_recognised(tmp_path):
    from seqdeepipc.compare.collect import collect_sweep_dir
    from seqdeepipc.nets.checkpoint_io import load_checkpoint

    for exc in (
        InputError("seq=4: no"),
        raised(lambda: load_checkpoint(tmp_path / "missing.ckpt")),  # CheckpointNotFoundError
        raised(lambda: collect_sweep_dir(tmp_path / "no_sweep")),  # FileNotFoundError, ours
    ):
        assert input_error(exc) is exc
    (tmp_path / "empty.ckpt").write_bytes(b"")
    assert (
        type(input_error(raised(lambda: load_checkpoint(tmp_path / "empty.ckpt")))).__name__
        == "CheckpointError"
    )


def test_bugs_are_not_input_errors():
    for exc in (ValueError("shape"), TypeError("x"), AttributeError("y"), KeyError("z"), RuntimeError("w")):
        assert input_error(exc) is None


def path_error_from(filename: str, missing: Path) -> BaseException:
    """The FileNotFoundError of ``Path.read_text`` (standard library) called by code in ``filename``."""
    code = compile("from pathlib import Path\nPath(MISSING).read_text()\n", filename, "exec")
    return raised(lambda: exec(code, {"MISSING": str(missing)}))


def test_a_path_error_counts_when_our_code_raised_it(tmp_path):
    ours = path_error_from(str(PACKAGE_DIR / "somewhere.py"), tmp_path / "absent.yaml")
    assert isinstance(ours, FileNotFoundError) and input_error(ours) is ours  # through pathlib, called by us
    assert describe(ours) == f"{tmp_path / 'absent.yaml'}: No such file or directory"
    library = path_error_from(str(tmp_path / "site-packages" / "lib" / "io.py"), tmp_path / "absent.yaml")
    assert input_error(library) is None  # inside another library: a bug until our checks say otherwise

    import torch

    assert input_error(raised(lambda: torch.load(tmp_path / "absent.pt"))) is None


def test_wrapped_input_errors_are_unwrapped():
    from hydra.errors import InstantiationException

    def instantiate_fails(cause: BaseException):
        def fn():
            try:
                raise cause
            except BaseException as e:
                raise InstantiationException("Error in call to target 'x'") from e

        return raised(fn)

    assert isinstance(input_error(instantiate_fails(InputError("data.batch_size=0: no"))), InputError)
    assert input_error(instantiate_fails(TypeError("bug"))) is None
    # the ${check_seq:} resolver: OmegaConf raises its error while handling ours (__context__)
    resolved = raised(lambda: OmegaConf.create({"k": "${check_seq:4}"}).k)
    assert isinstance(input_error(resolved), InputError) and "seq=4 is not allowed" in str(
        input_error(resolved)
    )


def test_an_unset_required_option_is_an_input_error():
    exc = raised(lambda: OmegaConf.create({"ckpt_path": "???"}).ckpt_path)
    assert input_error(exc) is exc
    assert describe(exc) == "ckpt_path: required, and not given; set it on the command line: ckpt_path=..."

"""Hydra/OmegaConf glue shared by the entry points: the config folder, the resolvers, and the check of the
user's own config folders.

Importing this module registers the resolvers, so a composed config resolves the same way in the
entry points, the tests and a notebook.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import re
import sys
import types
import typing
from collections.abc import Callable, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from seqdeepipc.errors import InputError, describe, input_error, traceback_wanted

# Shipped inside the package, so a wheel install finds them from any folder.
CONF_DIR = Path(__file__).resolve().parent / "conf"
# The stand-alone commands' configs (bench, gpu_check): a folder of their own, so that none of their keys
# is taken for one of the training config groups (bench's profile=true is no conf/profile/ choice).
TOOLS_CONF_DIR = CONF_DIR / "tools"
# The --help of every command (`override hydra/help: seqdeepipc`); the tools' folder has no hydra/help/ of
# its own, so the one file is also put in Hydra's ConfigStore, which every config folder sees.
HELP_CONFIG = CONF_DIR / "hydra" / "help" / "seqdeepipc.yaml"
ALLOWED_SEQ = (1, 2, 3)


def check_seq(k) -> int:
    """The sequence length K, refused at compose time unless it is one of ALLOWED_SEQ."""
    try:
        value = int(k)
    except (TypeError, ValueError):
        value = None
    if value not in ALLOWED_SEQ or str(k).strip() != str(value):
        allowed = ", ".join(map(str, ALLOWED_SEQ))
        raise InputError(f"seq={k!r} is not allowed: K (the number of input frames) must be one of {allowed}")
    return value


def clip_windows_for(k, batch_size) -> int:
    """The fast path's ``data.clip_windows``: one clip a batch when windows share frames (K > 1); at
    K = 1 no two windows share one, and a clip would only make the batch less varied."""
    return int(batch_size) if check_seq(k) > 1 else 1


def default_root_dir() -> Path:
    """``paths.root_dir`` as conf/paths/default.yaml resolves it in a run: $SEQDEEPIPC_ROOT, else the cwd."""
    return Path(os.environ.get("SEQDEEPIPC_ROOT") or Path.cwd()).resolve()


@contextlib.contextmanager
def own_hydra():
    """Compose a config of its own, also inside a running Hydra app (a benchmark composing training
    configs): the app's global Hydra is set aside for the while and put back."""
    from hydra.core.global_hydra import GlobalHydra

    state = GlobalHydra.instance()
    running = state.hydra
    state.clear()
    try:
        yield
    finally:
        state.clear()
        state.hydra = running


def compose_train(overrides: Sequence[str] = ()) -> DictConfig:
    """conf/train.yaml with ``overrides``, outside a Hydra run, its paths as ``seqdeepipc.train`` would
    resolve them: ``${hydra:runtime.cwd}`` has no value here, so an un-overridden ``paths.root_dir`` is
    set to :func:`default_root_dir` (after composing: a path needs no quoting that way)."""
    from hydra import compose, initialize_config_dir

    with own_hydra(), initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))
    if not any(o.split("=", 1)[0].lstrip("+~") == "paths.root_dir" for o in overrides):
        cfg.paths.root_dir = str(default_root_dir())
    return cfg


def with_defaults(defaults: Sequence[str], argv: Sequence[str]) -> list[str]:
    """``defaults`` (``key=value``) whose key ``argv`` does not set, then ``argv``."""
    keys = {a.split("=", 1)[0] for a in argv}
    return [d for d in defaults if d.split("=", 1)[0] not in keys] + list(argv)


def split_list(value) -> list | None:
    """A list option as a list: ``None`` stays ``None``; a string is split on commas (``"a,b"``, ``""`` -> ``[]``);
    a list or tuple (a YAML list, ``key=[a,b]``) is taken as it is. The one normalisation of the
    configuration-heavy commands' list keys, so ``key=a,b`` and ``key=[a,b]`` mean the same."""
    if value is None:
        return None
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    if isinstance(value, (list, tuple)) or OmegaConf.is_list(value):
        return list(value)
    return [value]


def bracket_lists(argv: Sequence[str], keys: Sequence[str]) -> list[str]:
    """``key=a,b`` -> ``key=[a,b]`` for the list ``keys``: to Hydra a bare comma means a multirun sweep, but
    these commands have always read it as a list (``models=a,b seq=1,3``). Other arguments, and values
    already bracketed or quoted, are left as they are."""
    out = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key.lstrip("+~") in keys and "," in value and value[:1] not in "[('\"":
            arg = f"{key}=[{value}]"
        out.append(arg)
    return out


def parse_size(value, key: str = "size") -> tuple[int, int]:
    """An image size as (H, W), the one reading of every command's size key: ``"HxW"`` (``128x256`` is 128
    rows by 256 columns; ``×`` also) or a two-element list ``[H, W]``. Anything else, or a side below 1, is
    refused naming ``key``."""
    if isinstance(value, str):
        parts = value.lower().replace("×", "x").split("x")
    elif isinstance(value, (list, tuple)) or OmegaConf.is_list(value):
        parts = list(value)
    else:
        parts = []
    try:
        h, w = (int(str(p).strip()) for p in parts)
    except ValueError:
        h = w = 0
    if h < 1 or w < 1:
        raise InputError(f"{key}={value!r}: expected a size H x W (rows x columns), e.g. {key}=128x256")
    return h, w


# The typed configs of the commands that have one (hydra_main's schema=), by config name: their fields'
# types and defaults, written once, are the base of the command's YAML (conf/tools/<name>.yaml).
SCHEMAS: dict[str, type] = {}


def schema_name(config_name: str) -> str:
    """The ConfigStore name of ``config_name``'s schema, the first entry of its YAML's defaults list."""
    return f"{config_name}_schema"


def store_schema(config_name: str, schema: type) -> None:
    """Put ``schema`` (a dataclass) in Hydra's ConfigStore as :func:`schema_name`. A dict field takes new
    keys (``sets.clean=DIR``, ``sets={a:X,b:Y}``): its values keep their type, its keys are the user's."""
    from hydra.core.config_store import ConfigStore

    node = OmegaConf.structured(schema)
    for field in dataclasses.fields(schema):
        if _is_dict(_field_types(schema)[field.name]) and OmegaConf.is_dict(node[field.name]):
            OmegaConf.set_struct(node[field.name], False)
    ConfigStore.instance().store(name=schema_name(config_name), node=node)
    SCHEMAS[config_name] = schema


def _field_types(schema: type) -> dict[str, typing.Any]:
    return typing.get_type_hints(schema)


def _unwrap_optional(tp):
    """``T`` of ``Optional[T]`` or ``T | None``; any other type as it is."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    union = typing.get_origin(tp) in (typing.Union, types.UnionType)
    return args[0] if union and len(args) == 1 else tp


def _is_list(tp) -> bool:
    return typing.get_origin(_unwrap_optional(tp)) in (list, typing.List)  # noqa: UP006


def _is_dict(tp) -> bool:
    return typing.get_origin(_unwrap_optional(tp)) in (dict, typing.Dict)  # noqa: UP006


def schema_lists(schema: type) -> list[str]:
    """The list fields of ``schema``: on the command line ``key=a,b`` and ``key=a`` are lists of them."""
    return [name for name, tp in _field_types(schema).items() if _is_list(tp)]


def schema_dicts(schema: type) -> list[str]:
    """The dict fields of ``schema``: their dotted keys are the user's (``world.route.map_error_m=[1,2]``)."""
    return [name for name, tp in _field_types(schema).items() if _is_dict(tp)]


def bracket_values(argv: Sequence[str], keys: Sequence[str], dicts: Sequence[str] = ()) -> list[str]:
    """``key=a,b`` -> ``key=[a,b]``, ``key=a`` -> ``key=[a]`` and ``key=`` -> ``key=[]`` for the list fields
    ``keys`` of a typed config, which takes no scalar; and ``d.x.y=a,b`` -> ``d.x.y=[a,b]`` under its dict
    fields ``dicts`` (a typed command runs once: a bare comma is never a sweep). ``null``, bracketed and
    quoted values are left."""
    out = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+~")
        plain = (not value or value[0] not in "[('\"") and value != "null"
        if sep and plain and (key in keys or ("," in value and key.split(".", 1)[0] in dicts and "." in key)):
            arg = f"{arg.partition('=')[0]}=[{value}]"
        out.append(arg)
    return out


def _quote(value: str) -> str:
    """``value`` as one quoted string of Hydra's override grammar (quotes and interpolations escaped)."""
    value = re.sub(r"(\\*)'", lambda m: m.group(1) * 2 + "\\'", value)
    value = re.sub(r"(\\+)$", lambda m: m.group(1) * 2, value)
    return "'" + value.replace("${", "\\${") + "'"


def pass_through(argv: Sequence[str], own: Sequence[str], key: str) -> list[str]:
    """The ``key=value`` arguments whose key is none of ``own`` (nor Hydra's) gathered into one list
    ``key=[...]`` of strings, after the others: the training overrides of a command that runs training
    (``python -m seqdeepipc.learning_check jobs=2 seq=3``: ``seq=3`` goes to every training run)."""
    kept, passed = [], []
    for arg in argv:
        name, sep, _ = arg.partition("=")
        top = re.split(r"[./]", name.lstrip("+~"), maxsplit=1)[0]
        if not sep or arg.startswith("-") or top in own or top == "hydra":
            kept.append(arg)
        else:
            passed.append(arg)
    return kept + ([f"{key}=[{','.join(map(_quote, passed))}]"] if passed else [])


def command_argv(config_name: str, argv: Sequence[str], lists: Sequence[str] = ()) -> list[str]:
    """The command line as Hydra gets it: list keys bracketed (:func:`bracket_lists` for ``lists``, and
    :func:`bracket_values` for a typed config's list fields) and, for a typed config with a
    ``passthrough`` key, the other ``key=value`` arguments gathered into it (:func:`pass_through`)."""
    argv = bracket_lists(argv, lists)
    schema = SCHEMAS.get(config_name)
    if schema is None:
        return argv
    passthrough = getattr(schema, "PASSTHROUGH", None)
    if passthrough:
        argv = pass_through(argv, [f.name for f in dataclasses.fields(schema)], passthrough)
    return bracket_values(argv, [k for k in schema_lists(schema) if k != passthrough], schema_dicts(schema))


def config_dir(config_name: str) -> Path:
    """The folder of ``config_name``: :data:`TOOLS_CONF_DIR` for a stand-alone command, else :data:`CONF_DIR`."""
    return TOOLS_CONF_DIR if (TOOLS_CONF_DIR / f"{config_name}.yaml").is_file() else CONF_DIR


def compose_app(config_name: str, argv: Sequence[str] = (), lists: Sequence[str] = ()) -> DictConfig:
    """<config folder>/<config_name>.yaml with the command-line ``argv`` (as :func:`command_argv`
    rewrites it), outside a Hydra run: what that command's Hydra entry point receives. A typed config's
    schema is in the ConfigStore once its command module is imported."""
    from hydra import compose, initialize_config_dir

    _store_help()
    with initialize_config_dir(config_dir=str(config_dir(config_name)), version_base="1.3"):
        return compose(config_name, overrides=command_argv(config_name, argv, lists))


def config_keys(config_name: str) -> list[str]:
    """The top-level keys of ``config_name``'s own file (not what its defaults add)."""
    data = OmegaConf.load(config_dir(config_name) / f"{config_name}.yaml")
    return sorted(k for k in data if k not in ("defaults", "hydra"))


def user_config_dirs(argv: Sequence[str]) -> list[tuple[str, str]]:
    """The user's config folders named on a command line, as (option, folder): every ``file://`` entry of
    ``hydra.searchpath=[...]`` and the ``--config-dir`` / ``-cd`` folder (``pkg://`` entries are packages)."""
    found: list[tuple[str, str]] = []
    args = list(argv)
    for i, arg in enumerate(args):
        key, _, value = arg.partition("=")
        if key.lstrip("+~") == "hydra.searchpath":
            for entry in value.strip().strip("[]").split(","):
                entry = entry.strip().strip("'\"")
                if entry.startswith("file://"):
                    found.append(("hydra.searchpath", entry.removeprefix("file://")))
                elif entry and "://" not in entry:
                    found.append(("hydra.searchpath", entry))
        elif key in ("--config-dir", "-cd"):
            folder = value if value else (args[i + 1] if i + 1 < len(args) else "")
            found.append((key, folder))
    return found


def check_user_config_dirs(argv: Sequence[str]) -> None:
    """Refuse a user config folder that is missing or unreadable: Hydra would skip it silently and then
    report the user's own ``data=`` / ``experiment=`` choice as an unknown option."""
    for option, folder in user_config_dirs(argv):
        path = Path(folder).expanduser()
        if not folder:
            problem = "is empty (expected a folder path)"
        elif not path.exists():
            problem = "does not exist"
        elif not path.is_dir():
            problem = "is not a folder"
        elif not os.access(path, os.R_OK | os.X_OK):
            problem = "is not readable"
        else:
            continue
        raise InputError(
            f"{option}: the user config folder {folder!r} {problem}; expected a folder of config "
            f"groups, e.g. {folder or 'DIR'}/data/<name>.yaml (see docs/configs.md)"
        )


def hydra_main(config_name: str, lists: Sequence[str] = (), schema: type | None = None) -> Callable:
    """``hydra.main`` on the package's config folder, after :func:`check_user_config_dirs` on the command
    line: the one decorator of every entry point. ``lists``: keys whose bare ``key=a,b`` is a list, not a
    sweep (:func:`bracket_lists`).

    ``schema``: the command's typed config, a dataclass whose fields give each key's type and default
    (written once; a comment beside each says what it does). It goes into Hydra's ConfigStore as
    :func:`schema_name`, the first entry of the defaults list of conf/tools/<config_name>.yaml, which
    holds the help text and the Hydra settings only (``plain``: no run folder, no log file). A value of
    the wrong type, an unknown key or a bad override is refused at compose as one line (exit status 2);
    every list field takes ``key=a,b``, ``key=a`` and ``key=[a,b]`` (:func:`bracket_values`); a schema
    with ``PASSTHROUGH = "<field>"`` gathers every ``key=value`` argument that is not its own into that
    list field (:func:`pass_through`). The task gets the dataclass (``OmegaConf.to_object``); an int it
    returns is the command's exit status.

    Bad input reads as one message. Started from the command line (called with no arguments), a single
    run whose task raises *our input error* prints ``seqdeepipc.<command>: error: <message>`` on stderr
    and exits with status 2; so does a missing user config folder. The rule is
    :func:`seqdeepipc.errors.input_error`: an :class:`~seqdeepipc.errors.InputError` (what the input
    checks raise), one of the project's older input-error classes (``CheckpointError``,
    ``CheckpointNotFoundError``, ``DataError``, ``CacheError``, ``PackError``, ``ArtifactLoadError``, ...),
    a ``FileNotFoundError`` / ``NotADirectoryError`` / ... raised by the package's own code (not from
    inside torch, lightning or another library), an unset required option (``???``), or one of these
    wrapped by Hydra's ``instantiate`` or an OmegaConf resolver. A plain ``ValueError`` is not one. Any
    other exception is a bug: it goes on to Hydra, which prints its traceback and exits with 1.

    The error is caught inside the task function: Hydra's ``run_and_report`` would print it as a
    traceback after "Error executing job with overrides" (or re-raise it whole under
    ``HYDRA_FULL_ERROR=1``). ``SEQDEEPIPC_TRACEBACK=1`` or ``HYDRA_FULL_ERROR=1`` leaves input errors to
    Hydra too, for their traceback (the complete one with ``HYDRA_FULL_ERROR=1``). Also left alone: a
    call with a config (``main(cfg)``: the exception itself, for tests and library use), a job of a
    multirun (``-m``: Hydra records the failed job and runs the others, where an exit would end the
    sweep) and ``SystemExit`` (a command's own exit status).
    """
    import hydra

    _store_help()
    command = f"seqdeepipc.{config_name}"
    if schema is not None:
        store_schema(config_name, schema)

    def decorate(fn: Callable) -> Callable:
        folder = str(config_dir(config_name))
        from_command_line = False
        outcome = None

        @functools.wraps(fn)
        def task(cfg):
            nonlocal outcome
            try:
                if schema is not None and not isinstance(cfg, schema):
                    cfg = OmegaConf.to_object(cfg)
                outcome = fn(cfg)
                return outcome
            except Exception as exc:
                found = input_error(exc)
                if found is None or not from_command_line or traceback_wanted() or not _single_run():
                    raise
                _exit_input_error(command, found)

        run = hydra.main(version_base="1.3", config_path=folder, config_name=config_name)(task)

        @functools.wraps(fn)
        def main(*args, **kwargs):
            nonlocal from_command_line, outcome
            if args or kwargs:  # a call with a config, not a command line
                return task(*args, **kwargs) if schema is not None else run(*args, **kwargs)
            try:
                check_user_config_dirs(sys.argv[1:])
                if schema is not None:
                    _check_composes(config_name, sys.argv[1:], lists)
            except InputError as exc:
                if traceback_wanted():
                    raise
                _exit_input_error(command, exc)
            sys.argv[1:] = command_argv(config_name, sys.argv[1:], lists)
            from_command_line, outcome = True, None
            try:
                run()
            finally:
                from_command_line = False
            if schema is not None and isinstance(outcome, int) and not isinstance(outcome, bool) and outcome:
                raise SystemExit(outcome)
            return outcome

        return main

    return decorate


def typed_config(config_name: str, schema: type, argv: Sequence[str] = ()):
    """A typed command's config from the command-line ``argv``, as its dataclass ``schema`` (what its task
    gets), outside a Hydra run: the schema is stored first when the command's module has not been imported
    (its ``hydra_main`` stores it); a bad argument is an :class:`InputError` of one line
    (:func:`_check_composes`)."""
    if SCHEMAS.get(config_name) is not schema:
        store_schema(config_name, schema)
    _check_composes(config_name, argv)
    return OmegaConf.to_object(compose_app(config_name, argv))


def _check_composes(config_name: str, argv: Sequence[str], lists: Sequence[str] = ()) -> None:
    """Compose a typed command's config from ``argv`` once: an override Hydra cannot parse, an unknown
    key or a value of the wrong type becomes an InputError of one line (Hydra would print four and exit
    with 1). Left to Hydra: a command line with a flag (``--help``, ``--cfg job``, ``-m``)."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(a.startswith("-") for a in argv):
        return
    schema = SCHEMAS[config_name]
    keys = [f.name for f in dataclasses.fields(schema)]
    if not getattr(schema, "PASSTHROUGH", None):
        for arg in argv:
            name = arg.partition("=")[0].lstrip("+~")
            if re.split(r"[./]", name, maxsplit=1)[0] not in (*keys, "hydra"):
                raise InputError(f"{arg}: no such key; the keys are {', '.join(keys)} (--help lists them)")
    try:
        with own_hydra():
            compose_app(config_name, argv, lists)
    except (HydraException, OmegaConfBaseException) as exc:
        raise InputError(_one_line(exc)) from exc


def _one_line(exc: BaseException) -> str:
    """Hydra's and OmegaConf's multi-line compose errors as one line, without their key/type trailer."""
    parts: list[str] = []
    while exc is not None:
        for line in str(exc).splitlines():
            line = line.strip().rstrip(".")
            if (
                line
                and not line.startswith(("full_key:", "object_type=", "reference_type="))
                and line not in parts
            ):
                parts.append(line)
        exc = exc.__cause__
    return ": ".join(parts)


def _single_run() -> bool:
    """Whether the running Hydra job is a single run (not one job of a multirun)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.RUN


def _exit_input_error(command: str, exc: BaseException) -> None:
    """``<command>: error: <message>`` on stderr (a message that starts with the command's short name,
    ``compare: ...``, without it), then exit status 2 (an input error, as argparse's)."""
    message = describe(exc).removeprefix(f"{command.rsplit('.', 1)[-1]}: ")
    sys.stdout.flush()
    print(f"{command}: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2) from None


def _pid() -> str:
    return str(os.getpid())


@functools.lru_cache(maxsize=1)
def _store_help() -> None:
    """The shared ``hydra/help`` template, also for the configs outside the main folder (conf/tools/).
    Called when a command composes, not on import: ``import seqdeepipc`` must not import hydra."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(group="hydra/help", name="seqdeepipc", node=OmegaConf.load(HELP_CONFIG))


for _name, _fn in {"check_seq": check_seq, "clip_windows_for": clip_windows_for, "pid": _pid}.items():
    if not OmegaConf.has_resolver(_name):
        OmegaConf.register_new_resolver(_name, _fn)

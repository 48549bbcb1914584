"""Bad input told apart from a bug: what a command reports as one message instead of a traceback.

An *input error* is something the user can fix without reading our code: a missing or damaged file,
an option with a value it cannot take. Its message names the file or the option. A command started
from the command line (:func:`seqdeepipc.config.hydra_main`) prints it as one ``<command>: error:
<message>`` on stderr and exits with status 2; every other exception is taken for a bug and keeps its
traceback. :func:`input_error` is the rule, in full:

1. :class:`InputError` and its subclasses: what the project's own input checks raise.
2. :data:`PROJECT_INPUT_ERRORS`: the project's older input-error classes (``CheckpointError``,
   ``DataError``, ...), which are not :class:`InputError` subclasses.
3. :data:`PATH_ERRORS` (``FileNotFoundError``, ``NotADirectoryError``, ...) when raised by the project's
   own code, directly or through the standard library it called (``Path.read_text`` on a path the user
   gave): the innermost frame of the traceback outside the standard library is in this package. The same
   error raised inside torch, lightning or any other library is not recognised.
4. OmegaConf's ``MissingMandatoryValue``: a required option (``???`` in the config, e.g. ``ckpt_path``)
   that the command line did not set.
5. Hydra's ``InstantiationException`` and OmegaConf's ``InterpolationResolutionError`` only wrap: the
   error that caused them (``__cause__``, else ``__context__``) is judged instead, so a ``data.root``
   refused by the data module's constructor, or ``seq=4`` refused by the ``${check_seq:...}`` resolver,
   still reads as one message.

A plain ``ValueError`` is *not* an input error: the package raises it in several hundred places, most of
them checks of a caller's arguments (a shape, a tensor's dtype), where a traceback is what the
developer needs. The checks that see the user's options and files raise :class:`InputError` (a
``ValueError``, so an ``except ValueError`` or ``pytest.raises(ValueError)`` written before it still
catches them).

Stdlib only: the onboard runtime (torch, numpy, PyYAML and OpenCV) imports it.
"""

from __future__ import annotations

import os
import sysconfig

__all__ = [
    "InputError",
    "LIBRARY_INPUT_ERRORS",
    "PATH_ERRORS",
    "PROJECT_INPUT_ERRORS",
    "TRACEBACK_ENV",
    "describe",
    "input_error",
    "traceback_wanted",
]


class InputError(ValueError):
    """Input the user can fix (a missing or damaged file, an option value out of range), with a message
    that names the file or the option and, where it helps, what was expected or what to do."""


# The project's input-error classes that predate InputError, as "module.QualName": a class is recognised
# from its name, so telling the error apart imports nothing (a module not imported raised none of them).
# A subclass of one of them counts too (CheckpointError's subclasses).
PROJECT_INPUT_ERRORS = frozenset(
    {
        "seqdeepipc.nets.checkpoint_io.CheckpointError",  # a file that is no readable checkpoint
        "seqdeepipc.nets.checkpoint_io.CheckpointNotFoundError",  # no file at ckpt_path=
        "seqdeepipc.data.route.DataError",  # a dataset's problems, all at once
        "seqdeepipc.data.packed.CacheError",  # a packed cache that is stale or truncated
        "seqdeepipc.data.pack.PackError",  # the cache side of packing failed (disk full, unwritable)
        "seqdeepipc.runtime.artifact.ArtifactLoadError",  # an artifact this torch cannot load
    }
)

# Other libraries' errors that mean the user's input: a required option (``???``) left unset.
LIBRARY_INPUT_ERRORS = frozenset({"omegaconf.errors.MissingMandatoryValue"})

# The standard library's errors about a path: input errors when the project's own code raised them.
PATH_ERRORS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError)

# Errors that only wrap the one that matters (their __cause__).
WRAPPERS = frozenset(
    {
        "hydra.errors.InstantiationException",
        "omegaconf.errors.InterpolationResolutionError",
    }
)

# SEQDEEPIPC_TRACEBACK=1 (or Hydra's own HYDRA_FULL_ERROR=1): the traceback of an input error too.
TRACEBACK_ENV = "SEQDEEPIPC_TRACEBACK"

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep
_STDLIB_DIR = os.path.abspath(sysconfig.get_paths()["stdlib"]) + os.sep


def traceback_wanted() -> bool:
    """True when ``SEQDEEPIPC_TRACEBACK=1`` or ``HYDRA_FULL_ERROR=1`` asks for every traceback."""
    return any(os.environ.get(name) == "1" for name in (TRACEBACK_ENV, "HYDRA_FULL_ERROR"))


def input_error(exc: BaseException) -> BaseException | None:
    """The input error ``exc`` is or wraps (rule in the module docstring), else None: a bug."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if _is_input_error(exc):
            return exc
        if not _class_names(type(exc)) & WRAPPERS:
            return None
        exc = exc.__cause__ or exc.__context__  # OmegaConf raises its wrapper while handling, not from
    return None


def describe(exc: BaseException) -> str:
    """The message of an input error: its own text; ``<path>: <reason>`` for an OSError that has only
    the standard ``[Errno 2] No such file or directory: 'x'``."""
    if _class_names(type(exc)) & LIBRARY_INPUT_ERRORS:  # OmegaConf's text spans three lines
        key = getattr(exc, "full_key", None) or "an option"
        return f"{key}: required, and not given; set it on the command line: {key}=..."
    if isinstance(exc, OSError) and exc.filename is not None and str(exc).startswith("[Errno"):
        paths = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
        return f"{paths}: {exc.strerror or type(exc).__name__}"
    return str(exc) or type(exc).__name__


def _class_names(cls: type) -> set[str]:
    return {f"{c.__module__}.{c.__qualname__}" for c in cls.__mro__}


def _is_input_error(exc: BaseException) -> bool:
    if isinstance(exc, InputError) or _class_names(type(exc)) & (PROJECT_INPUT_ERRORS | LIBRARY_INPUT_ERRORS):
        return True
    return isinstance(exc, PATH_ERRORS) and _raised_by_package(exc)


def _raised_by_package(exc: BaseException) -> bool:
    """Whether the innermost traceback frame outside the standard library is in this package."""
    last = None
    tb = exc.__traceback__
    while tb is not None:
        filename = tb.tb_frame.f_code.co_filename
        if not _in_stdlib(filename):
            last = filename
        tb = tb.tb_next
    return last is not None and os.path.abspath(last).startswith(_PACKAGE_DIR)


def _in_stdlib(filename: str) -> bool:
    if filename.startswith("<"):  # <frozen importlib._bootstrap>, <string>
        return True
    path = os.path.abspath(filename)
    return path.startswith(_STDLIB_DIR) and "site-packages" not in path and "dist-packages" not in path

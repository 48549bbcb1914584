"""Read a checkpoint or weights file, or say in one line which file is wrong and how.

``torch.load`` reports a copy cut short as "PytorchStreamReader failed reading zip archive: failed
finding central directory", a text file as ``KeyError: '101'`` and a PNG as "Unsupported operand 80"
(torch 2.14), none of them naming the file. Every loader in the project (``seqdeepipc.load``,
evaluate, export, the converter, net files, pretrained weights, training resume) reads user files
through :func:`load_checkpoint`, which turns a missing path, a folder, an empty, truncated, damaged or foreign
file, a pickle of something else, a file from a newer PyTorch and a dict without the keys the caller
needs into :class:`CheckpointNotFoundError` / :class:`CheckpointError`, whose message names the file,
the problem and what was expected. torch's own exception stays chained as ``__cause__``.

Loads are ``weights_only=True``: no pickle of arbitrary objects is ever executed.
"""

from __future__ import annotations

import pickle
import pickletools
import re
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch

ZIP_MAGIC = b"PK\x03\x04"  # torch.save's format since 1.6 is a zip archive
PICKLE_MAGIC = b"\x80"  # pickle PROTO opcode: torch's legacy format (or a plain pickle.dump)
HEAD_BYTES = 512
DEFAULT_REMEDY = "re-copy the file, or re-run the job that wrote it"

# RuntimeErrors torch raises for a bad file (not for a bug in the caller): matched on the message.
_FILE_ERRORS = re.compile(
    r"PytorchStreamReader|inline_container|zip archive|central directory|unexpected EOF|"
    r"Invalid magic number|corrupt|TorchScript archives|PyTorch file with version"
)
_NEWER = re.compile(
    r"PyTorch file with version (\d+), but the maximum supported version for reading is (\d+)"
)
_ITEM_BYTES = {  # bytes per element of the storage types torch.save names in data.pkl
    "DoubleStorage": 8, "FloatStorage": 4, "HalfStorage": 2, "BFloat16Storage": 2, "LongStorage": 8,
    "IntStorage": 4, "ShortStorage": 2, "CharStorage": 1, "ByteStorage": 1, "BoolStorage": 1,
    "ComplexDoubleStorage": 16, "ComplexFloatStorage": 8, "UntypedStorage": 1,
}  # fmt: skip
_MAGICS = (  # leading bytes of formats people mistake for checkpoints
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"),
    (b"\x93NUMPY", "a NumPy .npy array"),
    (b"\x89HDF\r\n\x1a\n", "an HDF5 file (e.g. a Keras .h5)"),
    (b"\x1f\x8b", "a gzip-compressed file (unpack it first)"),
    (b"BZh", "a bzip2-compressed file (unpack it first)"),
    (b"\xfd7zXZ\x00", "an xz-compressed file (unpack it first)"),
    (b"7z\xbc\xaf\x27\x1c", "a 7-Zip archive (unpack it first)"),
    (b"%PDF", "a PDF document"),
    (b"version https://git-lfs", "a Git LFS pointer, not the file itself (run git lfs pull)"),
)
_TORCHSCRIPT = "a TorchScript module (an exported artifact: load it with seqdeepipc.runtime)"


class CheckpointError(ValueError):
    """A file that exists but is not a readable checkpoint of the kind the caller asked for."""


class CheckpointNotFoundError(FileNotFoundError, ValueError):
    """No file at the path. Also a ValueError, so callers that report bad input catch one type."""


def load_checkpoint(
    path: str | Path,
    *,
    what: str = "a PyTorch checkpoint",
    require: Sequence[str] = (),
    purpose: str = "",
    remedy: str = DEFAULT_REMEDY,
    map_location: str | torch.device = "cpu",
) -> dict:
    """``torch.load(path, weights_only=True)`` of a dict, with errors that name the file.

    ``what``: the expected file as a noun phrase ("a training checkpoint (.ckpt)"); ``require``: the
    top-level keys the caller reads (``purpose`` says what for, e.g. "to resume training");
    ``remedy``: what to do about a file cut short or damaged.
    """
    path = Path(path)
    _check_is_file(path, what)
    size = path.stat().st_size
    if size == 0:
        raise CheckpointError(f"{path}: empty file (0 bytes); expected {what}. {_sentence(remedy)}")
    head = _read_head(path)
    if not (head.startswith(ZIP_MAGIC) or head.startswith(PICKLE_MAGIC)):
        # neither format torch.save writes: torch would fail with an arbitrary KeyError or IndexError
        raise CheckpointError(f"{path}: not a PyTorch file: it is {describe_bytes(head)}; expected {what}")
    try:
        with warnings.catch_warnings():  # torch's "dispatching to torch.jit.load": refused below instead
            warnings.filterwarnings("ignore", message=".*looks like a TorchScript archive")
            obj = torch.load(path, map_location=map_location, weights_only=True)
    except RuntimeError as err:
        if not _FILE_ERRORS.search(str(err)):
            raise
        problem, damaged = _runtime_problem(path, size, head, str(err))
        raise CheckpointError(_message(path, problem, what, remedy if damaged else "")) from err
    except pickle.UnpicklingError as err:
        raise CheckpointError(_message(path, _unpickling_problem(head, str(err)), what, "")) from err
    except EOFError as err:  # torch's legacy (non-zip) format, cut inside its pickle stream
        problem = f"truncated: its pickle stream ends early, after {size:,} bytes"
        raise CheckpointError(_message(path, problem, what, remedy)) from err
    except OSError as err:
        raise CheckpointError(f"{path}: cannot be read ({err.strerror or err}); expected {what}") from err
    if isinstance(obj, torch.jit.ScriptModule):  # torch < 2.6 hands a TorchScript archive to torch.jit.load
        raise CheckpointError(_message(path, _TORCHSCRIPT, what, ""))
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path}: expected {what}; it holds {_kind_of(obj)}, not a dict")
    check_keys(path, obj, require, purpose, what)
    return obj


def check_keys(path: str | Path, obj: dict, require: Sequence[str], purpose: str, what: str) -> None:
    """CheckpointError naming the file and every key of ``require`` the loaded dict lacks."""
    missing = [k for k in require if k not in obj]
    if missing:
        needed = f" needed {purpose}" if purpose else ""
        raise CheckpointError(
            f"{path}: lacks {_keys(missing)}{needed}; it has {_keys(list(obj)) or 'no keys'}; expected {what}"
        )


def describe_bytes(head: bytes) -> str:
    """What a file that begins with ``head`` is, in words ("a PNG image", "a text file starting '…'")."""
    for magic, kind in _MAGICS:
        if head.startswith(magic):
            return kind
    if len(head) >= 10 and head[8:10] == b'{"' and int.from_bytes(head[:8], "little") > 0:
        return "a safetensors file (read it with safetensors.torch.load_file, then torch.save the dict)"
    if head[257:262] == b"ustar":
        return "a tar archive (unpack it first)"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as err:  # a character cut by the 512-byte head is still text
        text = head[: err.start].decode("utf-8") if err.start >= len(head) - 3 else ""
    if not text or not all(c.isprintable() or c in "\t\r\n" for c in text):
        return f"an unknown binary format (first bytes {head[:8].hex(' ')})"
    if text.lstrip().lower().startswith(("<!doctype html", "<html")):
        return "an HTML page (a failed download?)"
    first = text.strip().splitlines()[0] if text.strip() else ""
    return f"a text file starting {first[:40]!r}"


# ------------------------------------------------------------------------------------------ internals
def _check_is_file(path: Path, what: str) -> None:
    if path.is_file():
        return
    if path.is_dir():
        inside = _listing(
            path, (f for p in ("*.ckpt", "*.pt", "*.pth", "checkpoints/*.ckpt") for f in path.glob(p))
        )
        hint = f" (it holds {inside})" if inside else ""
        raise CheckpointError(f"{path}: is a folder{hint}; expected {what}")
    if path.parent.is_dir():
        near = _listing(path.parent, path.parent.glob(f"*{path.suffix}")) if path.suffix else ""
        hint = f" (beside it: {near})" if near else ""
    else:
        hint = f" (no folder {path.parent})"
    raise CheckpointNotFoundError(f"{path}: no such file{hint}; expected {what}")


def _listing(base: Path, paths: Iterable[Path], limit: int = 5) -> str:
    names = sorted({p.relative_to(base).as_posix() for p in paths})
    return ", ".join(names[:limit]) + (" …" if len(names) > limit else "")


def _read_head(path: Path) -> bytes:
    try:
        with path.open("rb") as f:
            return f.read(HEAD_BYTES)
    except OSError as err:
        raise CheckpointError(f"{path}: cannot be read ({err.strerror or err})") from err


def _message(path: Path, problem: str, what: str, remedy: str) -> str:
    return f"{path}: {problem}; expected {what}." + (f" {_sentence(remedy)}" if remedy else "")


def _sentence(text: str) -> str:
    text = text.strip()
    return text[:1].upper() + text[1:] + ("" if text.endswith(".") else ".")


def _runtime_problem(path: Path, size: int, head: bytes, text: str) -> tuple[str, bool]:
    """The problem behind a RuntimeError of torch.load, and whether the file is damaged (vs foreign)."""
    newer = _NEWER.search(text)
    if newer:
        return (
            f"written by a newer PyTorch (file format version {newer[1]}; torch {torch.__version__} reads up "
            f"to {newer[2]}): load it with a newer torch",
            False,
        )
    if "TorchScript" in text:
        return _TORCHSCRIPT, False
    if "Invalid magic number" in text:  # a pickle, but not torch's legacy format
        return "a Python pickle, not a file torch.save wrote", False
    if "unexpected EOF" in text:  # torch's legacy (non-zip) format, cut short
        return (
            f"truncated: the file ends after {size:,} bytes, before its tensor data ({_first_line(text)})",
            True,
        )
    if not head.startswith(ZIP_MAGIC):
        return f"damaged ({_first_line(text)})", True
    if not zipfile.is_zipfile(path):  # no end-of-archive record: the tail of the file is gone
        expected = _tensor_bytes(path, head)
        of = (
            f" of at least {expected:,} (the size of the tensors it lists)"
            if expected and expected > size
            else ""
        )
        return (
            f"truncated: {size:,} bytes{of}, and the zip archive's central directory, written last, is missing",
            True,
        )
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except zipfile.BadZipFile as err:
        return f"damaged: its zip archive's central directory is unreadable ({err})", True
    if not any(n.endswith("/data.pkl") for n in names):
        return (
            f"a zip archive but not one torch.save wrote (no data.pkl; it holds {', '.join(names[:5])})",
            False,
        )
    return f"damaged inside its zip archive ({_first_line(text)})", True


def _unpickling_problem(head: bytes, text: str) -> str:
    detail = re.search(r"WeightsUnpickler error:\s*(.*?)(?: was not an allowed global|\n|$)", text)
    reason = detail[1].strip() if detail else _first_line(text)
    if head.startswith(ZIP_MAGIC) or reason.startswith("Unsupported global"):
        return (
            f"holds Python objects a weights-only load refuses ({reason}); only tensors and plain "
            "containers are read, e.g. what torch.save(model.state_dict()) writes"
        )
    return f"a Python pickle, not a file torch.save wrote ({reason})"


def _first_line(text: str) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    line = re.sub(r"^\[enforce fail at [^\]]*\]\s*\.?\s*", "", line)
    return line.split(". ")[0].rstrip(".")


def _tensor_bytes(path: Path, head: bytes) -> int | None:
    """Bytes of tensor data the archive's ``data.pkl`` (its first entry) lists, as far as the file holds
    it (a lower bound on the original size); None when it lists none.

    Walks the pickle's opcodes without running them: each storage is a persistent id
    ``('storage', <torch XStorage>, key, location, numel)``.
    """
    name_len, extra_len = int.from_bytes(head[26:28], "little"), int.from_bytes(head[28:30], "little")
    if not head[30 : 30 + name_len].endswith(b"data.pkl"):
        return None
    with path.open("rb") as f:
        f.seek(30 + name_len + extra_len)
        stream = f.read(16 << 20)  # data.pkl lists names and shapes only: small
    stack: list[Any] = []
    memo: dict[int, Any] = {}
    storages: dict[str, int] = {}
    mark = object()
    try:
        for op, arg, _ in pickletools.genops(stream):
            if op.name == "MARK":
                stack.append(mark)
            elif op.name in ("BINUNICODE", "SHORT_BINUNICODE", "BININT", "BININT1", "BININT2", "LONG1"):
                stack.append(arg)
            elif op.name == "GLOBAL":
                stack.append(str(arg).split(" ")[-1])
            elif op.name in ("BINPUT", "LONG_BINPUT") and stack:
                memo[arg] = stack[-1]
            elif op.name in ("BINGET", "LONG_BINGET"):
                stack.append(memo.get(arg))
            elif op.name == "TUPLE" and mark in stack:
                at = len(stack) - 1 - stack[::-1].index(mark)
                stack[at:] = [tuple(stack[at + 1 :])]
            elif op.name == "BINPERSID" and stack:
                pid = stack.pop()
                if isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage":
                    item = _ITEM_BYTES.get(pid[1])
                    if item is None or not isinstance(pid[4], int):
                        return None
                    storages[str(pid[2])] = pid[4] * item
    except ValueError:  # the pickle itself is cut: what it lists so far is still a lower bound
        pass
    return sum(storages.values()) if storages else None


def _kind_of(obj: Any) -> str:
    if isinstance(obj, torch.Tensor):
        return f"a single tensor of shape {tuple(obj.shape)}"
    return f"a {type(obj).__name__}"


def _keys(keys: Sequence[Any], limit: int = 8) -> str:
    shown = ", ".join(repr(k) for k in list(keys)[:limit])
    return shown + (" …" if len(keys) > limit else "")

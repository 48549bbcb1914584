"""The runtime's two file readers: YAML with PyYAML, PNG frames with OpenCV.

The robot's install is torch, numpy, PyYAML and OpenCV (docs/deploy.md); on a Jetson, NVIDIA's torch and
the JetPack's OpenCV. Both libraries are imported when a file is first read, not on ``import
seqdeepipc.runtime``: a robot that feeds the :class:`~seqdeepipc.runtime.navigator.Navigator` live frames
and a ``.json`` route never loads them.

- :func:`read_yaml_file`: the dataset's ``.yml`` files (``<route>_routepoint_list.yml``,
  ``meta/<stem>.yml``, ``dataset.yml``) by PyYAML's safe loader (its libyaml build when present, as
  ``seqdeepipc.data.layout`` reads them).
- :func:`read_rgb`: a colour frame exactly as the data module reads it (``seqdeepipc.data.route``):
  ``cv2.imread(path, cv2.IMREAD_COLOR)`` then BGR -> RGB, so H x W x 3 uint8 in **RGB** order; grey is
  copied to the three channels, alpha dropped, 16-bit samples cut to their high byte.

A file that is missing, damaged or of the wrong kind raises an error that names it and says what is wrong
(:class:`~seqdeepipc.errors.InputError`, or ``FileNotFoundError`` for a missing one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from seqdeepipc.errors import InputError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# import name -> (what the reader needs it for, its pip name)
LIBRARIES = {"yaml": ("PyYAML", "pyyaml"), "cv2": ("OpenCV", "opencv-python-headless")}


def _library(name: str, path: Path):
    """The module ``name`` (yaml or cv2), or an ImportError that says which file needed it and what to install."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        label, pip_name = LIBRARIES[name]
        raise ImportError(
            f"{path}: reading it needs {label}, which is not installed; the robot's install is torch, numpy, "
            f"PyYAML and OpenCV: pip install {pip_name} (a Jetson: the JetPack's python3-opencv), "
            "see docs/deploy.md"
        ) from None


def _yaml_problem(exc: Exception) -> str:
    """PyYAML's error as ``line L, column C: what`` (one line; its own text spans several)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(exc).split())
    context = getattr(exc, "context", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}"
    return f"{where}: {context + ', ' if context else ''}{problem}"


def read_yaml_file(path: str | Path) -> Any:
    """A YAML file's value by PyYAML's safe loader; errors name the file (and the line) and say what is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read as text ({e})") from None
    yaml = _library("yaml", path)
    try:
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML ({_yaml_problem(e)})") from None


def read_rgb(path: str | Path) -> np.ndarray:
    """A colour frame as H x W x 3 uint8 RGB, decoded by OpenCV as the data module does (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing rgb file")
    cv2 = _library("cv2", path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise InputError(f"{path}: rgb: cannot decode ({_what_file(path)}); expected an 8-bit colour PNG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _what_file(path: Path) -> str:
    """What a file OpenCV could not decode looks like: its size and whether it is a PNG at all."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(len(PNG_SIGNATURE))
    if head != PNG_SIGNATURE:
        return f"not a PNG file: no PNG signature, {size} bytes"
    return f"a damaged PNG file, {size} bytes: truncated or corrupt?"

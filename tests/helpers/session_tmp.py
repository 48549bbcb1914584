"""What the xdist workers of one test run share: the session's temporary folder and a file lock on it."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path


def session_folder(tmp_path_factory) -> Path:
    """The session's temporary folder, the same for every xdist worker of the run (their own folders,
    ``<basetemp>/popen-gw0`` and so on, lie in it); without xdist the basetemp itself."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (made if missing): one worker at a time builds what it guards."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)

"""Shared fixtures: hand-made tiny routes and a tiny synthetic dataset (built once per session)."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):  # make test runs one worker per core: one torch thread each
    os.environ["OMP_NUM_THREADS"] = "1"  # and for the commands the tests start
    import torch

    torch.set_num_threads(1)

from helpers import fake_data
from helpers.session_tmp import locked, session_folder
from seqdeepipc.data.windows import WindowParams

# Sampling small enough for routes of a dozen frames: windows start at 1, current = start + (K-1),
# waypoints at current + 1, current + 2.
SMALL = dict(seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1)


@pytest.fixture
def small_params():
    """WindowParams factory with the SMALL gaps (override any field)."""

    def make(**kw) -> WindowParams:
        return WindowParams(**{**SMALL, **kw})

    return make


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """An empty dataset root."""
    return tmp_path / "data"


@pytest.fixture
def write_route(root: Path):
    """``write_route(split, name, n_frames, **kw)`` into the test's root (see tests/helpers/fake_data.py)."""

    def write(split: str, name: str, n_frames: int, **kw) -> Path:
        return fake_data.write_route(root, split, name, n_frames, **kw)

    return write


SYNTHETIC_KW = dict(routes=(2, 1, 1), frames=45, size=(64, 32), seed=0, workers=1, progress=False)


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory) -> Path:
    """A tiny dataset written by the synthetic generator (2/1/1 routes of 45 frames, 64x32), once per run:
    the first xdist worker to ask writes it, the others wait for it (the packed caches the tests then build
    in it take turns on their own lock, as parallel training jobs do)."""
    from seqdeepipc.synthetic import generate

    folder = session_folder(tmp_path_factory) / "synthetic"
    out = folder / "data"
    with locked(folder / ".lock"):
        if not (folder / "written").is_file():
            shutil.rmtree(out, ignore_errors=True)  # what a worker that died while writing left
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                generate(out, **SYNTHETIC_KW)
            (folder / "written").write_text("")
    return out


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread for a test module (``pytestmark = pytest.mark.usefixtures("one_thread")``): tiny
    inputs on a shared 2-core machine cost 5-10x less CPU on one intra-op thread than on two spinning."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def export_root(tmp_path_factory) -> Path:
    """Where ``test_export.exported`` keeps the exported networks, shared by the export and runtime tests.
    In the session's folder, so that each network is exported once per run whichever xdist worker runs which
    of those test files (``exported`` locks and marks what is done)."""
    return session_folder(tmp_path_factory) / "exported"

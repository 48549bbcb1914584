"""``python -m seqdeepipc.export.selfcheck``, make runtime-check's first step: a synthetic test route the
runtime reads as the data side does and a net file the export takes; kept when its settings are the same,
rewritten when not; bad settings are input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from seqdeepipc.config import compose_app
from seqdeepipc.errors import InputError, input_error
from seqdeepipc.export.selfcheck import main, prepare


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    out = tmp_path_factory.mktemp("runtime-check")
    return out, prepare(out, frames=6)


def test_prepare_writes_a_route_the_runtime_reads_and_a_net_file(prepared):
    from seqdeepipc.data.route import Route
    from seqdeepipc.nets import proposed_model
    from seqdeepipc.nets.checkpoints import load_net
    from seqdeepipc.runtime.recording import RecordedRoute, recorded_frame_rate

    out, files = prepared
    assert files.data == out / "data" and files.net_file == out / "net.pt"
    assert files.route.parent == out / "data" / "test_routes"
    recorded, full = RecordedRoute.load(files.route), Route.load(files.route)
    assert recorded.n_frames == 6 and recorded.stems == list(full.stems)
    assert recorded_frame_rate(files.route) == 4.0  # the export's net_file.frame_rate_hz in the Makefile
    rgb = recorded.rgb(0)
    assert rgb.shape == (32, 64, 3) and rgb.dtype == np.uint8
    assert recorded.cloud(0, expected_hw=rgb.shape[:2]).shape == (32, 64, 3)
    net = load_net(files.net_file)
    assert net.name == proposed_model()
    assert prepare(out, frames=6).net_file == files.net_file  # the same seed: the same initial weights
    rebuilt = load_net(files.net_file).state_dict()
    assert all(torch.equal(v, rebuilt[k]) for k, v in net.state_dict().items())


def test_prepare_keeps_the_same_dataset_and_rewrites_another(prepared):
    out, files = prepared
    meta = files.data / "dataset.yml"
    before = meta.stat().st_mtime_ns
    prepare(out, frames=6)
    assert meta.stat().st_mtime_ns == before
    again = prepare(out, frames=4)
    assert meta.stat().st_mtime_ns != before and len(list((again.route / "meta").glob("*.yml"))) == 4
    prepare(out, frames=6)  # back to the module's settings


@pytest.mark.parametrize(
    "options, message",
    [
        ({"frames": 0}, "frames=0: expected at least 1"),
        ({"input_size": "32"}, r"input_size='32': expected a size H x W"),
        ({"frame_size": (1, 64)}, r"frame_size=\(1, 64\): must be at least 2x2"),
    ],
)
def test_bad_settings_are_input_errors(tmp_path, options, message):
    with pytest.raises(InputError, match=message) as info:
        prepare(tmp_path, **options)
    assert input_error(info.value) is info.value
    assert not (tmp_path / "data").exists()


def test_the_command_composes_and_prints_the_paths(prepared, capsys):
    out, files = prepared
    cfg = compose_app("export.selfcheck", [f"out={out}", "frames=6"])
    assert cfg.input_size == "32x64" and cfg.frame_size == "32x64" and cfg.seed == 0
    main(cfg)
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == {"net_file": str(files.net_file), "route": str(files.route), "data": str(files.data)}

"""The dataset viewer: it draws exactly the loader's tensors, writes PNGs and GIFs, shows predictions."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
from PIL import Image

from seqdeepipc import cli
from seqdeepipc.config import compose_app
from seqdeepipc.data import layout
from seqdeepipc.data.view import (
    COLUMNS,
    draw_window,
    labels_bev,
    panel_arrays,
    parse_windows,
    pick_windows,
    predict,
    projector_extent,
    setup,
    view,
)
from seqdeepipc.nets import build_net
from seqdeepipc.nets.bundle import load

pytestmark = pytest.mark.usefixtures("one_thread")  # conftest: tiny nets run faster on one thread

SIZE = (32, 64)  # H, W: the synthetic fixture's native size, a multiple of 32 for the nets


@pytest.fixture(scope="module")
def small(synthetic_root):
    """The viewer's setup of the synthetic test split at 32 x 64, default (paper) options."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return setup(synthetic_root, "test", input_size=SIZE)


@pytest.fixture(scope="module")
def checkpoint(synthetic_root, tmp_path_factory) -> Path:
    """A minimal training-style checkpoint of an untrained Seq-DeepIPC: K = 2 and the authors' points."""
    torch.manual_seed(0)
    net = build_net("seq_deepipc", bev_rows=SIZE[0], bev_cols=SIZE[1])
    spec = dict(
        seq_len=2, seq_gap=3, wp_gap=5, n_waypoints=5, bearing_gap=5, input_size=list(SIZE), control_dim=3
    )
    ckpt = {
        "state_dict": {"net." + k: v for k, v in net.state_dict().items()},
        "seqdeepipc": {
            "version": 1,
            "net_name": "seq_deepipc",
            "net_config": net.config,
            "input_spec": spec,
            "config": {
                "data": {"invalid_points": "authors", "speed_unit": "authors_kmh_x25", "num_workers": 7},
                "variant": {"name": "authors", "bev_grid": "paper"},
            },
        },
    }
    path = tmp_path_factory.mktemp("ckpt") / "last.ckpt"
    torch.save(ckpt, path)
    return path


def route_of(s) -> tuple[str, np.ndarray]:
    ix = s.dataset.index
    return ix.routes[0], np.flatnonzero(ix.route == 0)


# ------------------------------------------------------------------------------------------ panels


def test_panels_are_exactly_the_loaders_batch(small):
    batch = next(iter(small.datamodule.test_dataloader()))  # the loader: DataLoader + collate
    arrays = panel_arrays(small.dataset[0], small.projector)
    np.testing.assert_array_equal(arrays["rgb"], batch["rgb"][0].permute(0, 2, 3, 1).numpy())
    assert arrays["rgb"].dtype == np.uint8 and arrays["rgb"].shape == (3, *SIZE, 3)
    np.testing.assert_array_equal(arrays["seg"], batch["seg"][0].numpy())
    np.testing.assert_array_equal(arrays["depth"], batch["depth"][0, :, 0].numpy())  # NaN == NaN here
    assert np.isnan(arrays["depth"]).any()  # paper variant: invalid points stay NaN
    for key in ("waypoints", "route_points", "control", "speed"):
        np.testing.assert_array_equal(arrays[key], batch[key][0].numpy())
    assert arrays["command"] == int(batch["command"][0])
    assert arrays["meta"] == batch["meta"][0]
    assert arrays["waypoints"].shape == (5, 2) and arrays["control"].shape == (3,)


def test_bev_panel_is_the_floor_grid_of_the_labels(small):
    """Independent splat: paper grid, forward (0, 16], lateral [-16, 16], the input's 32 x 64 cells."""
    sample = small.dataset[2]
    arrays = panel_arrays(sample, small.projector)
    rows, cols = SIZE
    assert (small.projector.grid, small.projector.rows, small.projector.cols) == ("paper", rows, cols)
    expected = np.zeros((3, 20, rows, cols), np.float32)
    for k in range(3):
        lat = sample["points"][k, 0].numpy().astype(np.float64).ravel()
        fwd = sample["points"][k, 1].numpy().astype(np.float64).ravel()
        label = sample["seg"][k].numpy().ravel()
        ok = np.isfinite(lat) & np.isfinite(fwd) & (fwd > 0) & (fwd <= 16) & (np.abs(lat) <= 16)
        i = np.minimum(np.floor(fwd[ok] / (16 / rows)), rows - 1).astype(int)
        j = np.minimum(np.floor((lat[ok] + 16) / (32 / cols)), cols - 1).astype(int)
        expected[k, label[ok], rows - 1 - i, j] = 1.0
    np.testing.assert_array_equal(arrays["bev"], expected)
    assert expected.sum() > 100
    # display: the first occupied class of each cell, 0 where empty
    first = np.where(expected.any(1), expected.argmax(1), 0)
    np.testing.assert_array_equal(arrays["bev_labels"], first)
    assert projector_extent(small.projector) == (-16.0, 16.0, 0.0, 16.0)


def test_defaults_are_the_training_defaults(synthetic_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paper = setup(synthetic_root, "val")
        authors = setup(synthetic_root, "val", seq=1, variant="authors")
    dm = paper.datamodule
    assert (dm.params.seq_len, dm.params.seq_gap, dm.params.wp_gap, dm.params.n_waypoints) == (3, 3, 5, 5)
    assert dm.input_size == (128, 256) and dm.invalid_points == "nan" and dm.params.speed_unit == "mps"
    assert (paper.projector.grid, paper.projector.rows, paper.projector.cols) == ("paper", 128, 256)
    assert (
        paper.log_dir == Path(os.environ.get("SEQDEEPIPC_ROOT") or Path.cwd()) / "logs" and paper.net is None
    )
    assert authors.datamodule.params.seq_len == 1 and authors.datamodule.invalid_points == "authors"
    assert (authors.projector.grid, authors.projector.lateral_m) == ("authors", 8.0)


# ------------------------------------------------------------------------------------------ windows


def test_window_selection():
    assert pick_windows(9, parse_windows("3"), "r") == [0, 4, 8]
    assert pick_windows(9, parse_windows(20), "r") == list(range(9))
    assert pick_windows(9, parse_windows("all"), "r") == list(range(9))
    assert pick_windows(9, parse_windows("7,"), "r") == [7]
    assert pick_windows(9, parse_windows("5,1,5"), "r") == [5, 1]
    with pytest.raises(ValueError, match=r"route r has 9 windows \(0\.\.8\); \[9\] out of range"):
        pick_windows(9, parse_windows("2,9"), "r")
    with pytest.raises(ValueError, match=r"windows='x': expected a count \(8\), window indices"):
        parse_windows("x")
    with pytest.raises(ValueError, match="count must be >= 1"):
        parse_windows("0")


def test_arguments_are_key_value(capsys):
    cfg = compose_app(
        "data.view", ["root=data/x", "route=a,b", "indices=2", "size=32x64", "progress=false", "seq=2"]
    )
    assert cfg.root == "data/x" and list(cfg.route) == ["a", "b"] and list(cfg.indices) == [2]
    assert cfg.size == "32x64" and cfg.progress is False and cfg.seq == 2 and cfg.windows == 8
    assert cli.run("data.view", ["root=data/x", "rout=a"]) == 2
    assert "rout=a: no such key; the keys are root, route, split, seq" in capsys.readouterr().err
    assert cli.run("data.view", ["root=data/x", "size=32"]) == 2
    assert "size='32': expected a size H x W" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ files


def test_writes_a_png_per_window_and_a_gif_per_route(synthetic_root, small, tmp_path):
    route, idx = route_of(small)
    n = len(idx)
    result = view(synthetic_root, windows=2, out=tmp_path, input_size=SIZE, progress=False, dpi=50)
    stems = [small.dataset.index.stems[0][int(small.dataset.index.current[idx[w]])] for w in (0, n - 1)]
    expected = [tmp_path / "test" / route / f"w{w:04d}_{stem}.png" for w, stem in zip((0, n - 1), stems)]
    assert result.windows == {route: [0, n - 1]}
    assert result.pngs == expected and result.gifs == [tmp_path / "test" / f"{route}.gif"]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.*")) == sorted(
        p.relative_to(tmp_path) for p in expected + result.gifs
    )
    for png in expected:
        assert png.stat().st_size > 20_000
        with Image.open(png) as im:
            w, h = im.size
            assert w > 400 and h > 150
    with Image.open(result.gifs[0]) as gif:
        assert gif.n_frames == 2 and gif.size == (w, h)


def test_checkpoint_sets_the_windows_and_adds_predictions(synthetic_root, checkpoint, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = setup(synthetic_root, "test", ckpt=checkpoint)
    # the checkpoint's K, input size and data options, not the viewer's defaults
    assert s.datamodule.params.seq_len == 2 and s.datamodule.input_size == SIZE
    assert s.datamodule.invalid_points == "authors" and s.datamodule.params.speed_unit == "authors_kmh_x25"
    assert s.projector is next(m for m in s.net.modules() if type(m).__name__ == "BevProjector")
    sample = s.dataset[1]
    assert sample["rgb"].shape[0] == 2 and not torch.isnan(sample["depth"]).any()

    arrays = panel_arrays(sample, s.projector, predict(s.net, sample))
    reference = load(checkpoint)  # independently loaded
    with torch.no_grad():
        batch = {k: v[None] for k, v in sample.items() if k != "meta"}
        out = reference(batch)
    np.testing.assert_array_equal(arrays["pred_seg"], out["seg"][0].argmax(1).numpy())
    np.testing.assert_allclose(arrays["pred_depth"], out["depth"][0, :, 0].numpy(), rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(arrays["pred_bev"], out["bev"][0].numpy())
    np.testing.assert_allclose(arrays["pred_waypoints"], out["waypoints"][0].numpy(), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(arrays["pred_control"], out["control"][0].numpy(), rtol=1e-6, atol=1e-7)
    assert np.abs(arrays["pred_waypoints"]).sum() > 0

    fig = plt.figure(figsize=(12, 4))
    axes = draw_window(fig, arrays, projector_extent(s.projector), "t")
    titles = {ax.get_title() for ax in fig.axes}
    assert {name for name, _, _ in COLUMNS} <= titles  # 4 target + 3 prediction columns
    assert len([k for k in axes if "/" in k]) == 2 * len(COLUMNS)
    legend = [t.get_text() for t in axes["control"].get_legend().get_texts()]
    assert legend == ["true", "head (pred)"]
    plan_lines = [t.get_text() for t in axes["plan"].get_legend().get_texts()]
    assert "waypoints (pred)" in plan_lines
    plt.close(fig)

    result = view(synthetic_root, ckpt=checkpoint, windows="1,", out=tmp_path, progress=False, dpi=40)
    assert [p.name for p in result.pngs] == [f"w0001_{sample['meta']['stem']}.png"]
    assert result.pngs[0].stat().st_size > 10_000
    with pytest.raises(ValueError, match=r"seq=3 conflicts with .*last.ckpt: input_spec.seq_len = 2"):
        setup(synthetic_root, "test", seq=3, ckpt=checkpoint)


def test_predictions_show_only_what_the_net_has(small):
    """AIM-MT: seg, depth, waypoints, no BEV (its BEV panel projects the predicted labels), no control."""
    torch.manual_seed(0)
    net = build_net("aim_mt").eval()
    sample = small.dataset[0]
    pred = predict(net, sample)
    arrays = panel_arrays(sample, small.projector, pred)
    assert {k for k in arrays if k.startswith("pred_")} == {
        "pred_seg", "pred_depth", "pred_bev", "pred_bev_labels", "pred_waypoints"
    }  # fmt: skip
    np.testing.assert_array_equal(
        arrays["pred_bev"], labels_bev(small.projector, pred["seg"].argmax(1), sample["points"])
    )
    fig = plt.figure(figsize=(12, 4))
    axes = draw_window(fig, arrays, projector_extent(small.projector), "t")
    assert [t.get_text() for t in axes["control"].get_legend().get_texts()] == ["true"]
    assert "BEV (pred labels)" in {ax.get_title() for ax in fig.axes}
    plt.close(fig)


# ------------------------------------------------------------------------------------------ errors


def test_unknown_route_lists_the_available_ones(synthetic_root, small):
    test_route, _ = route_of(small)
    train_route = next(r for r in layout.route_names(synthetic_root, "train") if r != test_route)
    with pytest.raises(ValueError) as err:
        view(synthetic_root, route=["nope", train_route], input_size=SIZE, progress=False)
    text = str(err.value)
    assert (
        f"route=nope,{train_route}: not in {synthetic_root / 'test_routes'}; available: {test_route}" in text
    )
    assert f"{train_route} is in split=train" in text


def test_bad_root(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="dataset root not found"):
        setup(tmp_path / "missing")
    (tmp_path / "val_routes").mkdir()
    with pytest.raises(FileNotFoundError, match=r"test_routes: no such folder; .*\(found: val\)"):
        setup(tmp_path, "test")
    assert cli.run("data.view", [f"root={tmp_path}", "split=train"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("seqdeepipc.data.view: error: ") and "train_routes: no such folder" in line


def test_runs_as_a_module(synthetic_root, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli.run("data.view", [f"root={synthetic_root}", "route=nope"]) == 2
    assert "route=nope: not in" in capsys.readouterr().err

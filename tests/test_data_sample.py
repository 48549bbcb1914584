"""``WindowDataset.__getitem__``: the docs/batch.md schema, conversions, the two switches, bad frame files."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from seqdeepipc.data import layout
from seqdeepipc.data.windows import (
    AUTHORS_DEPTH_RANGE_M,
    DEPTH_RANGE_M,
    WindowDataset,
    WindowParams,
    cloud_to_points_depth,
    collate,
    nearest_indices,
)

N_FOR_K = {1: 31, 2: 34, 3: 37}  # one window each with the default gaps


def _one_window_dataset(root, write_route, k=3, input_size=(2, 4), **kw):
    write_route("train", "r0", N_FOR_K[k], **kw.pop("route", {}))
    return WindowDataset(root, "train", WindowParams(seq_len=k), input_size=input_size, **kw)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("control_dim", [3, 4])
def test_schema_keys_shapes_dtypes(root, write_route, k, control_dim):
    ds = _one_window_dataset(root, write_route, k, input_size=(32, 64), control_dim=control_dim,
                             route={"hw": (8, 16)})  # fmt: skip
    assert len(ds) == 1
    s = ds[0]
    expected = {
        "rgb": ((k, 3, 32, 64), torch.uint8),
        "points": ((k, 2, 32, 64), torch.float32),
        "depth": ((k, 1, 32, 64), torch.float32),
        "seg": ((k, 32, 64), torch.int64),
        "route_points": ((2, 2), torch.float32),
        "speed": ((1,), torch.float32),
        "command": ((), torch.int64),
        "waypoints": ((5, 2), torch.float32),
        "control": ((control_dim,), torch.float32),
    }
    assert set(s) == set(expected) | {"meta"}
    for key, (shape, dtype) in expected.items():
        assert tuple(s[key].shape) == shape, key
        assert s[key].dtype == dtype, key
    cur = 5 + (k - 1) * 3
    assert s["meta"] == {
        "route": "r0",
        "stem": f"{cur:05d}",
        "frame": cur,
        "frames": [f"{5 + 3 * j:05d}" for j in range(k)],
        "lat": pytest.approx(float(ds.index.lat[0])),
        "lon": pytest.approx(137.41),
        "bearing": pytest.approx(0.0, abs=1e-9),
        "split": "train",
    }
    # the input frames are the right ones, the last is the current: R channel = frame index
    assert s["rgb"][:, 0, 0, 0].tolist() == [5 + 3 * j for j in range(k)]
    assert s["seg"][:, 0, 0].tolist() == [(5 + 3 * j) % 19 + 1 for j in range(k)]
    np.testing.assert_allclose(
        s["control"].numpy(), [cur / 100, 0.5, -cur / 100, 0.0][:control_dim], rtol=1e-6
    )


def test_rgb_channel_order_pure_red_stays_red(root, write_route):
    def red(i, hw):
        img = np.zeros((*hw, 3), np.uint8)
        img[..., 0] = 255  # RGB red; the fake writer stores it as BGR like any cv2 PNG
        return img

    s = _one_window_dataset(root, write_route, 1, route={"rgb": red})[0]
    assert (s["rgb"][0, 0] == 255).all() and (s["rgb"][0, 1:] == 0).all()


def test_seg_plus_one_wraps_ignore_to_none(root, write_route):
    def seg(i, hw):
        return np.array([[0, 5, 18, 255]], np.uint8).repeat(hw[0], 0).repeat(hw[1] // 4, 1)

    s = _one_window_dataset(root, write_route, 1, input_size=(4, 8), route={"seg": seg})[0]
    assert s["seg"][0, 0].tolist() == [1, 1, 6, 6, 19, 19, 0, 0]


def test_three_channel_seg_uses_the_first_decoded_channel(root, write_route):
    route_dir = _one_window_dataset(root, write_route, 1).root / "train_routes" / "r0"
    img = np.zeros((4, 8, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 7, 200, 201  # B = 7 (cv2 order), as the authors read it
    cv2.imwrite(str(layout.seg_file(route_dir, "00005")), img)
    ds = WindowDataset(root, "train", WindowParams(seq_len=1), input_size=(2, 4))
    assert (ds[0]["seg"] == 8).all()


CLOUD_PIXELS = np.array(
    [
        [[3.0, 4.0, 0.0], [60.0, 0.0, 0.0], [np.nan, np.nan, np.nan], [np.inf, np.inf, np.inf]],
        [[-np.inf, -np.inf, -np.inf], [np.inf, np.nan, -np.inf], [1.0, -2.0, 2.0], [3.0, np.nan, 1.0]],
    ],
    np.float32,
)


def test_points_and_depth_nan_mode():
    points, depth = cloud_to_points_depth(CLOUD_PIXELS, "nan")
    x, z, d = points[0], points[1], depth[0]
    assert (x[0, 0], z[0, 0], d[0, 0]) == (-4.0, 3.0, pytest.approx(5.0 / 40.0))
    assert (x[0, 1], z[0, 1], d[0, 1]) == (0.0, 60.0, 1.0)  # clipped range
    assert (x[1, 2], z[1, 2], d[1, 2]) == (2.0, 1.0, pytest.approx(3.0 / 40.0))
    invalid = [(0, 2), (0, 3), (1, 0), (1, 1), (1, 3)]  # any non-finite coordinate: the whole pixel
    for r, c in invalid:
        assert math.isnan(x[r, c]) and math.isnan(z[r, c]) and math.isnan(d[r, c]), (r, c)
    assert np.isfinite(d).sum() == 3


def test_points_and_depth_authors_mode():
    points, depth = cloud_to_points_depth(CLOUD_PIXELS, "authors", AUTHORS_DEPTH_RANGE_M)
    x, z, d = points[0], points[1], depth[0]
    assert np.isfinite(points).all() and np.isfinite(depth).all()
    assert (x[0, 2], z[0, 2], d[0, 2]) == (0.0, 0.0, 0.0)  # nan -> 0
    m = np.float32(39.99999)
    assert (x[0, 3], z[0, 3], d[0, 3]) == (-m, m, 1.0)  # +inf -> 39.99999, range clipped
    assert (x[1, 0], z[1, 0]) == (np.float32(-0.2), np.float32(0.2))  # -inf -> 0.2
    assert d[1, 0] == pytest.approx(math.sqrt(3 * 0.2**2) / 39.99999, rel=1e-6)
    assert (x[1, 1], z[1, 1]) == (0.0, m)  # mixed: per coordinate
    assert d[1, 1] == pytest.approx(min(1.0, math.hypot(39.99999, 0.2) / 39.99999))
    assert d[0, 0] == pytest.approx(5.0 / 39.99999, rel=1e-7)
    assert x[1, 3] == 0.0 and z[1, 3] == 3.0


def test_depth_range_constant():
    assert DEPTH_RANGE_M == 40.0 and AUTHORS_DEPTH_RANGE_M == 39.99999


@pytest.mark.parametrize("mode", ["nan", "authors"])
def test_dataset_cloud_matches_an_independent_cv2_resize(root, write_route, mode):
    rng = np.random.default_rng(0)
    raw = {}

    def cloud(i, hw):
        c = rng.uniform(-30, 30, size=(*hw, 3)).astype(np.float32)
        c[rng.random(hw) < 0.2] = np.nan
        c[rng.random(hw) < 0.05] = np.inf
        raw[i] = c
        return c

    ds = _one_window_dataset(root, write_route, 1, input_size=(5, 7), invalid_points=mode,
                             route={"hw": (9, 13), "cloud": cloud})  # fmt: skip
    s = ds[0]
    ref = cv2.resize(raw[5], (7, 5), interpolation=cv2.INTER_NEAREST)
    points, depth = cloud_to_points_depth(ref, mode)
    np.testing.assert_array_equal(s["points"][0].numpy(), points)
    np.testing.assert_array_equal(s["depth"][0].numpy(), depth)
    assert s["points"].dtype == torch.float32


@pytest.mark.parametrize("src, dst", [(720, 128), (1280, 256), (7, 3), (4, 9), (5, 5)])
def test_nearest_indices_equal_cv2(src, dst):
    img = np.arange(src, dtype=np.float32)[:, None].repeat(2, 1)
    ref = cv2.resize(img, (2, dst), interpolation=cv2.INTER_NEAREST)[:, 0]
    assert nearest_indices(src, dst).tolist() == ref.astype(int).tolist()


def test_collate_stacks_tensors_and_keeps_meta_list(root, write_route):
    write_route("train", "r0", 33)
    ds = WindowDataset(root, "train", WindowParams(seq_len=1), input_size=(2, 4))
    batch = collate([ds[0], ds[1], ds[2]])
    assert batch["rgb"].shape == (3, 1, 3, 2, 4) and batch["command"].shape == (3,)
    assert batch["speed"].shape == (3, 1) and batch["route_points"].shape == (3, 2, 2)
    assert [m["stem"] for m in batch["meta"]] == ["00005", "00006", "00007"]
    with pytest.raises(ValueError, match="at least one sample"):
        collate([])


def test_index_out_of_range(root, write_route):
    ds = _one_window_dataset(root, write_route, 1)
    with pytest.raises(IndexError, match="window 1 out of range for 1"):
        ds[1]


# ---------------------------------------------------------------------------------------------
# bad frame files met while loading a sample (the index was built before they broke)
# ---------------------------------------------------------------------------------------------
def _broken(root, write_route, breaker):
    ds = _one_window_dataset(root, write_route, 1)
    breaker(root / "train_routes" / "r0")
    return ds


def test_corrupt_png_names_file(root, write_route):
    ds = _broken(root, write_route, lambda d: layout.rgb_file(d, "00005").write_bytes(b"\x89PNG garbage"))
    with pytest.raises(ValueError, match=r"rgb/00005\.png: rgb: cannot decode; expected an 8-bit colour PNG"):
        ds[0]


@pytest.mark.parametrize(
    "file, keep, message",
    [
        (layout.seg_file, 40, r"map/00005\.png: seg: cannot decode"),
        (layout.cloud_file, 150, r"cld_interp/00005\.npy: cloud: cannot read as \.npy"),
    ],
    ids=["png", "npy"],
)
def test_truncated_file_is_named(root, write_route, file, keep, message):
    def truncate(d):
        p = file(d, "00005")
        p.write_bytes(p.read_bytes()[:keep])

    ds = _broken(root, write_route, truncate)
    with pytest.raises(ValueError, match=message):
        ds[0]


def test_missing_frame_file_names_file(root, write_route):
    ds = _broken(root, write_route, lambda d: layout.cloud_file(d, "00005").unlink())
    with pytest.raises(FileNotFoundError, match=r"00005\.npy: missing cloud file"):
        ds[0]


@pytest.mark.parametrize(
    "array, message",
    [
        (
            np.zeros((3, 5, 3), np.float32),
            r"cloud: shape \(3, 5, 3\); expected \(4, 8\) x 3 like the frame's rgb",
        ),
        (
            np.zeros((4, 8), np.float32),
            r"cloud: expected an H x W x 3 float array \(XYZ\), got dtype float32 shape",
        ),
        (np.zeros((4, 8, 3), np.int32), r"got dtype int32"),
    ],
)
def test_wrong_cloud_shape_or_dtype(root, write_route, array, message):
    ds = _broken(root, write_route, lambda d: np.save(layout.cloud_file(d, "00005"), array))
    with pytest.raises(ValueError, match=message):
        ds[0]


def test_wrong_seg_shape(root, write_route):
    ds = _broken(
        root, write_route, lambda d: cv2.imwrite(str(layout.seg_file(d, "00005")), np.zeros((4, 9), np.uint8))
    )
    with pytest.raises(ValueError, match=r"seg: shape \(4, 9\); expected \(4, 8\) like the frame's rgb"):
        ds[0]


def test_unknown_class_id(root, write_route):
    bad = np.zeros((4, 8), np.uint8)
    bad[0, 0], bad[1, 1] = 42, 19
    ds = _broken(root, write_route, lambda d: cv2.imwrite(str(layout.seg_file(d, "00005")), bad))
    with pytest.raises(
        ValueError, match=r"seg: class ids \[19, 42\] found; expected Cityscapes trainIds 0\.\.18 or 255"
    ):
        ds[0]


def test_constructor_refuses_bad_switches(root, write_route):
    write_route("train", "r0", 31)
    with pytest.raises(ValueError, match="control_dim must be 3"):
        WindowDataset(root, "train", WindowParams(seq_len=1), control_dim=2)
    with pytest.raises(ValueError, match="invalid_points must be one of"):
        WindowDataset(root, "train", WindowParams(seq_len=1), invalid_points="zero")

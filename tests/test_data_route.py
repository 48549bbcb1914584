"""Route loading and validation: every problem found, named by file, field and expected form."""

from __future__ import annotations

import re

import numpy as np
import pytest

from helpers import fake_data
from seqdeepipc.data import layout
from seqdeepipc.data.route import DataError, Problem, Route, inspect_route
from seqdeepipc.data.windows import WindowDataset


def _edit_meta(route_dir, stem, **changes):
    path = layout.meta_file(route_dir, stem)
    meta = layout.read_yaml(path)
    for key, value in changes.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    layout.write_yaml(path, meta)
    return path


def _messages(route_dir) -> list[str]:
    _, problems = inspect_route(route_dir)
    return [str(p) for p in problems]


def test_clean_route_loads_with_arrays(write_route):
    d = write_route("train", "r0", 6)
    r = Route.load(d, "train")
    assert r.name == "r0" and r.split == "train" and r.n_frames == 6
    assert r.stems == ("00000", "00001", "00002", "00003", "00004", "00005")
    assert r.positions.shape == (6, 3) and r.quaternions.shape == (6, 4)
    assert r.latlon.shape == (6, 2) and r.ctrl.shape == (6, 4)
    np.testing.assert_allclose(r.positions[:, 0], np.arange(6.0))
    np.testing.assert_allclose(r.yaw, 0.0)
    assert r.rp_lats.size == 2  # route_point entries + last_point
    assert inspect_route(d)[1] == []


def test_yaw_from_quaternions(write_route):
    yaws = np.array([0.0, 0.5, -1.0, 3.0])
    d = write_route("train", "r0", 4, yaws=yaws)
    np.testing.assert_allclose(Route.load(d).yaw, yaws, atol=1e-12)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("ctrl_lxy_rxy", None, r"00002\.yml: ctrl_lxy_rxy: missing; expected a list of 4 numbers"),
        ("local_position_xyz", [1.0, 2.0], r"local_position_xyz: expected a list of 3 numbers, got 2"),
        (
            "global_position_latlon",
            [34.7, "east"],
            r"global_position_latlon: expected a list of 2 numbers, got non-numeric 'east'",
        ),  # noqa: E501
        ("global_position_latlon", 34.7, r"expected a list of 2 numbers, got float 34\.7"),
        (
            "local_position_xyz",
            [float("nan"), 0.0, 0.0],
            r"local_position_xyz: expected 3 finite numbers, got nan",
        ),
        ("ctrl_lxy_rxy", [0.0, float("inf"), 0.0, 0.0], r"ctrl_lxy_rxy: expected 4 finite numbers, got inf"),
        ("ctrl_lxy_rxy", [0.0, 1.5, 0.0, 0.0], r"ctrl_lxy_rxy: expected values in \[-1, 1\]"),
        (
            "local_orientation_xyzw",
            [0.0, 0.0, 0.0, 0.0],
            r"local_orientation_xyzw: expected a unit quaternion",
        ),
        (
            "global_position_latlon",
            [134.7, 10.0],
            r"global_position_latlon: expected \[lat, lon\] in degrees",
        ),
    ],
)
def test_bad_meta_values(write_route, key, value, message):
    d = write_route("train", "r0", 5)
    _edit_meta(d, "00002", **{key: value})
    msgs = _messages(d)
    assert len(msgs) == 1, msgs
    assert re.search(message, msgs[0]), msgs[0]
    with pytest.raises(DataError, match=message):
        Route.load(d)


def test_broken_yaml(write_route):
    d = write_route("train", "r0", 4)
    layout.meta_file(d, "00001").write_text("local_position_xyz: [1, 2\n  bad: : :")
    (msg,) = _messages(d)
    assert "00001.yml: yaml: expected a YAML mapping of meta keys" in msg


def test_route_point_list_with_fewer_than_two_points(write_route):
    d = write_route("train", "r0", 4)
    layout.write_yaml(
        layout.routepoint_file(d),
        {
            "route_point": {"latitude": [], "longitude": []},
            "last_point": {"latitude": 34.7, "longitude": 137.4},
        },
    )
    (msg,) = _messages(d)
    assert msg.endswith(
        "r0_routepoint_list.yml: route points: "
        "expected at least 2 route points (including last_point), found 1"
    )


def test_missing_route_point_file(write_route):
    d = write_route("train", "r0", 4)
    layout.routepoint_file(d).unlink()
    (msg,) = _messages(d)
    assert "r0_routepoint_list.yml: route points: missing" in msg


def test_malformed_route_point_file(write_route):
    d = write_route("train", "r0", 4)
    layout.write_yaml(layout.routepoint_file(d), {"route_point": {"latitude": [1.0]}})
    (msg,) = _messages(d)
    assert "route points: field 'last_point' missing or malformed" in msg


def test_non_monotonic_mixed_width_frame_names(write_route):
    d = write_route("train", "r0", 4, stems=["8", "9", "10", "11"])
    msgs = _messages(d)
    assert any("frame names: expected zero-padded numbers of one width" in m for m in msgs), msgs
    assert any("non-monotonic frame numbers in sorted order: '11' then '8'" in m for m in msgs), msgs


def test_duplicate_frame_numbers(write_route):
    d = write_route("train", "r0", 3, stems=["001", "002", "003"])
    fake_data.write_route(d.parent.parent, "train", "r0", 1, stems=["0002"])  # same number, other width
    msgs = _messages(d)
    assert any(
        "frame names: duplicate frame numbers: '0002' and '002'; expected unique" in m for m in msgs
    ), msgs


def test_unnumbered_frame_names(write_route):
    d = write_route("train", "r0", 2, stems=["alpha", "beta"])
    assert any("expected numbered names like 00012.yml" in m for m in _messages(d))


def test_missing_camera_files_listed_per_modality(write_route):
    d = write_route("train", "r0", 8)
    layout.rgb_file(d, "00003").unlink()
    layout.seg_file(d, "00004").unlink()
    layout.seg_file(d, "00006").unlink()
    msgs = _messages(d)
    assert len(msgs) == 2
    assert msgs[0].endswith(
        "camera/rgb: rgb: missing for frames 00003; expected one .png per meta/<stem>.yml"
    )
    assert msgs[1].endswith(
        "camera/seg/map: seg: missing for frames 00004, 00006; expected one .png per meta/<stem>.yml"
    )


def test_no_frames(write_route):
    d = write_route("train", "r0", 1)
    layout.meta_file(d, "00000").unlink()
    route, problems = inspect_route(d)
    assert route is None
    assert [p.field for p in problems] == ["frames"]


def test_dataset_raises_every_problem_of_every_route_at_once(root, write_route):
    a = write_route("train", "a", 8)
    b = write_route("train", "b", 8)
    _edit_meta(a, "00001", ctrl_lxy_rxy=None)
    _edit_meta(a, "00005", local_position_xyz=[0.0])
    layout.cloud_file(b, "00002").unlink()
    with pytest.raises(DataError) as info:
        WindowDataset(root, "train")
    problems = info.value.problems
    assert len(problems) == 3
    assert all(isinstance(p, Problem) for p in problems)
    text = str(info.value)
    assert "routes have problems (3)" in text
    assert "a/meta/00001.yml: ctrl_lxy_rxy: missing" in text
    assert "a/meta/00005.yml: local_position_xyz: expected a list of 3 numbers, got 1" in text
    assert "b/camera/depth/cld_interp: cloud: missing for frames 00002" in text
    assert isinstance(info.value, ValueError)


def test_cloud_header_is_parsed_under_the_lock_and_interpreter_faults_are_not_called_bad_files(
    tmp_path, monkeypatch
):
    from seqdeepipc.data import route

    path = tmp_path / "000000.npy"
    np.save(path, np.ones((2, 3, 3), np.float32))
    real_load = np.load
    held = []

    def load(*args, **kwargs):
        held.append(route._NPY_HEADER_LOCK.locked())
        return real_load(*args, **kwargs)

    monkeypatch.setattr(np, "load", load)
    assert route.read_cloud(path).shape == (2, 3, 3) and route.cloud_shape(path) == (2, 3, 3)
    assert held == [True, True]

    def fault(*args, **kwargs):  # what CPython 3.11's AST race raises for a healthy file (gh-106905)
        raise SystemError("AST constructor recursion depth mismatch (before=39, after=35)")

    monkeypatch.setattr(np, "load", fault)
    with pytest.raises(SystemError, match="recursion depth mismatch"):
        route.read_cloud(path)
    path.write_bytes(b"not a numpy file")
    monkeypatch.setattr(np, "load", real_load)
    with pytest.raises(ValueError, match=r"000000\.npy: cloud: cannot read as \.npy"):
        route.read_cloud(path)

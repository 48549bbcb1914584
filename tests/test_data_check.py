"""``python -m seqdeepipc.data.check``: exit codes, every problem at once, statistics."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from seqdeepipc.data import layout
from seqdeepipc.data.check import CheckConfig, check_root, main
from seqdeepipc.errors import InputError


def check(root, **options) -> int:
    """The command's exit status on ``root`` (``python -m seqdeepipc.data.check root=ROOT key=value ...``)."""
    return main(CheckConfig(root=str(root), **options))


@pytest.fixture
def clean_root(root, write_route):
    write_route("train", "t0", 40)  # K=1: range(5, 15) = 10, K=2: range(5, 12) = 7, K=3: range(5, 9) = 4
    write_route("train", "t1", 20)  # too short for any K: skipped, not a problem
    write_route("val", "v0", 37)  # K=3: 1
    write_route("test", "x0", 31)  # K=1: 1, K=2: 0
    return root


def test_clean_root_exits_zero(clean_root, capsys):
    assert check(clean_root) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith("OK, usable")
    assert "note: train/t1: 20 frames, fewer than the 37 a K=3 window needs; skipped" in out


def test_stats_counts_per_split_and_k(clean_root, capsys):
    report = check_root(clean_root)
    s = report.stats["splits"]
    assert (s["train"]["routes"], s["train"]["frames"]) == (2, 60)
    assert [s["train"][f"windows_k{k}"] for k in (1, 2, 3)] == [10, 7, 4]
    assert [s["val"][f"windows_k{k}"] for k in (1, 2, 3)] == [7, 4, 1]
    assert [s["test"][f"windows_k{k}"] for k in (1, 2, 3)] == [1, 0, 0]
    assert s["train"]["commands_k3"] == {"straight": 4, "left": 0, "right": 0}
    assert s["train"]["speed_mps_k3"] == pytest.approx([1.0, 1.0], rel=1e-5)
    assert s["train"]["control_ranges"]["ly"] == [0.5, 0.5]
    assert s["train"]["control_ranges"]["lx"] == pytest.approx([0.0, 0.39])
    # seg of frame i is trainId i % 19 -> class i % 19 + 1: frames 0..39 and 0..19 of train
    counts = np.bincount([i % 19 + 1 for i in list(range(40)) + list(range(20))], minlength=20) / 60
    assert list(s["train"]["class_frequency"].values()) == pytest.approx(counts.tolist(), abs=1e-6)
    assert s["train"]["class_frequency"]["none"] == 0.0
    assert s["train"]["invalid_cloud_fraction"] == 0.0
    assert s["train"]["image_sizes"] == [[4, 8]]
    assert check(clean_root, stats=True) == 0
    out = capsys.readouterr().out
    assert "[train] routes 2, frames 60" in out
    assert "windows: K=1 10, K=2 7, K=3 4" in out
    assert "commands (K=3): straight 4, left 0, right 0" in out
    assert "control ly: +0.500 .. +0.500" in out


def test_reports_several_problems_at_once(clean_root, capsys):
    t0 = layout.split_dir(clean_root, "train") / "t0"
    v0 = layout.split_dir(clean_root, "val") / "v0"
    layout.rgb_file(t0, "00003").write_bytes(b"not a png")  # corrupt PNG
    bad = np.zeros((4, 8), np.uint8)
    bad[2, 2] = 77
    cv2.imwrite(str(layout.seg_file(t0, "00010")), bad)  # unknown class id
    meta = layout.read_yaml(layout.meta_file(v0, "00004"))
    del meta["global_position_latlon"]
    layout.write_yaml(layout.meta_file(v0, "00004"), meta)  # missing meta key
    np.save(layout.cloud_file(v0, "00007"), np.zeros((4, 7, 3), np.float32))  # wrong shape
    layout.cloud_file(t0, "00011").write_bytes(layout.cloud_file(t0, "00011").read_bytes()[:100])  # truncated

    assert check(clean_root) == 1
    out = capsys.readouterr().out
    assert "5 problem(s):" in out
    assert "t0/camera/rgb/00003.png: rgb: cannot decode; expected an 8-bit colour PNG" in out
    assert "t0/camera/seg/map/00010.png: seg: class ids [77] found; expected Cityscapes trainIds" in out
    assert "v0/meta/00004.yml: global_position_latlon: missing; expected a list of 2 numbers" in out
    assert "v0/camera/depth/cld_interp/00007.npy: cloud: shape (4, 7, 3); expected (4, 8) x 3" in out
    assert "t0/camera/depth/cld_interp/00011.npy: cloud: cannot read as .npy" in out
    assert out.strip().endswith("NOT usable")


def test_quick_skips_decoding(clean_root):
    t0 = layout.split_dir(clean_root, "train") / "t0"
    layout.rgb_file(t0, "00003").write_bytes(b"not a png")
    assert check(clean_root, quick=True) == 0  # presence only
    assert check(clean_root) == 1
    layout.rgb_file(t0, "00004").unlink()
    assert check(clean_root, quick=True) == 1


def test_missing_file_reported_once(clean_root):
    t0 = layout.split_dir(clean_root, "train") / "t0"
    layout.seg_file(t0, "00006").unlink()
    report = check_root(clean_root)
    assert [str(p).split("t0/")[1] for p in report.problems] == [
        "camera/seg/map: seg: missing for frames 00006; expected one .png per meta/<stem>.yml"
    ]


def test_full_loads_every_window(clean_root):
    assert check(clean_root, full=True) == 0
    assert not (clean_root / ".seqdeepipc_cache").exists()  # the check writes nothing into the root


def test_empty_or_missing_root(tmp_path, capsys):
    assert check(tmp_path / "nope") == 1
    assert "expected a dataset folder" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert check(tmp_path / "empty") == 1
    assert "splits: expected route folders under train_routes/" in capsys.readouterr().out


def test_no_training_window_is_not_usable(root, write_route, capsys):
    write_route("train", "t0", 20)
    assert check(root) == 1
    assert "windows: expected at least one K=3 training window" in capsys.readouterr().out


def test_bad_metadata_file(clean_root, capsys):
    layout.write_yaml(clean_root / layout.METADATA_FILE, {"format_version": 99})
    assert check(clean_root) == 1
    assert "format_version 99 is newer than this seqdeepipc reads" in capsys.readouterr().out


def test_module_entry_point_exit_code(clean_root):
    layout.routepoint_file(layout.split_dir(clean_root, "val") / "v0").unlink()
    proc = subprocess.run(
        [sys.executable, "-m", "seqdeepipc.data.check", f"root={clean_root}", "quick=true"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "v0_routepoint_list.yml: route points: missing" in proc.stdout


def test_bad_options_are_refused(clean_root):
    with pytest.raises(InputError, match="quick=true and full=true: choose one"):
        check(clean_root, quick=True, full=True)
    with pytest.raises(InputError, match="workers=0: expected at least 1"):
        check(clean_root, workers=0)


def test_a_missing_root_option_is_one_line_and_status_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "seqdeepipc.data.check", "quick=true"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert (
        proc.stderr
        == "seqdeepipc.data.check: error: root: required, and not given; set it on the command line: root=...\n"
    )

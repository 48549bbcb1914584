"""The runtime on the robot's install (torch, numpy, PyYAML, OpenCV): route files and PNG frames read as
the data side reads them, with clear errors naming a bad file; clear errors for bad artifacts (hash,
truncation, foreign file, a newer torch's file), the self-check's comparison and the measured
portability record. ``make runtime-check`` itself runs in the slow test at the end.
"""

from __future__ import annotations

import copy
import json
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from seqdeepipc.errors import InputError, input_error
from seqdeepipc.runtime import load_artifact, read_route_file
from seqdeepipc.runtime.artifact import ArtifactLoadError
from seqdeepipc.runtime.files import read_rgb, read_yaml_file
from test_export import exported

REPO = Path(__file__).resolve().parents[1]


def same(a, b) -> bool:
    """Equal values and types, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


# ------------------------------------------------------------------------------------------------ YAML
def test_yaml_reader_equals_the_data_side_on_every_synthetic_file(synthetic_root):
    from seqdeepipc.data import layout

    files = sorted(synthetic_root.rglob("*.yml"))
    kinds = {p.name == "dataset.yml" for p in files} | {"routepoint" in p.name for p in files}
    assert len(files) > 100 and kinds == {True, False}
    for path in files:
        assert same(read_yaml_file(path), layout.read_yaml(path)), path


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: [1, 2\nb: 3\n", r"line 2, column 2: while parsing a flow sequence, .*expected ',' or '\]'"),
        ("a: b: c\n", r"line 1, column 5: mapping values are not allowed"),
        ("a: 'open\n", r"line 2, column 1: while scanning a quoted scalar, found unexpected end of stream"),
        ("a: !!python/object:os.system 1\n", r"could not determine a constructor for the tag"),
    ],
)
def test_yaml_reader_names_the_file_and_the_line(tmp_path, text, message):
    path = tmp_path / "r00_routepoint_list.yml"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"r00_routepoint_list\.yml: not valid YAML \(.*{message}") as info:
        read_yaml_file(path)
    assert "\n" not in str(info.value) and input_error(info.value) is info.value  # one line, bad input


def test_yaml_reader_refuses_missing_and_binary_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"absent\.yml: no such file"):
        read_yaml_file(tmp_path / "absent.yml")
    (tmp_path / "meta.yml").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(InputError, match=r"meta\.yml: cannot read as text \(.*codec can't decode"):
        read_yaml_file(tmp_path / "meta.yml")


def test_route_files_read_as_the_data_side_reads_them(synthetic_root, tmp_path):
    from seqdeepipc.data import layout
    from seqdeepipc.data.route import Route
    from seqdeepipc.runtime.recording import RecordedRoute, recorded_frame_rate

    route_dir = layout.split_dir(synthetic_root, "train") / layout.route_names(synthetic_root, "train")[0]
    expected = layout.read_routepoints(route_dir)
    full = Route.load(route_dir)
    assert read_route_file(route_dir) == expected
    recorded = RecordedRoute.load(route_dir)
    assert recorded.stems == list(full.stems)
    assert np.array_equal(recorded.latlon, full.latlon) and np.array_equal(recorded.ctrl, full.ctrl)
    assert recorded.rp_lats == expected[0] and recorded.rp_lons == expected[1]
    assert recorded_frame_rate(route_dir) == 4.0
    bad = tmp_path / "bad_routepoint_list.yml"
    bad.write_text("route_point:\n  latitude: [34.7, 34.8\n  longitude: [1, 2]\nlast_point: {}\n")
    with pytest.raises(
        InputError, match=r"bad_routepoint_list\.yml: not valid YAML \(line 3, .*expected ','"
    ):
        read_route_file(bad)
    wrong = tmp_path / "wrong_routepoint_list.yml"
    wrong.write_text("route_point:\n  latitude: [34.7]\n  longitude: [137.4]\n")
    with pytest.raises(
        ValueError, match=r"wrong_routepoint_list\.yml: field 'last_point' missing or malformed"
    ):
        read_route_file(wrong)


def test_a_missing_library_names_the_file_and_what_to_install(synthetic_root, monkeypatch):
    from seqdeepipc.runtime.recording import RecordedRoute

    route = next(synthetic_root.rglob("*_routepoint_list.yml"))
    frame = sorted(synthetic_root.rglob("camera/rgb/*.png"))[0]
    monkeypatch.setitem(sys.modules, "yaml", None)  # "import yaml" now raises ImportError
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ImportError, match=rf"{route.name}: reading it needs PyYAML, .*pip install pyyaml"):
        read_route_file(route)
    with pytest.raises(
        ImportError, match=rf"{frame.name}: reading it needs OpenCV, .*opencv-python-headless"
    ):
        read_rgb(frame)
    with pytest.raises(ImportError, match="needs PyYAML"):
        RecordedRoute.load(route.parent)


# ------------------------------------------------------------------------------------------------ PNG
def test_frames_read_bit_exactly_as_the_data_side_reads_them(synthetic_root):
    """Every synthetic frame (written by the data side's writer, cv2.imwrite of the BGR image) gives the
    runtime the array the data module trains on: RGB order, uint8, H x W x 3."""
    from seqdeepipc.data.route import read_rgb as data_read_rgb

    files = (
        sorted(synthetic_root.rglob("camera/rgb/*.png"))[:40]
        + sorted(synthetic_root.rglob("seg/map/*.png"))[:5]
    )
    for path in files:
        got, want = read_rgb(path), data_read_rgb(path)
        assert got.dtype == np.uint8 and got.shape == want.shape and got.shape[2] == 3, path
        assert np.array_equal(got, want), path


def test_png_kinds_read_as_rgb(tmp_path):
    """RGB order (a pure-red frame stays red), grey copied to three channels, alpha dropped, 16-bit samples
    cut to their high byte (what IMREAD_COLOR gives the data module too)."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (9, 13, 3), dtype=np.uint8)
    rgb[0, 0] = (255, 0, 0)
    assert cv2.imwrite(str(tmp_path / "rgb.png"), np.ascontiguousarray(rgb[..., ::-1]))  # as the writer does
    got = read_rgb(tmp_path / "rgb.png")
    assert got.dtype == np.uint8 and np.array_equal(got, rgb) and got[0, 0].tolist() == [255, 0, 0]
    grey = rng.integers(0, 256, (7, 5), dtype=np.uint8)
    assert cv2.imwrite(str(tmp_path / "grey.png"), grey)
    assert np.array_equal(read_rgb(tmp_path / "grey.png"), np.repeat(grey[..., None], 3, axis=2))
    bgra = rng.integers(0, 256, (7, 5, 4), dtype=np.uint8)
    assert cv2.imwrite(str(tmp_path / "bgra.png"), bgra)
    assert np.array_equal(read_rgb(tmp_path / "bgra.png"), bgra[..., 2::-1])
    deep = rng.integers(0, 65536, (6, 4, 3), dtype=np.uint16)
    assert cv2.imwrite(str(tmp_path / "deep.png"), deep)
    got = read_rgb(tmp_path / "deep.png")
    assert got.dtype == np.uint8 and np.array_equal(got, (deep[..., ::-1] >> 8).astype(np.uint8))


def test_bad_frames_are_named(synthetic_root, tmp_path):
    frame = sorted(synthetic_root.rglob("camera/rgb/*.png"))[0]
    data = frame.read_bytes()
    cases = {
        "cut.png": (data[: len(data) // 2], r"a damaged PNG file, \d+ bytes: truncated or corrupt\?"),
        "cloud.png": (b"\x93NUMPY" + bytes(100), r"not a PNG file: no PNG signature, 106 bytes"),
        "empty.png": (b"", r"not a PNG file: no PNG signature, 0 bytes"),
    }
    flipped = bytearray(data)
    flipped[40] ^= 0xFF  # inside the first chunks: its CRC no longer matches
    cases["flipped.png"] = (bytes(flipped), r"a damaged PNG file")
    for name, (content, reason) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError) as info:
            read_rgb(tmp_path / name)
        message = str(info.value)
        assert message.startswith(f"{tmp_path / name}: rgb: cannot decode ("), message
        assert re.search(reason, message) and message.endswith("expected an 8-bit colour PNG")
        assert input_error(info.value) is info.value
    with pytest.raises(FileNotFoundError, match=r"absent\.png: missing rgb file"):
        read_rgb(tmp_path / "absent.png")


# ------------------------------------------------------------------------------------ bad artifacts
def artifact_copy(
    export_root: Path, tmp_path: Path, name: str, ts_bytes: bytes | None = None, **manifest_changes
):
    """A copy of the exported aim_mt artifact whose ``.ts`` is ``ts_bytes`` (manifest updated by changes)."""
    e = exported("aim_mt", export_root)
    ts = e.result.files["torchscript"]
    folder = tmp_path / name
    folder.mkdir()
    target = folder / ts.name
    if ts_bytes is None:
        shutil.copy(ts, target)
    else:
        target.write_bytes(ts_bytes)
    manifest = copy.deepcopy(e.manifest)
    manifest.update(manifest_changes)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder, target, manifest


def test_sha_mismatch_names_the_file_and_both_hashes(export_root, tmp_path):
    folder, ts, manifest = artifact_copy(export_root, tmp_path, "hash")
    entry = manifest["files"]["torchscript"]
    data = bytearray(ts.read_bytes())
    data[-100] ^= 0x01  # same size, different content
    ts.write_bytes(bytes(data))
    with pytest.raises(
        ValueError,
        match=rf"aim_mt_K1\.ts: sha256 differs from files\.torchscript\.sha256 .*manifest {entry['sha256']}",
    ):
        load_artifact(folder)


def test_truncated_artifact_is_named_not_a_zip_trace(export_root, tmp_path):
    ts = exported("aim_mt", export_root).result.files["torchscript"]
    folder, cut, manifest = artifact_copy(export_root, tmp_path, "cut", ts.read_bytes()[:100_000])
    size = manifest["files"]["torchscript"]["bytes"]
    with pytest.raises(
        ValueError,
        match=rf"aim_mt_K1\.ts: 100000 bytes, but .*files\.torchscript\.bytes = {size} \(truncated",
    ):
        load_artifact(folder)
    with pytest.raises(
        ArtifactLoadError, match=r"aim_mt_K1\.ts: damaged TorchScript file \(100000 bytes, .*truncated"
    ) as info:
        load_artifact(folder, verify=False)
    assert "inline_container" not in str(info.value) and "frame #" not in str(info.value)


def test_foreign_file_renamed_as_the_artifact(export_root, synthetic_root, tmp_path):
    png = sorted(synthetic_root.rglob("camera/rgb/*.png"))[0].read_bytes()
    folder, fake, _ = artifact_copy(export_root, tmp_path, "png", png)
    with pytest.raises(
        ArtifactLoadError, match=r"aim_mt_K1\.ts: not a TorchScript file .*looks like a PNG image"
    ):
        load_artifact(folder, verify=False)
    with pytest.raises(ValueError, match=r"aim_mt_K1\.ts: \d+ bytes, but .*\.bytes = \d+"):
        load_artifact(folder)


def test_artifact_of_a_newer_torch_names_both_versions(export_root, tmp_path):
    """A file format this torch does not read (the version record raised): a one-line reason, no C++ trace."""
    import torch

    ts = exported("aim_mt", export_root).result.files["torchscript"]
    folder, bumped, _ = artifact_copy(export_root, tmp_path, "newer", b"", torch_version="99.1.0")
    with zipfile.ZipFile(ts) as src, zipfile.ZipFile(bumped, "w", zipfile.ZIP_STORED) as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            dst.writestr(info.filename, b"99\n" if info.filename.endswith("/version") else data)
    with pytest.warns(UserWarning, match="exported with torch 99.1.0, newer than this torch"):
        with pytest.raises(ArtifactLoadError) as info:
            load_artifact(folder, verify=False)
    message = str(info.value)
    assert message.startswith(
        f"{bumped}: torch {torch.__version__} cannot load this TorchScript file, exported with torch 99.1.0"
    )
    assert f"make export CKPT=<checkpoint> TORCH={torch.__version__.split('+')[0]}" in message
    assert "version 99" in message and "\n" not in message


# --------------------------------------------------------------------------------- self-check pieces
def test_selfcheck_compare_flags_differences_and_fallbacks():
    from seqdeepipc.runtime.selfcheck import compare, imported_training_modules

    frame = {"stem": "000011", "fallback": None, "control": [0.1, 0.2, 0.3], "waypoints": [1.0, 2.0]}
    ref = {"frames": [{"stem": "000010", "fallback": "warming_up"}, frame], "replay": {"ctrl_mae": 0.5}}
    same_run = copy.deepcopy(ref)
    report = compare(ref, same_run, 1e-4)
    assert report["problems"] == [] and report["controlled"] == 1 and report["max_abs_diff"]["control"] == 0.0
    drift = copy.deepcopy(ref)
    drift["frames"][1]["control"][2] += 3e-4
    drift["frames"][0]["fallback"] = "buffer_filling"
    report = compare(ref, drift, 1e-4)
    assert report["max_abs_diff"]["control"] == pytest.approx(3e-4)
    assert report["problems"] == [
        "frame 000010: fallback 'buffer_filling', reference 'warming_up'",
        "control: max abs diff 0.0003 > tolerance 0.0001",
    ]
    import torchvision  # noqa: F401  (installed here: the training stack)

    from seqdeepipc.runtime.selfcheck import TRAINING_STACK, installed_training_modules

    assert "torchvision" in imported_training_modules() and "torchvision" in installed_training_modules()
    assert not {"yaml", "cv2", "torch", "numpy"} & set(TRAINING_STACK)  # the robot's own libraries


def test_extra_distributions_are_what_lies_outside_the_robot_set():
    from seqdeepipc.runtime.selfcheck import extra_distributions

    extra = set(extra_distributions())  # this venv: the whole training stack besides the robot's set
    assert {"lightning", "mlflow", "hydra-core", "torchvision", "matplotlib"} <= extra
    # the set itself, what torch requires (sympy, jinja2 and theirs), this package and pip are allowed
    assert not {"torch", "numpy", "pyyaml", "opencv-python-headless", "sympy", "mpmath", "jinja2"} & extra
    assert not {"markupsafe", "seqdeepipc", "pip"} & extra


def test_portability_record_keeps_measured_entries_only(export_root, tmp_path):
    from seqdeepipc.runtime.portability import measure, record

    folder, _, _ = artifact_copy(export_root, tmp_path, "portable")
    here = measure(folder, [sys.executable])
    assert here[0]["loaded"] and here[0]["ran"] and here[0]["max_abs_diff"] == 0.0 and here[0]["reproduced"]
    old = {
        "torch": "2.1.2",
        "loaded": False,
        "ran": False,
        "error": "RuntimeError: Unknown builtin op",
        "python": "x",
    }
    section = record(folder, [old] + here)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["portability"] == section
    assert [e["torch"] for e in section["checked"]] == ["2.1.2", here[0]["torch"]]
    assert section["oldest_loaded"] == here[0]["torch"] and section["refused_by"] == ["2.1.2"]
    assert section["exported_with"] == manifest["torch_version"]


def test_selfcheck_usage():
    from seqdeepipc.runtime.selfcheck import main

    usage = r"usage: python -m seqdeepipc.runtime.selfcheck record ARTIFACT"
    with pytest.raises(SystemExit, match=usage):
        main(["check", "only-artifact"])
    with pytest.raises(SystemExit, match=rf"(?s){usage}.*seqdeepipc\.export\.selfcheck out=OUT"):  # moved
        main(["prepare", "out"])
    with pytest.raises(SystemExit, match=usage):  # minimal= belongs to check
        main(["record", "a", "r", "ref.json", "minimal=true"])
    with pytest.raises(SystemExit, match="minimal=yes: expected true or false"):
        main(["check", "a", "r", "ref.json", "minimal=yes"])


@pytest.mark.slow
def test_make_runtime_check_in_a_venv_of_the_robot_set():
    """The whole proof: a venv with torch 2.13.0, numpy, PyYAML, OpenCV and this package (--no-deps)
    reproduces the project venv's run of a route, with no training-stack module imported or installed."""
    run = subprocess.run(
        ["make", "runtime-check", "TORCH=2.13.0"], cwd=REPO, capture_output=True, text=True, timeout=3000
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads((REPO / "logs/runtime-check/result-2.13.0.json").read_text())
    assert (
        result["passed"]
        and result["torch"].startswith("2.13.0")
        and result["training_modules_imported"] == []
        and result["training_modules_installed"] == []
        and result["extra_distributions"] == []
    )
    assert result["libraries"]["yaml"] and result["libraries"]["cv2"]  # the route read by PyYAML and OpenCV
    assert result["controlled"] > 0

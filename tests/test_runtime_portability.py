"""The runtime on a robot install: route files without PyYAML, frames without OpenCV, clear errors for
bad artifacts (hash, truncation, foreign file, a newer torch's file), the self-check's comparison and
the measured portability record. ``make runtime-check`` itself runs in the slow test at the end.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from seqdeepipc.runtime import load_artifact, read_route_file
from seqdeepipc.runtime.artifact import ArtifactLoadError
from seqdeepipc.runtime.miniyaml import YamlSubsetError, loads, read_yaml_file
from seqdeepipc.runtime.png import PngError, decode_png
from test_export import exported

REPO = Path(__file__).resolve().parents[1]


def same(a, b) -> bool:
    """Equal values and types, NaN equal to NaN (what yaml.safe_load gives vs the subset reader)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


# ------------------------------------------------------------------------------------------ YAML subset
def test_subset_reader_equals_pyyaml_on_every_synthetic_file(synthetic_root):
    files = sorted(synthetic_root.rglob("*.yml"))
    kinds = {p.name == "dataset.yml" for p in files} | {"routepoint" in p.name for p in files}
    assert len(files) > 100 and kinds == {True, False}
    for path in files:
        assert same(read_yaml_file(path, force_subset=True), yaml.safe_load(path.read_text())), path


@pytest.mark.parametrize("flow", [None, False, True])
def test_subset_reader_equals_pyyaml_on_dumped_values(flow):
    rng = np.random.default_rng(0)
    docs = [
        {  # a long route: PyYAML wraps the flow lists over several lines
            "route_point": {"latitude": (34.7 + rng.random(60) * 1e-3).tolist(), "longitude": []},
            "last_point": {"latitude": 34.70001, "longitude": -137.41},
        },
        {
            "note": "for development, tests and method comparison: not for a real robot. " * 3,
            "nested": {"deep": {"lists": [[1, 2], [3, [4, 5.5]]], "inf": math.inf, "ninf": -math.inf}},
            "records": [{"name": "r00", "ok": True, "none": None}, {"name": "yes", "n": "1.0", "e": "1e5"}],
            "strings": ["0123", "0x1F", "true", "null", "[x]", "#c", "a, b", "it's # not", "a: b", "", "~"],
            "numbers": [0, -3, 10**20, 1e-05, 12345.6789, -0.0, 1.5e300],
            "empty": {},
            "unicode": "ü → ok",
        },
    ]
    for doc in docs:
        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=flow, allow_unicode=True)
        assert same(loads(text, "dumped.yml"), yaml.safe_load(text)), text
    text = "a: 1 # note\nb: [1, 2, # inside\n  3]\nc:\n- x\n- y: 2\n  z: 0o17\nd: 017\ne: -.Inf\nf: 1.5e+3\n"
    assert same(loads(text), yaml.safe_load(text))
    assert loads(text)["d"] == 15 and loads(text)["f"] == 1500.0 and loads("x: 1e3\n")["x"] == "1e3"


@pytest.mark.parametrize(
    "text, line, message",
    [
        ("a: [1, 2\nb: 3\n", 1, r"expected ',' or '\]' in a flow collection, got 'the end'"),
        ("a: 1\n b: 2\n", 2, "inside a plain scalar"),
        ("a: b: c\n", 1, "mapping values are not allowed here"),
        ("a: 'open\n", 1, "single-quoted scalar not closed"),
        ('a: "x\\q"\n', 1, "unknown escape"),
        ("a: [1, 2]]\n", 1, r"unexpected '\]' after the value"),
        ("a: 1\n\tb: 2\n", 2, "tab in indentation"),
        ("- a\nb: 1\n", 2, "unexpected 'b: 1'"),
        ("x: 1\nx: 2\n", 2, "duplicate key 'x'"),
        ("a: &anchor 1\n", 1, "anchors, aliases, tags"),
        ("a: |\n  text\n", 1, r"block scalars \(\| or >\)"),
        ("when: 2024-01-01\n", 1, "dates are outside the supported subset"),
        ("? a\n: b\n", 1, "complex keys"),
    ],
)
def test_subset_reader_names_file_and_line(tmp_path, text, line, message):
    path = tmp_path / "r00_routepoint_list.yml"
    path.write_text(text)
    with pytest.raises(YamlSubsetError, match=rf"r00_routepoint_list\.yml:{line}: .*{message}"):
        read_yaml_file(path, force_subset=True)


def test_route_files_read_without_pyyaml(synthetic_root, tmp_path, monkeypatch):
    from seqdeepipc.data import layout
    from seqdeepipc.data.route import Route
    from seqdeepipc.runtime.recording import RecordedRoute, recorded_frame_rate

    route_dir = layout.split_dir(synthetic_root, "train") / layout.route_names(synthetic_root, "train")[0]
    expected = layout.read_routepoints(route_dir)
    full = Route.load(route_dir)
    monkeypatch.setitem(sys.modules, "yaml", None)  # "import yaml" now raises ImportError
    monkeypatch.setitem(sys.modules, "cv2", None)
    assert read_route_file(route_dir) == expected
    recorded = RecordedRoute.load(route_dir)
    assert recorded.stems == list(full.stems)
    assert np.array_equal(recorded.latlon, full.latlon) and np.array_equal(recorded.ctrl, full.ctrl)
    assert recorded.rp_lats == expected[0] and recorded.rp_lons == expected[1]
    assert recorded_frame_rate(route_dir) == 4.0
    bad = tmp_path / "bad_routepoint_list.yml"
    bad.write_text("route_point:\n  latitude: [34.7, 34.8\n  longitude: [1, 2]\nlast_point: {}\n")
    with pytest.raises(YamlSubsetError, match=r"bad_routepoint_list\.yml:2: expected ',' or '\]'"):
        read_route_file(bad)
    wrong = tmp_path / "wrong_routepoint_list.yml"
    wrong.write_text("route_point:\n  latitude: [34.7]\n  longitude: [137.4]\n")
    with pytest.raises(
        ValueError, match=r"wrong_routepoint_list\.yml: field 'last_point' missing or malformed"
    ):
        read_route_file(wrong)


# ------------------------------------------------------------------------------------------------ PNG
def test_png_decoder_equals_opencv_on_synthetic_frames(synthetic_root):
    import cv2

    files = (
        sorted(synthetic_root.rglob("camera/rgb/*.png"))[:40]
        + sorted(synthetic_root.rglob("seg/map/*.png"))[:5]
    )
    for path in files:
        expected = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        got = decode_png(path)
        assert got.dtype == np.uint8 and np.array_equal(got, expected), path


def _write_png(path: Path, image: np.ndarray, filters, colour: int = 2) -> None:
    """A PNG whose rows use the given filter types (0..4), encoded here by the PNG rules."""
    h = image.shape[0]
    bpp = image.shape[2] if image.ndim == 3 else 1
    rows = image.reshape(h, -1).astype(np.int64)
    out = bytearray()
    for y in range(h):
        cur = rows[y]
        prev = rows[y - 1] if y else np.zeros_like(cur)
        left = np.concatenate([np.zeros(bpp, np.int64), cur[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        kind = filters[y % len(filters)]
        if kind == 0:
            pred = np.zeros_like(cur)
        elif kind == 1:
            pred = left
        elif kind == 2:
            pred = prev
        elif kind == 3:
            pred = (left + prev) // 2
        else:
            p = left + prev - upleft
            pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
        out.append(kind)
        out += ((cur - pred) % 256).astype(np.uint8).tobytes()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", image.shape[1], h, 8, colour, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(bytes(out)))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [4, 3, 2, 1, 0]])
def test_png_decoder_undoes_every_row_filter(tmp_path, filters):
    rng = np.random.default_rng(sum(filters))
    rgb = rng.integers(0, 256, (9, 13, 3), dtype=np.uint8)
    _write_png(tmp_path / "rgb.png", rgb, filters)
    assert np.array_equal(decode_png(tmp_path / "rgb.png"), rgb)
    grey = rng.integers(0, 256, (7, 5), dtype=np.uint8)
    _write_png(tmp_path / "grey.png", grey, filters, colour=0)
    assert np.array_equal(decode_png(tmp_path / "grey.png"), np.repeat(grey[..., None], 3, axis=2))


def test_png_decoder_names_bad_files(synthetic_root, tmp_path):
    frame = sorted(synthetic_root.rglob("camera/rgb/*.png"))[0]
    data = frame.read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(PngError, match=r"cut\.png: PNG chunk b'IDAT' cut short \(truncated file\?\)"):
        decode_png(tmp_path / "cut.png")
    (tmp_path / "cloud.png").write_bytes(b"\x93NUMPY" + bytes(100))
    with pytest.raises(PngError, match=r"cloud\.png: not a PNG file \(no PNG signature; 106 bytes\)"):
        decode_png(tmp_path / "cloud.png")
    flipped = bytearray(data)
    flipped[40] ^= 0xFF  # inside the first chunks: its CRC no longer matches
    (tmp_path / "flipped.png").write_bytes(bytes(flipped))
    with pytest.raises(PngError, match=r"flipped\.png: PNG chunk .* fails its CRC"):
        decode_png(tmp_path / "flipped.png")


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
    assert "yaml" in imported_training_modules()  # this test process has the training stack loaded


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

    with pytest.raises(SystemExit, match="usage: python -m seqdeepipc.runtime.selfcheck prepare OUT"):
        main(["check", "only-artifact"])


@pytest.mark.slow
def test_make_runtime_check_in_a_torch_and_numpy_venv():
    """The whole proof: a venv with torch 2.13.0 + numpy + this package (--no-deps) reproduces the project
    venv's run of a route, with no training-stack module imported."""
    run = subprocess.run(
        ["make", "runtime-check", "TORCH=2.13.0"], cwd=REPO, capture_output=True, text=True, timeout=3000
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads((REPO / "logs/runtime-check/result-2.13.0.json").read_text())
    assert (
        result["passed"]
        and result["torch"].startswith("2.13.0")
        and result["training_modules_imported"] == []
    )
    assert result["readers"] == {"yaml": "seqdeepipc.runtime", "png": "seqdeepipc.runtime"}
    assert result["controlled"] > 0

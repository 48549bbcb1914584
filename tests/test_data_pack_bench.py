"""The data benchmark over both caches (records, cache size) and the packed cache's targets."""

from __future__ import annotations

import pytest

from seqdeepipc import bench
from seqdeepipc.benchmarks.common import record
from seqdeepipc.benchmarks.report import evaluate_targets, targets_markdown
from seqdeepipc.data.packed import Preprocessing, npy_header


def test_data_benchmark_measures_both_caches_and_the_cache_size(root, write_route, tmp_path):
    write_route("train", "r0", 33)  # K=1: 3 windows
    write_route("train", "r1", 40)  # 10 windows
    out = tmp_path / "bench"
    argv = [
        "what=data",
        "seq=1",
        f"root={root}",
        f"out={out}",
        "repeats=3",
        "batches=2",
        "workers=0",
        "size=32x64",
    ]
    records = bench.main(argv)
    data = {r["cache"]: r for r in records if r["what"] == "data"}
    assert sorted(data) == ["none", "packed"]
    for r in data.values():
        assert (r["seq"], r["workers"], r["size"], r["unit"]) == (1, 0, "32x64", "samples/s")
        assert 0 < r["min"] <= r["median"] <= r["max"]
    (size,) = [r for r in records if r["what"] == "data_cache"]
    # 73 frames of 32 x 64 x (3 + 1 uint8 + 3 float32 channels), plus one .npy header per shard and route
    prep = Preprocessing((32, 64))
    header = sum(len(npy_header((n, *s), d)) for n in (33, 40) for s, d in prep.shapes().values())
    assert size["frames"] == 73 and size["unit"] == "MB/frame"
    assert size["median"] == pytest.approx((73 * 32 * 64 * 16 + header) / 73 / 1e6)
    assert bench.parse_args(["cache=packed"]).cache == ["packed"]
    with pytest.raises(ValueError, match="unknown cache=raw"):
        bench.parse_args(["cache=raw"])


def _data(cache, k, median, lo, hi, workers=2):
    return record("data", k, [lo, median, hi], "samples/s", cache=cache, workers=workers)


def test_packed_targets_from_the_records():
    records = [
        _data("none", 3, 9.6, 9.0, 10.0),
        _data("packed", 3, 1500.0, 1100.0, 1600.0),
        _data("packed", 3, 5000.0, 4000.0, 6000.0, workers=0),
        record("data_cache", None, [0.53], "MB/frame", size="128x256", frames=180),
    ]
    checks = {c.target: c for c in evaluate_targets(records)}
    ratio = checks["packed loader >= 10 x raw"]
    assert ratio.value == pytest.approx(1500.0 / 9.6) and ratio.status == "met"  # the 2-worker records
    rate = checks["packed loader >= 1000 samples/s"]
    assert rate.value == pytest.approx(1500.0) and rate.status == "met"
    size = checks["packed cache <= 0.7 MB a frame"]
    assert size.value == pytest.approx(0.53) and size.status == "met" and size.subject == "128x256"
    md = targets_markdown(list(checks.values()))
    assert (
        "| packed loader >= 1000 samples/s | K=3, 2 workers | 1.5e+03 samples/s | >= 1000 samples/s | met |"
        in md
    )
    assert "| packed cache <= 0.7 MB a frame | 128x256 | 0.53 MB | <= 0.7 MB | met |" in md

    slow = [_data("none", 3, 100.0, 90.0, 110.0), _data("packed", 3, 800.0, 700.0, 1050.0)]
    checks = {c.target: c for c in evaluate_targets(slow)}
    assert checks["packed loader >= 10 x raw"].status == "missed (within noise)"  # 1050 / 90 > 10
    assert checks["packed loader >= 1000 samples/s"].status == "missed (within noise)"
    only_raw = {c.target: c.status for c in evaluate_targets([_data("none", 3, 9.6, 9.0, 10.0)])}
    assert only_raw["packed loader >= 10 x raw"] == "not measured"
    assert not [c for c in evaluate_targets([]) if c.target.startswith("packed")]  # no cache records

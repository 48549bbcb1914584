"""bench.py plumbing (argument parsing, records, result files); no timing is asserted."""

from __future__ import annotations

import json

import pytest

from seqdeepipc import bench


def test_parse_args_key_value_lists():
    args = bench.parse_args(["what=data", "seq=1,3", "out=/tmp/x", "repeats=2", "workers=0"])
    assert args.what == ["data"] and args.seq == [1, 3] and str(args.out) == "/tmp/x"
    assert args.repeats == 2 and args.workers == [0] and args.root is None
    defaults = bench.parse_args([])
    assert (
        defaults.what[-4:] == ["data", "synthetic", "closed_loop", "fit"]
        and defaults.seq == [1, 3]
        and defaults.workers == [0, 2]
    )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["what=model"], "unknown what=model"),
        (["speed=3"], "speed=3: no such key"),
        (["seq"], "missing EQUAL"),
        (["seq=a"], "seq=\\[a\\]: Value 'a' of type 'str' could not be converted to Integer"),
    ],
)
def test_parse_args_refuses(argv, message):
    with pytest.raises(ValueError, match=message):
        bench.parse_args(argv)


def test_record_and_markdown():
    r = bench.record("data", 2, [3.0, 1.0, 2.0], "samples/s", workers=0)
    expected = dict(
        model="-", seq=2, what="data", device="cpu", median=2.0, min=1.0, max=3.0, unit="samples/s"
    )
    assert r == {**expected, "workers": 0}
    md = bench.to_markdown([r])
    assert md.splitlines()[0] == "| model | seq | what | device | median | min | max | unit | workers |"
    assert md.splitlines()[2] == "| - | 2 | data | cpu | 2.00 | 1.00 | 3.00 | samples/s | 0 |"


def test_benchmarks_registry_is_pluggable():
    assert set(bench.BENCHMARKS) >= {"data", "synthetic"}
    assert all(callable(f) for f in bench.BENCHMARKS.values())


def test_data_benchmark_writes_results(root, write_route, tmp_path):
    write_route("train", "r0", 33)  # K=1: 3 windows
    out = tmp_path / "bench"
    argv = ["what=data", "seq=1", f"root={root}", f"out={out}", "repeats=2", "batches=1", "workers=0"]
    records = bench.main([*argv, "cache=none"])
    assert len(records) == 1  # the packed cache: tests/test_data_pack_bench.py
    r = records[0]
    assert (r["what"], r["seq"], r["unit"], r["workers"], r["batch_size"]) == ("data", 1, "samples/s", 0, 5)
    assert r["cache"] == "none"
    assert 0 < r["min"] <= r["median"] <= r["max"]
    assert json.loads((out / "results.json").read_text()) == records
    assert "| data |" in (out / "results.md").read_text()


def test_markdown_marks_missing_values():
    r = bench.record("synthetic", None, [10.0], "frames/s", routes=2)
    assert (
        bench.to_markdown([r]).splitlines()[2]
        == "| - | - | synthetic | cpu | 10.00 | 10.00 | 10.00 | frames/s | 2 |"
    )

"""``make demo`` end to end on the tiny synthetic dataset: train, test, export, and what it prints."""

import json

import pytest

from seqdeepipc import cli
from seqdeepipc.config import with_defaults


def test_with_defaults_keeps_what_the_user_sets():
    assert with_defaults(["model=seq_deepipc", "seq=3"], ["seq=1", "seed=2"]) == [
        "model=seq_deepipc", "seq=1", "seed=2",
    ]  # fmt: skip


def test_the_demo_applies_the_fixes_the_model_has_unless_the_user_sets_them():
    from seqdeepipc.demo import demo_overrides

    assert demo_overrides([]) == [
        "model.net.control_activation=sigmoid", "model.net.route_point_scale=10.0", "seq=3", "profile=demo",
    ]  # fmt: skip
    mine = demo_overrides(["model=deepipc", "model.net.route_point_scale=1.0"])
    assert "model.net.route_point_scale=1.0" in mine and "model.net.route_point_scale=10.0" not in mine
    assert "model.net.control_activation=sigmoid" in mine
    assert not [o for o in demo_overrides(["model=huang"]) if o.startswith("model.net.")]  # neither switch


@pytest.mark.slow  # the whole demo, about 100 s on 2 cores: make test-full and make demo run it
def test_demo_trains_tests_and_exports_the_best_checkpoint(synthetic_root, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.run("demo", ["seq=1", "profile=smoke", f"data.root={synthetic_root}", "logger=none"]) == 0
    out = capsys.readouterr().out
    (run_dir,) = (tmp_path / "logs/runs").glob("seq_deepipc-K1-s0-paper/*")
    manifest = json.loads((run_dir / "export" / "manifest.json").read_text())
    assert (manifest["model"], manifest["seq_len"]) == ("seq_deepipc", 1)
    assert (run_dir / "export" / "seq_deepipc_K1.ts").is_file()
    assert not list((run_dir / "export").glob("*.onnx"))  # the demo exports TorchScript only
    result = json.loads((run_dir / "result.json").read_text())
    for key in ("test/seg_iou", "test/ctrl_mae"):
        assert f"  {key:26s} {result['metrics'][key]:.4f}" in out
    assert f"robot artifact: {run_dir / 'export'}" in out

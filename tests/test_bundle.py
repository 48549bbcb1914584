"""Self-describing checkpoints: moved elsewhere and loaded without Hydra they give identical outputs;
a missing or mis-shaped tensor is refused with the key named."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
import torch

import seqdeepipc
from seqdeepipc.nets import build_net
from seqdeepipc.nets.bundle import BUNDLE_KEY, net_state_dict, read_bundle
from seqdeepipc.train import train
from test_train import make_cfg


@pytest.fixture(scope="module")
def trained(synthetic_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("bundle") / "run"
    train(make_cfg(synthetic_root, out, "model=aim_mt", "seq=2", "logger=none", "test=false"))
    return out / "checkpoints" / "best.ckpt"


def batch_for(spec: dict, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    k, (h, w) = spec["seq_len"], spec["input_size"]
    return {
        "rgb": torch.randint(0, 256, (2, k, 3, h, w), generator=g, dtype=torch.uint8),
        "points": torch.randn(2, k, 2, h, w, generator=g) * 5,
        "depth": torch.rand(2, k, 1, h, w, generator=g),
        "route_points": torch.randn(2, 2, 2, generator=g) * 10,
        "speed": torch.rand(2, 1, generator=g),
        "command": torch.tensor([0, 2]),
    }


def test_bundle_describes_itself(trained):
    info = read_bundle(trained)
    assert info["net_name"] == "aim_mt" and info["version"] == 1
    spec = info["input_spec"]
    assert (spec["seq_len"], spec["seq_gap"], spec["wp_gap"], spec["channel_order"]) == (2, 3, 5, "rgb")
    assert spec["input_size"] == [32, 64] and spec["frame_rate_hz"] == 4.0
    assert info["classes"][0] == "none" and len(info["classes"]) == 20
    assert info["normalisation"]["rgb_scale"] == "imagenet" and len(info["normalisation"]["mean"]) == 3
    assert len(info["dataset"]) == 12 and "commit" in info["git"]
    assert "val/total" in info["metrics"]


def test_moved_bundle_loads_without_hydra_and_matches(trained, tmp_path):
    moved = tmp_path / "elsewhere" / "model.ckpt"
    moved.parent.mkdir()
    shutil.copy(trained, moved)
    info = read_bundle(moved)
    batch = batch_for(info["input_spec"])
    torch.save(batch, tmp_path / "batch.pt")
    # An independent load: build the net from the stored options, copy the weights by hand.
    ckpt = torch.load(moved, weights_only=True)
    reference = build_net(info["net_name"], **info["net_config"]).eval()
    reference.load_state_dict(net_state_dict(ckpt))
    with torch.no_grad():
        expected = reference(batch)
    code = (
        "import sys, torch, seqdeepipc\n"
        f"net = seqdeepipc.load({str(moved)!r})\n"
        f"batch = torch.load({str(tmp_path / 'batch.pt')!r})\n"
        "with torch.no_grad():\n"
        "    out = net(batch)\n"
        f"torch.save(out, {str(tmp_path / 'out.pt')!r})\n"
        "print(sorted(m for m in ('hydra', 'omegaconf', 'lightning', 'mlflow') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"
    got = torch.load(tmp_path / "out.pt")
    assert set(got) == set(expected) == {"seg", "depth", "waypoints"}
    for key in expected:
        assert torch.equal(got[key], expected[key]), key
    assert expected["waypoints"].abs().sum() > 0


@pytest.mark.parametrize("damage", ["missing", "shape"])
def test_damaged_bundle_is_refused_with_the_key(trained, tmp_path, damage):
    ckpt = torch.load(trained, weights_only=True)
    key = "net.planner.gru.weight_ih"
    if damage == "missing":
        del ckpt["state_dict"][key]
        expected = "missing keys: planner.gru.weight_ih"
    else:
        ckpt["state_dict"][key] = torch.zeros(3, 3)
        expected = r"planner.gru.weight_ih: checkpoint shape \(3, 3\), network expects \(192, 6\)"
    path = tmp_path / "damaged.ckpt"
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match=expected):
        seqdeepipc.load(path)


def test_newer_bundle_version_is_refused(trained, tmp_path):
    ckpt = torch.load(trained, weights_only=True)
    ckpt[BUNDLE_KEY]["version"] = 99
    path = tmp_path / "future.ckpt"
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match="bundle version 99 is newer"):
        seqdeepipc.load(path)
    assert json.dumps(read_bundle(trained)["input_spec"])  # plain, JSON-serialisable

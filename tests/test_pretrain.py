"""The pretraining stage: the RGB encoder trained on seg + depth, saved where ``pretrained=<file>`` loads it."""

from __future__ import annotations

import json

import pytest
import torch
from torchvision import models

from seqdeepipc.config import compose_app
from seqdeepipc.nets import build_net
from seqdeepipc.nets.encoders import EfficientNetEncoder, ResNetEncoder
from seqdeepipc.pretrain import pretrain
from seqdeepipc.training.pretrain import PerceptionNet, rgb_encoder_of, torchvision_state

pytestmark = pytest.mark.usefixtures("one_thread")


def cfg_for(root, tmp_path, *overrides):
    return compose_app(
        "pretrain",
        [f"data.root={root}", f"paths.root_dir={tmp_path}", "data.input_size=[32,64]", "data.num_workers=0",
         "pretrain.steps=3", "pretrain.batch_size=2", "pretrain.progress=false", *overrides],
    )  # fmt: skip


def test_the_stage_writes_weights_that_pretrained_loads(synthetic_root, tmp_path):
    result = pretrain(cfg_for(synthetic_root, tmp_path))
    out = tmp_path / "weights" / "pretrained" / f"{synthetic_root.name}_efficientnet_b0_32x64.pt"
    assert result.weights == str(out) and out.is_file()
    record = json.loads(out.with_suffix(".pt.json").read_text())
    assert (
        record["builder"] == "efficientnet_b0" and record["steps"] == 3 and record["model"] == "seq_deepipc"
    )
    assert 0.0 <= record["val_seg_iou"] <= 1.0 and record["train_frames"] > 0
    # the file is a whole torchvision classifier: the same keys and shapes as efficientnet_b0's
    state = torch.load(out, weights_only=True)
    reference = models.efficientnet_b0(weights=None).state_dict()
    assert {k: v.shape for k, v in state.items()} == {k: v.shape for k, v in reference.items()}
    # and the model's switch loads it into the RGB encoder, weights and batch-norm statistics alike
    net = build_net("seq_deepipc", pretrained=str(out))
    for key, value in net.rgb_encoder.state_dict().items():
        assert torch.equal(value, state[key]), key
    fresh = EfficientNetEncoder("b0")
    assert not all(torch.equal(v, state[k]) for k, v in fresh.state_dict().items() if v.is_floating_point())


@pytest.mark.slow
def test_the_stage_learns(synthetic_root, tmp_path):
    """A few dozen steps on the tiny world already beat the untrained encoder on the validation frames."""
    result = pretrain(cfg_for(synthetic_root, tmp_path, "pretrain.steps=40", "pretrain.batch_size=4"))
    assert result.val_seg_iou > result.val_seg_iou_before
    assert result.val_depth_mae < result.val_depth_mae_before


def test_a_resnet_encoder_round_trips_through_torchvision_keys(tmp_path):
    net = build_net("aim_mt")
    state = torchvision_state(rgb_encoder_of(net))
    assert set(state) == set(models.resnet34(weights=None).state_dict())
    torch.save(state, tmp_path / "resnet34.pt")
    loaded = ResNetEncoder("resnet34", pretrained=str(tmp_path / "resnet34.pt"))
    for key, value in net.rgb_encoder.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key


def test_the_heads_give_full_size_maps():
    for name in ("seq_deepipc", "aim_mt"):
        net = build_net(name)
        perception = PerceptionNet(net.preprocess, rgb_encoder_of(net))
        seg, depth = perception(torch.rand(2, 3, 32, 64) * 255)
        assert seg.shape == (2, 20, 32, 64) and depth.shape == (2, 1, 32, 64), name


@pytest.mark.parametrize("model", ["blind", "huang"])
def test_a_net_without_an_rgb_encoder_is_refused(model):
    with pytest.raises(ValueError, match=f"{model} has no 3-channel RGB encoder to pretrain"):
        rgb_encoder_of(build_net(model))


def test_bad_options_are_refused(synthetic_root, tmp_path):
    with pytest.raises(ValueError, match="pretrain.steps must be >= 1, got 0"):
        pretrain(cfg_for(synthetic_root, tmp_path, "pretrain.steps=0"))
    with pytest.raises(ValueError, match="pretrain.lr must be a positive number, got -0.1"):
        pretrain(cfg_for(synthetic_root, tmp_path, "pretrain.lr=-0.1"))


def test_the_registry_lists_the_models_make_pretrain_trains(capsys):
    from seqdeepipc.nets.__main__ import NetsConfig, main

    main(NetsConfig(names=True, study=True, rgb_encoder=True))
    assert capsys.readouterr().out.strip().split(",") == ["aim_mt", "deepipc", "seq_deepipc"]

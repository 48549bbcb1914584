"""The pretraining stage: the RGB encoder trained on seg + depth, saved where ``pretrained=<file>`` loads it."""

from __future__ import annotations

import json

import pytest
import torch
from omegaconf import OmegaConf
from torchvision import models

from seqdeepipc.config import compose_app
from seqdeepipc.errors import InputError
from seqdeepipc.nets import build_net
from seqdeepipc.nets.encoders import EfficientNetEncoder, ResNetEncoder
from seqdeepipc.pretrain import pretrain
from seqdeepipc.training.pretrain import PerceptionNet, apply_encoders, rgb_encoder_of, torchvision_state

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
    # keep_existing (make study): the file is kept and its record read back, nothing trained again
    kept = pretrain(cfg_for(synthetic_root, tmp_path, "pretrain.keep_existing=true", "pretrain.steps=5"))
    assert kept == result and torch.equal(torch.load(out, weights_only=True)["features.0.0.weight"],
                                          state["features.0.0.weight"])  # fmt: skip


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


def train_cfg(root, tmp_path, *overrides):
    return compose_app(
        "train", [f"data.root={root}", f"paths.root_dir={tmp_path}", "data.input_size=[32,64]", *overrides]
    )


def test_encoders_stage_names_the_stage_file_of_each_model_and_leaves_the_others(synthetic_root, tmp_path):
    """``encoders=stage``: the model's RGB encoder starts from the file the stage writes for this dataset
    and size; the blind net (no encoder) and Huang et al. (RGB-D, from scratch as the authors') keep theirs."""
    weights = tmp_path / "weights" / "pretrained" / f"{synthetic_root.name}_efficientnet_b3_32x64.pt"
    weights.parent.mkdir(parents=True)
    torch.save(models.efficientnet_b3(weights=None).state_dict(), weights)
    cfg = train_cfg(synthetic_root, tmp_path, "model=deepipc", "encoders=stage")
    apply_encoders(cfg)
    assert cfg.model.net.pretrained == str(weights)
    for model in ("blind", "huang"):
        cfg = train_cfg(synthetic_root, tmp_path, f"model={model}", "encoders=stage")
        before = OmegaConf.to_container(cfg.model.net)
        apply_encoders(cfg)
        assert OmegaConf.to_container(cfg.model.net) == before
    cfg = train_cfg(synthetic_root, tmp_path, "model=aim_mt", "encoders=imagenet")
    apply_encoders(cfg)
    assert cfg.model.net.pretrained is True
    cfg = train_cfg(synthetic_root, tmp_path, "model=deepipc")  # null: the model's own setting
    apply_encoders(cfg)
    assert cfg.model.net.pretrained is False


def test_encoders_stage_without_the_file_says_how_to_write_it(synthetic_root, tmp_path):
    cfg = train_cfg(synthetic_root, tmp_path, "model=seq_deepipc", "encoders=stage")
    expected = tmp_path / "weights" / "pretrained" / f"{synthetic_root.name}_efficientnet_b0_32x64.pt"
    with pytest.raises(InputError) as err:
        apply_encoders(cfg)
    assert str(err.value) == (
        f"encoders=stage: no pretraining-stage weights for seq_deepipc at {expected}; write them with "
        f"python -m seqdeepipc.pretrain model=seq_deepipc data.root={synthetic_root} (or make pretrain)"
    )
    cfg = train_cfg(synthetic_root, tmp_path, "encoders=coco")
    with pytest.raises(InputError, match="encoders must be null, stage or imagenet, got 'coco'"):
        apply_encoders(cfg)

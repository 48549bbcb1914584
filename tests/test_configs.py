"""Hydra composition: every model × K composes, bad choices fail at compose time with the allowed values."""

from __future__ import annotations

import pytest
import torch
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from seqdeepipc import config
from seqdeepipc.config import check_seq, compose_app
from seqdeepipc.nets import list_models

MODELS = list_models()


def compose_train(*overrides: str):
    return config.compose_train(["paths.root_dir=/tmp/seqdeepipc", *overrides])


def test_paths_resolve_outside_a_run_as_a_run_resolves_them(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SEQDEEPIPC_ROOT", raising=False)
    assert config.compose_train(["seq=1"]).paths.log_dir == f"{tmp_path.resolve()}/logs"
    monkeypatch.setenv("SEQDEEPIPC_ROOT", "/env/root")
    assert config.compose_train([]).paths.log_dir == "/env/root/logs"
    cfg = config.compose_train(["paths.root_dir=/data/x"])
    assert (cfg.paths.log_dir, cfg.paths.data_dir) == ("/data/x/logs", "/data/x/data")
    assert (
        config.compose_train(["paths.root_dir=/data/x", "paths.log_dir=/mnt/logs"]).paths.log_dir
        == "/mnt/logs"
    )


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seq", [1, 2, 3])
def test_every_model_and_k_composes(model, seq):
    cfg = compose_train(f"model={model}", f"seq={seq}")
    data = OmegaConf.to_container(cfg.data, resolve=True)
    net = OmegaConf.to_container(cfg.model.net, resolve=True)
    assert data["seq_len"] == seq
    assert net["name"] == model == cfg.model.name
    assert net["control_dim"] == data["control_dim"] == 3


def test_k_outside_range_fails_with_allowed_values():
    cfg = compose_train("seq=4")
    with pytest.raises(Exception, match=r"seq=4 is not allowed.*one of 1, 2, 3"):
        OmegaConf.to_container(cfg.data, resolve=True)
    with pytest.raises(ValueError, match="one of 1, 2, 3"):
        check_seq("2.5")


def test_unknown_model_lists_the_options():
    with pytest.raises(ConfigCompositionException) as err:
        compose_train("model=transfuser")
    text = str(err.value) + str(err.value.__cause__)
    for name in MODELS:
        assert name in text


@pytest.mark.parametrize("variant", ["paper", "authors"])
def test_variants_define_the_same_switches(variant):
    paper = OmegaConf.to_container(compose_train("variant=paper").variant)
    other = OmegaConf.to_container(compose_train(f"variant={variant}").variant)
    assert paper.keys() == other.keys()
    assert other["name"] == variant


def test_authors_variant_reaches_data_and_model():
    cfg = compose_train("variant=authors", "model=seq_deepipc", "variant.temporal_fusion=ema")
    assert cfg.data.invalid_points == "authors"
    assert cfg.data.speed_unit == "authors_kmh_x25"
    with torch.device("meta"):  # the options the net was built with, no weights
        net = instantiate(cfg.model.net)
    assert (net.config["bev_grid"], net.config["rgb_order"], net.config["mgn_bottleneck"]) == (
        "authors",
        "bgr",
        "as_coded",
    )
    assert net.config["temporal_fusion"] == "ema"  # one switch set on its own


@pytest.mark.parametrize("profile", ["paper", "quick", "demo", "smoke"])
def test_profiles_compose(profile):
    cfg = compose_train(f"profile={profile}")
    assert cfg.data.batch_size >= 1
    assert "max_epochs" in cfg.trainer


@pytest.mark.parametrize(
    "command", [["evaluate", "ckpt_path=x.ckpt"], ["pretrain"]], ids=["evaluate", "pretrain"]
)
@pytest.mark.parametrize("profile", ["paper", "quick", "demo", "smoke"])
def test_every_profile_composes_for_the_commands_that_take_one(command, profile):
    """The profiles override the speed group: a command that takes ``profile=`` must have it too."""
    cfg = compose_app(command[0], [f"profile={profile}", "paths.root_dir=/tmp", *command[1:]])
    assert cfg.data.batch_size >= 1


def test_demo_profile_is_the_quick_profile_for_8_epochs():
    demo, quick = (OmegaConf.to_container(compose_train(f"profile={p}")) for p in ("demo", "quick"))
    assert demo["trainer"].pop("max_epochs") == 8 and quick["trainer"].pop("max_epochs") == 10
    assert demo == quick

"""The user's own config folder: found on the search path, extends the package's configs, and a missing
folder or an unknown choice fails with a message naming it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from seqdeepipc import config
from seqdeepipc.errors import InputError

USER_CONF = Path(__file__).resolve().parents[1] / "examples" / "user_conf"


def compose(*overrides: str):
    return config.compose_train(["paths.root_dir=/tmp/seqdeepipc", f"hydra.searchpath=[file://{USER_CONF}]",
                                 *overrides])  # fmt: skip


def test_command_line_folders_are_found():
    argv = ["model=aim_mt", "hydra.searchpath=[file:///a/b, 'file:///c',pkg://x.conf]", "-cd", "/d",
            "--config-dir=/e", "+hydra.searchpath=[rel/dir]"]  # fmt: skip
    assert config.user_config_dirs(argv) == [
        ("hydra.searchpath", "/a/b"),
        ("hydra.searchpath", "/c"),
        ("-cd", "/d"),
        ("--config-dir", "/e"),
        ("hydra.searchpath", "rel/dir"),
    ]


def test_missing_or_wrong_folder_is_refused(tmp_path):
    config.check_user_config_dirs([f"hydra.searchpath=[file://{USER_CONF}]", f"-cd={tmp_path}"])  # fine
    with pytest.raises(
        InputError, match=r"hydra.searchpath: the user config folder '/no/such' does not exist"
    ):
        config.check_user_config_dirs(["hydra.searchpath=[file:///no/such]"])
    (tmp_path / "f.yaml").write_text("a: 1\n")
    with pytest.raises(InputError, match=r"--config-dir: the user config folder '.*f.yaml' is not a folder"):
        config.check_user_config_dirs(["--config-dir", str(tmp_path / "f.yaml")])
    with pytest.raises(InputError, match=r"-cd: the user config folder '' is empty"):
        config.check_user_config_dirs(["-cd"])


def test_user_data_config_extends_the_package_one(monkeypatch):
    monkeypatch.setenv("MY_RECORDINGS", "/mnt/go2")
    cfg = compose("data=my_recordings", "model=aim_mt", "seq=1")
    package = compose("data=go2", "data.root=/mnt/go2", "model=aim_mt", "seq=1")
    mine = OmegaConf.to_container(cfg.data, resolve=True)
    theirs = OmegaConf.to_container(package.data, resolve=True)
    assert mine.pop("frame_rate_hz") == 15.0 and "frame_rate_hz" not in theirs
    assert mine == theirs  # everything else is the package's go2 config


def test_user_experiment_sets_a_whole_run():
    cfg = compose("experiment=my_study")
    assert (cfg.model.name, cfg.seq, cfg.logger.experiment_name) == ("seq_deepipc", 3, "my_study")
    assert cfg.data.frame_rate_hz == 15.0
    assert cfg.trainer.max_epochs == compose("profile=quick").trainer.max_epochs


def test_unknown_choice_lists_the_user_options_too():
    with pytest.raises(ConfigCompositionException) as err:
        compose("data=my_recordngs")
    text = str(err.value)
    assert "Could not find 'data/my_recordngs'" in text
    for name in ("go2", "my_recordings", "synthetic"):
        assert f"\t{name}" in text


def test_entry_point_refuses_a_missing_folder_before_hydra(tmp_path, monkeypatch, capsys):
    from seqdeepipc import evaluate

    missing = tmp_path / "nope"
    monkeypatch.setattr(sys, "argv", ["seqdeepipc.evaluate", f"hydra.searchpath=[file://{missing}]"])
    with pytest.raises(SystemExit) as err:
        evaluate.main()
    assert err.value.code == 2  # an input error (seqdeepipc.config.hydra_main): one line on stderr
    message = (
        f"seqdeepipc.evaluate: error: hydra.searchpath: the user config folder '{missing}' does not exist"
    )
    assert capsys.readouterr().err.startswith(message)

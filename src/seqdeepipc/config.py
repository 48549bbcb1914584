"""Hydra/OmegaConf glue shared by the entry points: the config folder and the resolvers.

Importing this module registers the resolvers, so a composed config resolves the same way in the
entry points, the tests and a notebook.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

# Shipped inside the package, so a wheel install finds them from any folder.
CONF_DIR = Path(__file__).resolve().parent / "conf"
ALLOWED_SEQ = (1, 2, 3)


def check_seq(k) -> int:
    """The sequence length K, refused at compose time unless it is one of ALLOWED_SEQ."""
    try:
        value = int(k)
    except (TypeError, ValueError):
        value = None
    if value not in ALLOWED_SEQ or str(k).strip() != str(value):
        allowed = ", ".join(map(str, ALLOWED_SEQ))
        raise ValueError(f"seq={k!r} is not allowed: K (the number of input frames) must be one of {allowed}")
    return value


def default_root_dir() -> Path:
    """``paths.root_dir`` as conf/paths/default.yaml resolves it in a run: $SEQDEEPIPC_ROOT, else the cwd."""
    return Path(os.environ.get("SEQDEEPIPC_ROOT") or Path.cwd()).resolve()


def compose_train(overrides: Sequence[str] = ()) -> DictConfig:
    """conf/train.yaml with ``overrides``, outside a Hydra run, its paths as ``seqdeepipc.train`` would
    resolve them: ``${hydra:runtime.cwd}`` has no value here, so an un-overridden ``paths.root_dir`` is
    set to :func:`default_root_dir` (after composing: a path needs no quoting that way)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))
    if not any(o.split("=", 1)[0].lstrip("+~") == "paths.root_dir" for o in overrides):
        cfg.paths.root_dir = str(default_root_dir())
    return cfg


def _pid() -> str:
    return str(os.getpid())


for _name, _fn in {"check_seq": check_seq, "pid": _pid}.items():
    if not OmegaConf.has_resolver(_name):
        OmegaConf.register_new_resolver(_name, _fn)

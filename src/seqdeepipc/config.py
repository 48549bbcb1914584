"""Hydra/OmegaConf glue shared by the entry points: the config folder and the resolvers.

Importing this module registers the resolvers, so a composed config resolves the same way in the
entry points, the tests and a notebook.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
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


def _pid() -> str:
    import os

    return str(os.getpid())


for _name, _fn in {"check_seq": check_seq, "pid": _pid}.items():
    if not OmegaConf.has_resolver(_name):
        OmegaConf.register_new_resolver(_name, _fn)

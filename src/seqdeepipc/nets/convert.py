"""Convert an authors' state dict into a seqdeepipc net file, or back.

    python -m seqdeepipc.nets.convert src=IN.pth dst=OUT.pt layout=seq_deepipc_rb15
    python -m seqdeepipc.nets.convert src=OURS.pt dst=AUTHORS.pth layout=seq_deepipc_rb15 to_authors=true

``src`` is read with ``torch.load(weights_only=True)``; the authors' file must be a plain state dict (what
their ``torch.save(model.state_dict())`` wrote). Loading is strict: a key that does not fit is an error,
named with the file (and the layouts the keys do fit, when ``layout=`` is the wrong one).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from seqdeepipc.errors import InputError
from seqdeepipc.nets.base import count_parameters
from seqdeepipc.nets.checkpoint_io import load_checkpoint
from seqdeepipc.nets.checkpoints import (
    LAYOUTS,
    authors_key_to_ours,
    load_authors_state_dict,
    load_net,
    save_net,
    to_authors_state_dict,
)

AUTHORS_FILE = "a state dict (str -> Tensor, what the authors' torch.save(model.state_dict()) writes)"


def read_authors_state_dict(path: Path) -> dict:
    """The authors' ``.pth`` state dict at ``path`` (ValueError naming the file otherwise)."""
    state = load_checkpoint(path, what=AUTHORS_FILE, remedy="re-copy it")
    if "seqdeepipc" in state:
        raise ValueError(
            f"{path}: a seqdeepipc training checkpoint, not an authors' state dict: export it directly "
            "(python -m seqdeepipc.export ckpt_path=...) or load it with seqdeepipc.load"
        )
    if state.get("format") == "seqdeepipc-net":
        raise ValueError(f"{path}: already a seqdeepipc net file; to_authors=true converts it back")
    return state


def fitting_layouts(state: dict) -> list[str]:
    """The authors' layouts whose key names ``state`` has: every key under one of the layout's prefixes,
    every prefix used (the hint for a wrong layout=; names only, so it is instant)."""
    keys = [k for k in state if isinstance(k, str)]
    return [
        name
        for name, spec in sorted(LAYOUTS.items())
        if keys
        and all(authors_key_to_ours(name, k) is not None for k in keys)
        and all(any(k.startswith(old) for k in keys) for old, _ in spec.prefixes)
    ]


def convert(src: Path, dst: Path, layout: str, to_authors: bool = False) -> str:
    """Run one conversion; returns a one-line summary."""
    if to_authors:
        net = load_net(src)
        dst.parent.mkdir(parents=True, exist_ok=True)
        torch.save(to_authors_state_dict(net, layout), dst)
        return f"wrote {dst}: authors' layout {layout} from {net.name} ({count_parameters(net):,} parameters)"
    state = read_authors_state_dict(src)
    try:
        net = load_authors_state_dict(layout, state)
    except ValueError as err:  # name the file, and the layout it is when layout= is wrong
        fits = [name for name in fitting_layouts(state) if name != layout]
        hint = f"\nits key names are those of layout={' or '.join(fits)}" if fits else ""
        raise ValueError(f"{src}: {err}{hint}") from err
    save_net(net, dst)
    return f"wrote {dst}: {net.name} ({count_parameters(net):,} parameters) from authors' layout {layout}"


# The registry imports every module of nets/ to find the models, and the loader of a trained net must not
# pull in Hydra or OmegaConf (seqdeepipc.load, the robot): this module imports them only in main().
MISSING = "???"  # OmegaConf's value for "required, not given" (omegaconf.MISSING)


@dataclass
class ConvertConfig:
    src: str = MISSING  # the input file: an authors' .pth, or one of our net files with to_authors=true
    dst: str = MISSING  # the output file
    layout: str = MISSING  # the authors' state-dict layout (nets.checkpoints.LAYOUTS, e.g. seq_deepipc_rb15)
    to_authors: bool = False  # write our net file src in the authors' layout instead


def run(cfg: ConvertConfig) -> None:
    if cfg.layout not in LAYOUTS:
        raise InputError(
            f"layout={cfg.layout!r}: not an authors' layout; expected one of {', '.join(sorted(LAYOUTS))}"
        )
    try:
        print(convert(Path(cfg.src), Path(cfg.dst), cfg.layout, cfg.to_authors))
    except ValueError as err:  # the files' contents (checked by the loaders): the user's input, by name
        raise InputError(str(err)) from err


def main() -> None:
    from seqdeepipc.config import hydra_main

    hydra_main("nets.convert", schema=ConvertConfig)(run)()


if __name__ == "__main__":
    main()

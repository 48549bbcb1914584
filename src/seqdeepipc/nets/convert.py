"""Convert an authors' state dict into a seqdeepipc net file, or back.

    python -m seqdeepipc.nets.convert IN.pth OUT.pt --layout seq_deepipc_rb15
    python -m seqdeepipc.nets.convert OURS.pt AUTHORS.pth --layout seq_deepipc_rb15 --to-authors

IN is read with ``torch.load(weights_only=True)``; the authors' file must be a plain state dict (what
their ``torch.save(model.state_dict())`` wrote). Loading is strict: a key that does not fit is an error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional

import torch

from seqdeepipc.nets.base import count_parameters
from seqdeepipc.nets.checkpoints import (
    LAYOUTS,
    load_authors_state_dict,
    load_net,
    save_net,
    to_authors_state_dict,
)


def read_authors_state_dict(path: Path) -> dict:
    """The authors' ``.pth`` state dict at ``path`` (ValueError naming the file otherwise)."""
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling refuses anything but tensors and plain containers
        raise ValueError(f"{path}: not a state dict readable with weights_only=True ({err})") from err
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a state dict (str -> Tensor), got {type(state).__name__}")
    return state


def convert(src: Path, dst: Path, layout: str, to_authors: bool = False) -> str:
    """Run one conversion; returns a one-line summary."""
    if to_authors:
        net = load_net(src)
        dst.parent.mkdir(parents=True, exist_ok=True)
        torch.save(to_authors_state_dict(net, layout), dst)
        return f"wrote {dst}: authors' layout {layout} from {net.name} ({count_parameters(net):,} parameters)"
    net = load_authors_state_dict(layout, read_authors_state_dict(src))
    save_net(net, dst)
    return f"wrote {dst}: {net.name} ({count_parameters(net):,} parameters) from authors' layout {layout}"


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m seqdeepipc.nets.convert", description=__doc__.split("\n")[0]
    )
    parser.add_argument("src", type=Path, help="input file (authors' .pth, or ours with --to-authors)")
    parser.add_argument("dst", type=Path, help="output file")
    parser.add_argument(
        "--layout", required=True, choices=sorted(LAYOUTS), help="the authors' state-dict layout"
    )
    parser.add_argument(
        "--to-authors", action="store_true", help="export our net file to the authors' layout"
    )
    args = parser.parse_args(argv)
    try:
        print(convert(args.src, args.dst, args.layout, args.to_authors))
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

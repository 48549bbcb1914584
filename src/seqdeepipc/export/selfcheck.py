"""``python -m seqdeepipc.export.selfcheck out=logs/runtime-check``: the runtime check's inputs.

    python -m seqdeepipc.export.selfcheck [out=DIR] [seed=0] [frames=40] [frame_size=32x64] [input_size=32x64]

``make runtime-check``'s first step, in the project venv (docs/deploy.md): one synthetic test route
(``<out>/data``, a dataset root with a single test route) and a freshly built net file of the proposed
model at a small input size (``<out>/net.pt``), which the recipe exports (``python -m seqdeepipc.export``)
and then runs through the runtime in both venvs (``python -m seqdeepipc.runtime.selfcheck record`` /
``check``). It needs the data writer and the networks, so it lives on this side: the runtime imports
neither. A dataset already at ``<out>/data`` from the same settings is kept; other settings rewrite it.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from seqdeepipc.config import hydra_main, parse_size
from seqdeepipc.data import layout
from seqdeepipc.errors import InputError
from seqdeepipc.nets import build_net, proposed_model
from seqdeepipc.nets.checkpoints import save_net
from seqdeepipc.synthetic import generate
from seqdeepipc.synthetic.writer import GENERATOR_VERSION

ROUTES = (0, 0, 1)  # train, val, test: one test route


@dataclass
class PrepareCommand:
    out: str = "logs/runtime-check"  # <out>/data (a dataset root with one test route) and <out>/net.pt
    seed: int = 0  # the synthetic world's and the net's initial weights'
    frames: int = 40  # frames of the route
    frame_size: str = "32x64"  # the camera's H x W
    input_size: str = "32x64"  # the net's input H x W (its BEV grid too); the export's net_file.input_size


@dataclass(frozen=True)
class Prepared:
    """What :func:`prepare` wrote: the net file, the route folder and the dataset root above it."""

    net_file: Path
    route: Path
    data: Path


def _hw(value, key: str) -> tuple[int, int]:
    """``value`` (``"HxW"`` or ``(H, W)``) as (H, W) of at least 2 x 2 pixels."""
    h, w = parse_size(value, key)
    if h < 2 or w < 2:
        raise InputError(f"{key}={value!r}: must be at least 2x2")
    return h, w


def _same_dataset(data: Path, seed: int, frames: int, frame_hw: tuple[int, int]) -> bool:
    """Whether ``data`` already holds the dataset these settings write."""
    meta = layout.read_metadata(data)
    camera = meta.get("camera") or {}
    return (
        meta.get("generator_version") == GENERATOR_VERSION
        and meta.get("seed") == seed
        and meta.get("frames_per_route") == frames
        and (camera.get("height"), camera.get("width")) == frame_hw
        and [len(meta.get("routes", {}).get(split) or []) for split in layout.SPLITS] == list(ROUTES)
    )


def prepare(
    out: str | Path,
    seed: int = 0,
    frames: int = 40,
    frame_size: str | tuple[int, int] = (32, 64),
    input_size: str | tuple[int, int] = (32, 64),
) -> Prepared:
    """The route (``frames`` frames of ``frame_size`` H x W, world ``seed``) and the net file (the proposed
    model at ``input_size`` H x W, a BEV net's grid the same, initial weights from ``seed``) under ``out``.
    A size is ``"HxW"`` or ``(H, W)``."""
    if int(frames) < 1:
        raise InputError(f"frames={frames}: expected at least 1")
    frame_hw = _hw(frame_size, "frame_size")
    h, w = _hw(input_size, "input_size")
    out = Path(out)
    data = out / "data"
    if not _same_dataset(data, int(seed), int(frames), frame_hw):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            generate(data, routes=ROUTES, frames=int(frames), size=(frame_hw[1], frame_hw[0]), seed=int(seed),
                     workers=1, progress=False, overwrite=True)  # fmt: skip
    torch.manual_seed(int(seed))
    net = build_net(proposed_model(), bev_rows=h, bev_cols=w).eval()  # a BEV net: its grid = the input
    net_file = save_net(net, out / "net.pt")
    route = layout.split_dir(data, "test") / layout.route_names(data, "test")[0]
    return Prepared(net_file=net_file, route=route, data=data)


@hydra_main("export.selfcheck", schema=PrepareCommand)
def main(cfg: PrepareCommand) -> None:
    prepared = prepare(
        cfg.out, seed=cfg.seed, frames=cfg.frames, frame_size=cfg.frame_size, input_size=cfg.input_size
    )
    print(json.dumps({k: str(v) for k, v in vars(prepared).items()}))


if __name__ == "__main__":
    main()

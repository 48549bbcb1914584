"""``python -m seqdeepipc.synthetic out=DIR``: write a synthetic Go2 dataset root.

    python -m seqdeepipc.synthetic out=DIR [routes=16,5,5] [frames=200] [size=144x256] [seed=S]
        [workers=N] [realism=none] [effects.EFFECT=on|off] [effects.EFFECT.FIELD=VALUE]
        [world.PART.FIELD=VALUE] [overwrite=true] [progress=false]

``size`` is the raw image's H x W (rows x columns). ``realism=all`` (the default) or ``none`` switches every
sensor effect on or off; ``effects.*`` then sets single effects (``effects.close_occlusion=off``,
``effects.motion_blur.exposure_s=0.016``; with fields of its own, switch an effect with
``effects.depth_holes.enabled=on``). ``world.*`` sets any field of the world (``world.route.rp_max_spacing_m=30``,
a pair as ``world.route.map_error_m=[0.5,1.5]``). docs/synthetic.md lists the parts, effects and fields.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from seqdeepipc.config import hydra_main, parse_size
from seqdeepipc.errors import InputError
from seqdeepipc.synthetic.writer import FRAMES_PER_ROUTE


@dataclass
class SyntheticCommand:
    out: str = MISSING  # the dataset root to write
    routes: list[int] = field(default_factory=lambda: [16, 5, 5])  # TRAIN,VAL,TEST route counts
    frames: int = FRAMES_PER_ROUTE  # frames per route (200 = 50 s at 4 Hz)
    size: str = "144x256"  # the raw images' H x W
    seed: int = 0  # the worlds' seed
    workers: int | None = None  # processes; null = every core
    realism: str = "all"  # all | none: every sensor effect on or off, before effects.* sets single ones
    effects: dict[str, Any] = field(default_factory=dict)  # EFFECT=on|off, EFFECT.FIELD=VALUE
    world: dict[str, Any] = field(
        default_factory=dict
    )  # PART.FIELD=VALUE (route, campus, teleop, crowd, ...)
    overwrite: bool = False  # replace an existing dataset at out
    progress: bool = True  # the progress bar


def dotted(options: dict, prefix: str = "") -> list[str]:
    """``{"route": {"map_error_m": [0.5, 1.5]}}`` -> ``["route.map_error_m=0.5,1.5"]``: the nested keys Hydra
    made of ``world.route.map_error_m=[0.5,1.5]`` as the world's and the realism's ``KEY=VALUE`` items."""
    items = []
    for key, value in options.items():
        if isinstance(value, dict):
            items += dotted(value, f"{prefix}{key}.")
        else:
            text = ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
            items.append(f"{prefix}{key}={'on' if value is True else 'off' if value is False else text}")
    return items


@hydra_main("synthetic", schema=SyntheticCommand)
def main(cfg: SyntheticCommand) -> None:
    from seqdeepipc.synthetic.realism import parse_overrides
    from seqdeepipc.synthetic.writer import SyntheticConfig, generate

    if len(cfg.routes) != 3 or min(cfg.routes) < 0:
        raise InputError(f"routes={list(cfg.routes)}: expected TRAIN,VAL,TEST non-negative route counts")
    if cfg.frames < 1:
        raise InputError(f"frames={cfg.frames}: must be at least 1")
    h, w = parse_size(cfg.size)
    if h < 2 or w < 2:
        raise InputError(f"size={cfg.size!r}: must be at least 2x2")
    if cfg.realism not in ("all", "none"):
        raise InputError(f"realism={cfg.realism!r}: expected all or none (effects.EFFECT=on|off sets one)")
    try:
        config = SyntheticConfig().with_options(dotted(cfg.world))
        config.check()
    except ValueError as e:
        raise InputError(f"world: {e}") from e
    try:
        realism = parse_overrides([cfg.realism, *dotted(cfg.effects)])
        realism.check(config.frame_rate_hz)
    except ValueError as e:
        raise InputError(f"effects: {e}") from e
    stats = generate(
        cfg.out,
        tuple(cfg.routes),
        cfg.frames,
        (w, h),
        cfg.seed,
        cfg.workers if cfg.workers is not None else os.cpu_count() or 1,
        progress=cfg.progress,
        overwrite=cfg.overwrite,
        config=dataclasses.replace(config, realism=realism),
    )
    print(json.dumps(stats))


if __name__ == "__main__":
    main()

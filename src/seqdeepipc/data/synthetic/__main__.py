"""``python -m seqdeepipc.data.synthetic --out DIR``: write a synthetic Go2 dataset root."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys


def _routes(text: str) -> tuple[int, int, int]:
    try:
        parts = tuple(int(v) for v in text.split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3 or min(parts) < 0:
        raise argparse.ArgumentTypeError(
            f"--routes expects TRAIN,VAL,TEST non-negative integers, got {text!r}"
        )
    return parts  # type: ignore[return-value]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size expects WIDTHxHEIGHT, e.g. 256x144, got {text!r}") from None
    if w < 2 or h < 2:
        raise argparse.ArgumentTypeError(f"--size must be at least 2x2, got {text!r}")
    return w, h


def main(argv: list[str] | None = None) -> int:
    from seqdeepipc.data.synthetic.realism import RealismConfig, parse_overrides
    from seqdeepipc.data.synthetic.writer import FRAMES_PER_ROUTE, SyntheticConfig, generate

    ap = argparse.ArgumentParser(prog="python -m seqdeepipc.data.synthetic", description=__doc__)
    ap.add_argument("--out", required=True, help="dataset root to write")
    ap.add_argument("--routes", type=_routes, default=(16, 5, 5), help="TRAIN,VAL,TEST route counts (16,5,5)")
    ap.add_argument(
        "--frames",
        type=int,
        default=FRAMES_PER_ROUTE,
        help=f"frames per route ({FRAMES_PER_ROUTE} = 50 s at 4 Hz)",
    )
    ap.add_argument("--size", type=_size, default=(256, 144), help="raw image WIDTHxHEIGHT (256x144)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all cores)")
    ap.add_argument(
        "--realism",
        action="append",
        default=[],
        metavar="OPTION",
        help="sensor realism (all on by default): none, all, EFFECT=on|off, EFFECT.FIELD=VALUE; repeatable, "
        "space-separated; "
        f"effects: {', '.join(RealismConfig.effects())} (docs/synthetic.md)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PART.FIELD=VALUE",
        help="a world option, repeatable, e.g. route.rp_max_spacing_m=40 campus.obstacles_per_100m=4 "
        "(parts: route, campus, teleop, crowd, gait, kinematics, camera, ...; docs/synthetic.md)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.frames < 1:
        ap.error(f"--frames must be at least 1, got {a.frames}")
    try:
        config = SyntheticConfig().with_options([part for text in a.set for part in text.split()])
        config.check()
    except ValueError as e:
        ap.error(f"--set: {e}")
    try:
        realism = parse_overrides([part for text in a.realism for part in text.split()])
        realism.check(config.frame_rate_hz)
    except ValueError as e:
        ap.error(f"--realism: {e}")
    stats = generate(
        a.out,
        a.routes,
        a.frames,
        a.size,
        a.seed,
        a.workers,
        progress=not a.no_progress,
        overwrite=a.overwrite,
        config=dataclasses.replace(config, realism=realism),
    )
    print(json.dumps(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m seqdeepipc.nets``: the registered models.

python -m seqdeepipc.nets            # a table: name, display name, parameters, inputs, tasks, study
python -m seqdeepipc.nets --names    # comma-separated names (the Makefile's default MODELS uses --study)
python -m seqdeepipc.nets --names --option control_activation   # the models whose builder has that option
python -m seqdeepipc.nets --names --study --rgb-encoder          # the study models with an RGB encoder (make pretrain)
"""

from __future__ import annotations

import argparse

from seqdeepipc.nets import build_net
from seqdeepipc.nets.encoders import rgb_encoder
from seqdeepipc.nets.registry import get_spec, list_models


def table(names: list[str]) -> str:
    lines = [
        "| model | display | parameters | inputs | tasks | study | authors' layouts |",
        "|---|---|---:|---|---|---|---|",
    ]
    for name in names:
        spec = get_spec(name)
        lines.append(
            f"| {name} | {spec.display} | {spec.params:,} | {spec.inputs_text} | {', '.join(spec.tasks)} | "
            f"{'yes' if spec.study else 'opt-in'} | {', '.join(spec.layouts) or '–'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m seqdeepipc.nets", description="List the registered models."
    )
    parser.add_argument("--names", action="store_true", help="print the names, comma-separated")
    parser.add_argument("--study", action="store_true", help="only the default study's models (make sweep)")
    parser.add_argument(
        "--option",
        metavar="NAME",
        help="only the models whose builder takes option NAME (e.g. control_activation)",
    )
    parser.add_argument(
        "--rgb-encoder",
        action="store_true",
        help="only the models with a 3-channel RGB encoder, the ones ImageNet weights start (make pretrain)",
    )
    args = parser.parse_args(argv)
    names = [
        n
        for n in list_models(study_only=args.study)
        if (args.option is None or args.option in get_spec(n).options)
        and (not args.rgb_encoder or rgb_encoder(build_net(n)) is not None)
    ]
    print(",".join(names) if args.names else table(names))


if __name__ == "__main__":
    main()

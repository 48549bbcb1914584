"""``python -m seqdeepipc.nets``: the registered models.

python -m seqdeepipc.nets                          # a table: name, display name, parameters, inputs, tasks, study
python -m seqdeepipc.nets names=true study=true    # comma-separated names (the Makefile's default MODELS)
python -m seqdeepipc.nets names=true option=control_activation      # the models whose builder has that option
python -m seqdeepipc.nets names=true study=true rgb_encoder=true    # the study models with an RGB encoder (make pretrain)
python -m seqdeepipc.nets names=true option=route_point_scale by_cost=true   # make study's CPU models, cheapest first
python -m seqdeepipc.nets names=true camera=false                   # the blind policies (the camera gain's reference)
"""

from __future__ import annotations

from dataclasses import dataclass

from seqdeepipc.config import hydra_main
from seqdeepipc.nets import build_net
from seqdeepipc.nets.encoders import rgb_encoder
from seqdeepipc.nets.registry import get_spec, list_models


@dataclass
class NetsConfig:
    names: bool = False  # print the names, comma-separated, instead of the table
    study: bool = False  # only the default study's models (make sweep)
    option: str | None = None  # only the models whose builder takes this option (e.g. control_activation)
    rgb_encoder: bool = False  # only the models with a 3-channel RGB encoder, the ones ImageNet weights start
    camera: bool | None = None  # only the models with a camera (true) or without (false: blind policies)
    proposed: bool = False  # only the paper's own model
    by_cost: bool = False  # cheapest to train first (the registry's cost), instead of the registry's order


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


def chosen(cfg: NetsConfig) -> list[str]:
    """The registered models ``cfg`` picks, in the registry's order (``by_cost``: cheapest first)."""
    names = [
        n
        for n in list_models(study_only=cfg.study)
        if (cfg.option is None or cfg.option in get_spec(n).options)
        and (cfg.camera is None or get_spec(n).camera == cfg.camera)
        and (not cfg.proposed or get_spec(n).proposed)
        and (not cfg.rgb_encoder or rgb_encoder(build_net(n)) is not None)
    ]
    return sorted(names, key=lambda n: get_spec(n).cost) if cfg.by_cost else names


@hydra_main("nets", schema=NetsConfig)
def main(cfg: NetsConfig) -> None:
    names = chosen(cfg)
    print(",".join(names) if cfg.names else table(names))


if __name__ == "__main__":
    main()

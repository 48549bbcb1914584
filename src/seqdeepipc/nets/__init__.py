"""The four networks (Seq-DeepIPC, DeepIPC, AIM-MT, Huang et al.) and the authors' checkpoint import.

``build_net(name, **options)`` builds a net; ``net.config`` holds its complete options, so
``build_net(net.name, **net.config)`` rebuilds it. ``load_authors_state_dict(layout, state_dict)``
returns a net configured as the authors' code with their weights, loaded strictly.
"""

from seqdeepipc.nets.base import DrivingNet, count_parameters
from seqdeepipc.nets.checkpoints import (
    LAYOUTS,
    load_authors_state_dict,
    load_net,
    save_net,
    to_authors_state_dict,
)
from seqdeepipc.nets.registry import NETS, VARIANT_SWITCHES, build_net, variant_options

__all__ = [
    "LAYOUTS",
    "NETS",
    "VARIANT_SWITCHES",
    "DrivingNet",
    "build_net",
    "count_parameters",
    "load_authors_state_dict",
    "load_net",
    "save_net",
    "to_authors_state_dict",
    "variant_options",
]

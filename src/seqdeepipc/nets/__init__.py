"""The networks, their registry, and the authors' checkpoint import.

``list_models()`` names every registered model in table order, ``get_spec(name)`` tells its facts,
``build_net(name, **options)`` builds it; ``net.config`` holds its complete options, so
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
from seqdeepipc.nets.registry import (
    ModelSpec,
    build_net,
    display_name,
    get_spec,
    list_models,
    proposed_model,
    register_model,
    variant_options,
    variant_switches,
)

__all__ = [
    "LAYOUTS",
    "DrivingNet",
    "ModelSpec",
    "build_net",
    "count_parameters",
    "display_name",
    "get_spec",
    "list_models",
    "load_authors_state_dict",
    "load_net",
    "proposed_model",
    "register_model",
    "save_net",
    "to_authors_state_dict",
    "variant_options",
    "variant_switches",
]

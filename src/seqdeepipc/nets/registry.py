"""The model registry: the one list of models and every fact the tools need about each.

A net file registers its builder (torchvision's ``register_model`` style)::

    @register_model(display="AIM-MT", row=20, cost=1.7)
    def aim_mt(*, n_waypoints: int = 5, ...) -> AimMT: ...

The name is the builder's. What the net itself declares (tasks, input keys, parameter count) is read
from a net built once on the meta device, so it is written only in the net's class. The options a
variant sets are the builder's options that ``conf/variant/<name>.yaml`` defines (or the ones a spec
names in ``variant_keys``). Every module of ``seqdeepipc.nets`` is imported on first use, and so is every
``seqdeepipc.models`` entry point of an installed package: adding a model is one net file plus one
``conf/model/<name>.yaml`` (docs/models.md#adding-a-model).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import torch

from seqdeepipc.nets.base import DrivingNet, count_parameters

VARIANTS = ("paper", "authors")
CAMERA_KEYS = ("rgb", "points", "depth")  # the batch keys the ZED camera gives (docs/batch.md)
VARIANT_DIR = Path(__file__).resolve().parent.parent / "conf" / "variant"
ENTRY_POINT_GROUP = "seqdeepipc.models"


@dataclass(frozen=True)
class ModelSpec:
    """One registered model.

    Attributes:
        name: the registry name (``model=<name>``, ``build_net(name)``); the builder's name.
        builder: keyword-only function returning a ``DrivingNet``; its defaults are the paper's values.
        display: the name the tables print ("Seq-DeepIPC").
        row: position in Tables 2 and 3 (ascending; the paper's rows are 10, 20, 30, 40).
        cost: training cost per sample relative to the cheapest model (bench, 64 x 128): the learning
            check starts the longest first.
        study: part of the default study (``make sweep``'s models); False = opt-in.
        proposed: the paper's own model: the default reference of every comparison.
        variant_keys: the variant options the builder takes; None = every builder option the variant
            files define.
        base: for a variant of another model (``register_variant``: the same-input baselines), that
            model's name.
        fixed: the base builder's options the variant sets (they are not options of the variant).
    """

    name: str
    builder: Callable[..., DrivingNet] = field(repr=False)
    display: str
    row: int
    cost: float = 1.0
    study: bool = True
    proposed: bool = False
    variant_keys: tuple[str, ...] | None = None
    base: str | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)

    @property
    def options(self) -> dict[str, Any]:
        """The builder's options and their defaults."""
        return {n: p.default for n, p in inspect.signature(self.builder).parameters.items()}

    @property
    def tasks(self) -> tuple[str, ...]:
        return _described(self.name).tasks

    @property
    def input_keys(self) -> tuple[str, ...]:
        return _described(self.name).input_keys

    @property
    def params(self) -> int:
        """Trainable parameters with the default options."""
        return _described(self.name).params

    @property
    def camera(self) -> bool:
        """Reads a camera input (``CAMERA_KEYS``: RGB, or the stereo camera's cloud as points or depth);
        False for a blind policy, the reference that shows what the camera is worth."""
        return bool(set(self.input_keys) & set(CAMERA_KEYS))

    @property
    def inputs_text(self) -> str:
        """Table 2's "Inputs" cell in the paper's words, e.g. "RGB-D, GNSS", from the batch keys read."""
        keys = set(self.input_keys)
        words = []
        if "rgb" in keys:
            words.append("RGB-D" if keys & {"points", "depth"} else "RGB")
        if keys & {"route_points", "speed"}:
            words.append("GNSS")
        if "command" in keys and "GNSS" not in words:  # with GNSS the command is derived from it (Table 2)
            words.append("high-level command")
        return ", ".join(words)

    @property
    def has_bev(self) -> bool:
        """Has a BEV branch with a ``temporal_fusion`` switch (and a BEV grid size)."""
        return "temporal_fusion" in self.options

    @property
    def layouts(self) -> list[str]:
        """The authors' state-dict layouts that load into this model (``nets.checkpoints.LAYOUTS``)."""
        from seqdeepipc.nets.checkpoints import LAYOUTS

        return [name for name, layout in LAYOUTS.items() if layout.net == self.name]


@dataclass(frozen=True)
class _Description:
    tasks: tuple[str, ...]
    input_keys: tuple[str, ...]
    params: int


_REGISTRY: dict[str, ModelSpec] = {}


def register_model(
    *,
    display: str,
    row: int,
    cost: float = 1.0,
    study: bool = True,
    proposed: bool = False,
    variant_keys: tuple[str, ...] | None = None,
) -> Callable[[Callable[..., DrivingNet]], Callable[..., DrivingNet]]:
    """Decorator: register a builder under its own name (see ``ModelSpec`` for the fields)."""

    def register(builder: Callable[..., DrivingNet]) -> Callable[..., DrivingNet]:
        name = builder.__name__
        if name in _REGISTRY and _REGISTRY[name].builder.__wrapped__ is not builder:
            raise ValueError(f"register_model: a model called {name!r} is already registered")
        bad = [p.name for p in inspect.signature(builder).parameters.values() if p.kind is not p.KEYWORD_ONLY]
        if bad:
            raise ValueError(
                f"register_model({name!r}): the builder's options must be keyword-only, got {bad}"
            )
        build = _named_builder(name, builder, {})
        _add(ModelSpec(name, build, display, int(row), float(cost), study, proposed, variant_keys))
        return build

    return register


def register_variant(
    name: str, *, base: str, fixed: Mapping[str, Any], display: str, row: int, study: bool = False
) -> ModelSpec:
    """Register model ``name``: the builder of the (already registered) model ``base`` with the options
    ``fixed`` set, e.g. the same-input baselines. Its cost and variant keys are the base's."""
    parent = _REGISTRY.get(base)
    if parent is None:
        raise ValueError(f"register_variant({name!r}): import the module of base model {base!r} first")
    if name in _REGISTRY and _REGISTRY[name].base != base:
        raise ValueError(f"register_variant: a model called {name!r} is already registered")
    unknown = sorted(set(fixed) - set(parent.options))
    if unknown:
        raise ValueError(f"register_variant({name!r}): {base!r} has no options {unknown}")
    build = _named_builder(name, parent.builder.__wrapped__, dict(fixed))
    spec = ModelSpec(
        name, build, display, int(row), parent.cost, study, False, parent.variant_keys, base, dict(fixed)
    )
    _add(spec)
    return spec


def _named_builder(
    name: str, builder: Callable[..., DrivingNet], fixed: dict[str, Any]
) -> Callable[..., DrivingNet]:
    """``builder`` taking its options minus ``fixed``; the net it returns is called ``name`` and carries
    its complete options in ``config``, so ``build_net(net.name, **net.config)`` rebuilds it."""
    full = inspect.signature(builder)
    public = full.replace(parameters=[p for n, p in full.parameters.items() if n not in fixed])

    @functools.wraps(builder)
    def build(**options: Any) -> DrivingNet:
        bound = public.bind(**options)
        bound.apply_defaults()
        net = builder(**bound.arguments, **fixed)
        net.name = name
        net.config = {**bound.arguments, **net.config}  # a builder's resolved values (a preset's) win
        return net

    build.__signature__ = public  # what inspect.signature (the options) reports
    return build


def _add(spec: ModelSpec) -> None:
    _REGISTRY[spec.name] = spec
    _described.cache_clear()


def unregister_model(name: str) -> None:
    """Remove a model (tests that register a throwaway one clean up with this)."""
    _REGISTRY.pop(name, None)
    _described.cache_clear()


@functools.lru_cache(maxsize=1)
def _discover() -> None:
    """Import every module of ``seqdeepipc.nets`` (the built-in nets register on import) and every
    ``seqdeepipc.models`` entry point (a user's package)."""
    package = importlib.import_module("seqdeepipc.nets")
    for module in pkgutil.iter_modules(package.__path__):
        if not module.name.startswith("_"):  # not __main__ (the listing command)
            importlib.import_module(f"seqdeepipc.nets.{module.name}")
    for point in entry_points(group=ENTRY_POINT_GROUP):
        point.load()


def list_models(study_only: bool = False) -> list[str]:
    """Every registered model in table order (``row``); ``study_only`` keeps the default study's."""
    _discover()
    specs = sorted(_REGISTRY.values(), key=lambda s: (s.row, s.name))
    return [s.name for s in specs if s.study or not study_only]


def get_spec(name: str) -> ModelSpec:
    """The spec of model ``name`` (ValueError naming the registered models otherwise)."""
    _discover()
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; expected one of {list_models()}")
    return _REGISTRY[name]


def proposed_model() -> str:
    """The paper's own model (the comparisons' default reference)."""
    found = [n for n in list_models() if _REGISTRY[n].proposed]
    if len(found) != 1:
        raise ValueError(f"the registry must mark exactly one model proposed=True, found {found}")
    return found[0]


@functools.cache
def _described(name: str) -> _Description:
    with torch.device("meta"):  # no memory, no weights: the structure only
        net = build_net(name)
    return _Description(tuple(net.tasks), tuple(net.input_keys), count_parameters(net))


@functools.cache
def variant_values(variant: str) -> dict[str, Any]:
    """The keys of ``conf/variant/<variant>.yaml``."""
    import yaml

    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {list(VARIANTS)}")
    return dict(yaml.safe_load((VARIANT_DIR / f"{variant}.yaml").read_text()))


def variant_switches(name: str) -> dict[str, tuple[Any, Any]]:
    """The builder options of model ``name`` a variant sets: option -> (paper value, authors value)."""
    spec = get_spec(name)
    paper, authors = variant_values("paper"), variant_values("authors")
    keys = spec.variant_keys if spec.variant_keys is not None else [k for k in spec.options if k in paper]
    return {k: (paper[k], authors[k]) for k in keys}


def variant_options(name: str, variant: str | Mapping[str, Any]) -> dict[str, Any]:
    """The builder options of model ``name`` under ``variant`` (a name, or a composed variant config)."""
    values = variant_values(variant) if isinstance(variant, str) else variant
    return {k: values[k] for k in variant_switches(name)}


def build_net(name: str, variant: str | Mapping[str, Any] | None = None, **options: Any) -> DrivingNet:
    """Build model ``name`` from flat builder options; ``variant`` (a name or the composed ``variant``
    config) supplies the options it sets, explicit ``options`` win.

    ``net.config`` is the complete option set, so ``build_net(net.name, **net.config)`` rebuilds the net.
    """
    spec = get_spec(name)
    if variant is not None:
        options = {**variant_options(name, variant), **options}
    known = list(spec.options)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"build_net({name!r}): unknown options {unknown}; the options are {known}")
    return spec.builder(**options)


def display_name(name: str) -> str:
    """The tables' name of a model; a name the registry does not know (an old run's) prints as it is."""
    _discover()
    return _REGISTRY[name].display if name in _REGISTRY else name


def table_order(name: str) -> tuple:
    """Sort key: registered models by ``row``, unknown names after them, alphabetically."""
    _discover()
    spec = _REGISTRY.get(name)
    return (0, spec.row, name) if spec else (1, 0, name)

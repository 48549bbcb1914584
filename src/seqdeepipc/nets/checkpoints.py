"""The authors' state dicts <-> our nets, and our self-describing net files.

Our modules keep the authors' inner structure, so an authors' key maps onto ours by renaming its
top-level prefix (``conv3_ss_f.conv_block0.conv.weight`` -> ``seg_decoder.block3.conv_block0.conv.weight``).
A layout names the authors' model (``tests/data/authors_state_dicts/<layout>.json``,
docs/authors_code.md#state-dict-layouts), the net and options that
reproduce it (the authors' input normalisation, BEV grid and rounding, summed features, head
de-normalisation) and the prefix map. Loading is always strict: any missing, unexpected or mis-shaped
key raises a ValueError that lists them under both names.

Net file (``save_net`` / ``load_net``; ``torch.load(weights_only=True)`` reads it):
``{"format": "seqdeepipc-net", "version": 1, "name", "config", "state_dict"}``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from seqdeepipc.nets.base import DrivingNet
from seqdeepipc.nets.checkpoint_io import load_checkpoint
from seqdeepipc.nets.registry import build_net, list_models, variant_options

NET_FILE_FORMAT = "seqdeepipc-net"
NET_FILE_VERSION = 1
MAX_LISTED = 25  # keys listed per kind of problem in an error message

Prefixes = tuple[tuple[str, str], ...]


def _decoder_prefixes(authors_suffix: str, ours: str) -> Prefixes:
    """``conv3<suffix>.`` .. ``final<suffix>.`` -> ``<ours>.block3.`` .. ``<ours>.final.``."""
    blocks = [(f"conv{i}{authors_suffix}.", f"{ours}.block{i}.") for i in (3, 2, 1, 0)]
    return tuple(blocks) + ((f"final{authors_suffix}.", f"{ours}.final."),)


_SEG = _decoder_prefixes("_ss_f", "seg_decoder")
_PLANNER: Prefixes = (("gru.", "planner.gru."), ("pred_dwp.", "planner.waypoint_head."))
_RB15: Prefixes = (
    (("RGB_encoder.", "rgb_encoder."),)
    + _SEG
    + _decoder_prefixes("_de_f", "depth_decoder")
    + (("SC_encoder.", "bev_encoder."), ("necks_net.", "fusion."))
    + _PLANNER
    + (("mlp_controller.", "control_heads.branches."),)
)
_XR14_BODY: Prefixes = (
    (("RGB_encoder.", "rgb_encoder."),)
    + _SEG
    + (("SC_encoder.", "bev_encoder."), ("necks_net.", "fusion."))
    + _PLANNER
)
_AIM_MT: Prefixes = (
    (("RGB_encoder.", "rgb_encoder."),)
    + _SEG
    + _decoder_prefixes("_dep_f", "depth_decoder")
    + (("necks_net.", "neck."),)
    + _PLANNER
)
_HUANG: Prefixes = (
    (("RGBD_encoder.", "rgbd_encoder."),) + _SEG + (("ctrl_branch.", "control_heads.branches."),)
)


@dataclass(frozen=True)
class AuthorsLayout:
    """One authors' state-dict layout: which net, configured how, and the key prefix map."""

    name: str
    net: str
    own_options: dict[str, Any]  # on top of the authors' variant
    prefixes: Prefixes
    trainable_params: int
    source: str
    notes: str = ""

    @property
    def options(self) -> dict[str, Any]:
        """The builder options: the authors' variant, then this layout's own."""
        return {**variant_options(self.net, "authors"), **self.own_options}

    def paper_cmd4(self, trainable_params: int, source: str) -> AuthorsLayout:
        """This layout with command heads of 4 outputs (lx, ly, rx, ry), as the paper's Table 2 counts them:
        ``<name>__paper_cmd4``."""
        options = {**self.own_options, "control_dim": 4}
        name = f"{self.name}__paper_cmd4"
        return replace(self, name=name, own_options=options, trainable_params=trainable_params, source=source)


_layout = AuthorsLayout
_RB15_LAYOUT = _layout(
    "seq_deepipc_rb15", "seq_deepipc", {"control_dim": 3}, _RB15, 12_290_648,
    "oskarnatan/Seq-DeepIPC 5680f89 seqdeepipc/model.py rb15",
)  # fmt: skip
_HUANG_LAYOUT = _layout(
    "huang", "huang", {"control_dim": 3}, _HUANG, 74_953_309,
    "oskarnatan/Seq-DeepIPC 5680f89 huang/model.py huang",
)  # fmt: skip


LAYOUTS: dict[str, AuthorsLayout] = {
    spec.name: spec
    for spec in (
        _RB15_LAYOUT,
        _RB15_LAYOUT.paper_cmd4(12_291_227, "rb15 with 3 x Linear(192 -> 4) heads (Table 2's count)"),
        _layout(
            "deepipc_xr14", "deepipc", {"preset": "xr14", "bev_grid": "xr14"},
            _XR14_BODY + (("controller.", "control_heads.branches.0."),), 20_983_128,
            "oskarnatan/DeepIPC 6347bf7 xr14/model.py xr14", "256 x 512 input, +-24 m BEV, two wheel speeds",
        ),
        _layout(
            "deepipc_xr14__paper_gru7_pred5_cmd3x4", "deepipc",
            {"preset": "legged", "control_dim": 4, "n_waypoints": 5},
            _XR14_BODY + (("controller.", "control_heads.branches."),), 20_953_266,
            "xr14 with GRUCell(7, 232), 5 waypoints, 3 x (Linear(232 -> 4), ReLU) heads (Table 2's count)",
            "the legged adaptation: rb15's authors BEV grid",
        ),
        _layout(
            "aim_mt", "aim_mt", {"n_waypoints": 5}, _AIM_MT, 27_967_063,
            "oskarnatan/Seq-DeepIPC 5680f89 aim_mt/model.py aim_mt",
        ),
        _HUANG_LAYOUT,
        _HUANG_LAYOUT.paper_cmd4(74_953_360, "huang with Linear(16 -> 4) last layers (Table 2's count)"),
    )
}  # fmt: skip


def get_layout(layout: str) -> AuthorsLayout:
    """The ``AuthorsLayout`` called ``layout`` (ValueError listing the known ones otherwise)."""
    if layout not in LAYOUTS:
        raise ValueError(f"unknown authors' layout {layout!r}; expected one of {sorted(LAYOUTS)}")
    return LAYOUTS[layout]


def _rename(key: str, prefixes: Sequence[tuple[str, str]]) -> str | None:
    for old, new in prefixes:
        if key.startswith(old):
            return new + key[len(old) :]
    return None


def authors_key_to_ours(layout: str, key: str) -> str | None:
    """Our name of an authors' key under ``layout`` (None when no prefix of the layout matches)."""
    return _rename(key, get_layout(layout).prefixes)


def our_key_to_authors(layout: str, key: str) -> str | None:
    """The authors' name of our key under ``layout`` (None when no prefix matches)."""
    return _rename(key, [(new, old) for old, new in get_layout(layout).prefixes])


def _shape(t: Tensor) -> list[int]:
    return list(t.shape)


def _listed(lines: list[str]) -> list[str]:
    if len(lines) <= MAX_LISTED:
        return lines
    return lines[:MAX_LISTED] + [f"    ... and {len(lines) - MAX_LISTED} more"]


def load_state_dict_strictly(
    net: DrivingNet,
    state_dict: Mapping[str, Tensor],
    where: str,
    foreign_names: Mapping[str, str] | None = None,
    foreign_name_of_ours: Any | None = None,
) -> None:
    """Load ``state_dict`` (our key names) into ``net``; ValueError listing every problem otherwise.

    Args:
        where: what is being loaded (file, layout), for the message.
        foreign_names: our key -> the name it came under (the authors' key), to show both.
        foreign_name_of_ours: callable our key -> foreign name or None, for keys the input lacks.
    """
    expected = net.state_dict()
    foreign_names = foreign_names or {}

    def both(key: str) -> str:
        foreign = foreign_names.get(key)
        if foreign is None and foreign_name_of_ours is not None:
            foreign = foreign_name_of_ours(key)
        if foreign is None or foreign == key:
            return f"'{key}'"
        return f"'{foreign}' (ours: '{key}')"

    missing = [f"    {both(k)} {_shape(v)}" for k, v in expected.items() if k not in state_dict]
    unexpected = [f"    {both(k)} {_shape(v)}" for k, v in state_dict.items() if k not in expected]
    misshaped = [
        f"    {both(k)}: got {_shape(v)}, expected {_shape(expected[k])}"
        for k, v in state_dict.items()
        if k in expected and tuple(v.shape) != tuple(expected[k].shape)
    ]
    if missing or unexpected or misshaped:
        lines = [
            f"{where}: the state dict does not fit {net.name} ({len(missing)} missing, {len(unexpected)} "
            f"unexpected, {len(misshaped)} mis-shaped keys)"
        ]
        for title, items in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped)):
            if items:
                lines.append(f"  {title}:")
                lines.extend(_listed(items))
        raise ValueError("\n".join(lines))
    net.load_state_dict(dict(state_dict), strict=True)


def _check_state_dict(state_dict: Any, where: str) -> dict[str, Tensor]:
    if not isinstance(state_dict, Mapping) or not state_dict:
        raise ValueError(
            f"{where}: expected a non-empty state dict (str -> Tensor), got {type(state_dict).__name__}"
        )
    bad = [str(k) for k, v in state_dict.items() if not isinstance(k, str) or not isinstance(v, Tensor)]
    if bad:
        raise ValueError(f"{where}: state dict entries must be str -> Tensor; not so for {bad[:10]}")
    return dict(state_dict)


def load_authors_state_dict(layout: str, state_dict: Mapping[str, Tensor]) -> DrivingNet:
    """Build our net configured as the authors' model ``layout`` and load their ``state_dict`` strictly.

    ``layout``: one of ``LAYOUTS`` (seq_deepipc_rb15, seq_deepipc_rb15__paper_cmd4, deepipc_xr14,
    deepipc_xr14__paper_gru7_pred5_cmd3x4, aim_mt, huang, huang__paper_cmd4).
    """
    spec = get_layout(layout)
    where = f"authors' layout {layout!r}"
    state_dict = _check_state_dict(state_dict, where)
    net = build_net(spec.net, **spec.options)
    renamed: dict[str, Tensor] = {}
    origin: dict[str, str] = {}
    for key, value in state_dict.items():
        ours = _rename(key, spec.prefixes)
        ours = key if ours is None else ours  # kept as is: reported as unexpected under its own name
        if ours in renamed:
            raise ValueError(f"{where}: keys '{origin[ours]}' and '{key}' both map to '{ours}'")
        renamed[ours] = value
        origin[ours] = key
    reverse = [(new, old) for old, new in spec.prefixes]
    load_state_dict_strictly(net, renamed, where, origin, lambda k: _rename(k, reverse))
    return net


def to_authors_state_dict(net: DrivingNet, layout: str) -> OrderedDict[str, Tensor]:
    """Our ``net``'s state dict under the authors' names of ``layout`` (for export to their code).

    The net must have the layout's architecture (checked against a net built for the layout).
    """
    spec = get_layout(layout)
    if net.name != spec.net:
        raise ValueError(f"to_authors_state_dict: layout {layout!r} is a {spec.net} net, got {net.name}")
    with torch.device("meta"):  # shapes only: no memory, no init
        reference = build_net(spec.net, **{**spec.options, "pretrained": False}).state_dict()
    ours = net.state_dict()
    problems = sorted(set(reference) ^ set(ours)) + [
        k for k in ours if k in reference and tuple(ours[k].shape) != tuple(reference[k].shape)
    ]
    if problems:
        raise ValueError(
            f"to_authors_state_dict: the net's architecture is not layout {layout!r}'s "
            f"(differing keys or shapes: {problems[:10]}); build it with the layout's options {spec.options}"
        )
    reverse = [(new, old) for old, new in spec.prefixes]
    out: OrderedDict[str, Tensor] = OrderedDict()
    for key, value in ours.items():
        authors = _rename(key, reverse)
        if authors is None:
            raise ValueError(f"to_authors_state_dict: no authors' name for '{key}' in layout {layout!r}")
        out[authors] = value
    return out


# ------------------------------------------------------------------------------------- net files
def net_file_payload(net: DrivingNet) -> dict[str, Any]:
    """The dict ``save_net`` writes."""
    return {
        "format": NET_FILE_FORMAT,
        "version": NET_FILE_VERSION,
        "name": net.name,
        "config": dict(net.config),
        "state_dict": OrderedDict((k, v.detach().cpu()) for k, v in net.state_dict().items()),
    }


def save_net(net: DrivingNet, path: str | Path) -> Path:
    """Write ``net`` as a self-describing file (name, config, state dict); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(net_file_payload(net), path)
    return path


def load_net(path: str | Path, map_location: str | torch.device = "cpu") -> DrivingNet:
    """Rebuild the net a ``save_net`` file describes and load its weights strictly (``weights_only``)."""
    path = Path(path)
    payload = load_checkpoint(  # a missing, cut-short or foreign file: a ValueError naming it
        path,
        what=f"a {NET_FILE_FORMAT} file (save_net, python -m seqdeepipc.nets.convert)",
        remedy="re-copy it, or write it again",
        map_location=map_location,
    )
    if payload.get("format") != NET_FILE_FORMAT:
        raise ValueError(f"{path}: field 'format' must be {NET_FILE_FORMAT!r} (is this an authors' .pth? "
                         f"convert it with python -m seqdeepipc.nets.convert)")  # fmt: skip
    if payload.get("version") != NET_FILE_VERSION:
        raise ValueError(
            f"{path}: field 'version' is {payload.get('version')!r}, this code reads {NET_FILE_VERSION}"
        )
    name = payload.get("name")
    if name not in list_models():
        raise ValueError(f"{path}: field 'name' is {name!r}, expected one of {list_models()}")
    config = payload.get("config")
    if not isinstance(config, dict):
        raise ValueError(f"{path}: field 'config' must be a dict of builder options")
    # the file's weights replace any pretrained init: never fetch weights to overwrite them
    net = build_net(name, **{**config, "pretrained": False})
    net.config = dict(config)
    state_dict = _check_state_dict(payload.get("state_dict"), f"{path}: field 'state_dict'")
    load_state_dict_strictly(net, state_dict, str(path))
    return net

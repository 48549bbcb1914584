"""The authors' state-dict layouts load strictly; errors name the keys; net files and the CLI round-trip.

The layouts are the reference JSONs (``tests/data/authors_state_dicts``, described in
docs/authors_code.md#state-dict-layouts): ordered ``[key, shape, dtype]`` lists of the authors' models as
their code builds them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from seqdeepipc import cli
from seqdeepipc.nets import (
    LAYOUTS,
    build_net,
    count_parameters,
    encoders,
    load_authors_state_dict,
    load_net,
    save_net,
)
from seqdeepipc.nets.checkpoints import authors_key_to_ours, our_key_to_authors, to_authors_state_dict
from test_nets import SMALL, make_batch

LAYOUT_DIR = Path(__file__).parent / "data" / "authors_state_dicts"
LAYOUT_NAMES = sorted(p.stem for p in LAYOUT_DIR.glob("*.json"))


def read_layout(name: str) -> dict:
    return json.loads((LAYOUT_DIR / f"{name}.json").read_text())


def synthetic_state_dict(name: str, seed: int = 0) -> dict:
    """Random tensors with exactly the layout's keys, shapes and dtypes, in its order."""
    entries = read_layout(name)["state_dict"]
    sizes = [int(torch.Size(shape).numel()) for _, shape, _ in entries]
    pool = torch.rand(sum(sizes), generator=torch.Generator().manual_seed(seed))  # one draw, sliced per key
    out, start = {}, 0
    for (key, shape, dtype), size in zip(entries, sizes):
        values = pool[start : start + size].view(shape)
        dt = getattr(torch, dtype)
        out[key] = values.to(dt) * 0.1 if dt.is_floating_point else (values * 1000).to(dt)
        start += size
    return out


def test_every_reference_layout_is_known():
    assert LAYOUT_NAMES == sorted(LAYOUTS)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_synthetic_authors_state_dict_loads_strictly_and_exports_back(name):
    layout = read_layout(name)
    state = synthetic_state_dict(name)
    net = load_authors_state_dict(name, state)
    assert count_parameters(net) == layout["trainable_params"] == LAYOUTS[name].trainable_params
    ours = net.state_dict()
    for key, value in state.items():
        assert torch.equal(ours[authors_key_to_ours(name, key)], value), key
    # per top-level module of the authors = our prefix
    for module, count in layout["params_by_top_level_module"].items():
        prefix = authors_key_to_ours(name, module + ".")
        assert sum(p.numel() for n, p in net.named_parameters() if n.startswith(prefix)) == count, module
    back = to_authors_state_dict(net, name)
    assert list(back) == [entry[0] for entry in layout["state_dict"]]  # the authors' order, too
    assert all(torch.equal(back[k], state[k]) for k in state)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_layouts_are_configured_as_the_authors_code(name):
    with torch.device("meta"):  # names and shapes only
        net = build_net(LAYOUTS[name].net, **LAYOUTS[name].options)
    config = net.config
    assert config["rgb_order"] == "bgr"
    assert config["rgb_scale"] == ("unit" if name.startswith("huang") else "imagenet_255")
    if name.startswith(("seq_deepipc", "deepipc")):
        assert config["temporal_fusion"] == "sum"
        assert config["bev_grid"] == ("xr14" if name == "deepipc_xr14" else "authors")
    resolved = read_layout(name).get("mgn_bottleneck_config", {}).get("resolved", [])
    for _, authors_name, shape in resolved:  # the authors' MGN parameters are ours under our names
        ours = authors_key_to_ours(name, authors_name)
        assert ours in net.mgn_params.values() and list(net.get_parameter(ours).shape) == shape


def test_key_maps_are_inverse():
    for name in ("seq_deepipc_rb15", "deepipc_xr14", "aim_mt", "huang"):
        for key, _, _ in read_layout(name)["state_dict"]:
            assert our_key_to_authors(name, authors_key_to_ours(name, key)) == key
    assert authors_key_to_ours("seq_deepipc_rb15", "conv3_de_f.conv_block0.conv.weight") == (
        "depth_decoder.block3.conv_block0.conv.weight"
    )
    assert authors_key_to_ours("deepipc_xr14", "controller.1.weight") == "control_heads.branches.0.1.weight"
    assert authors_key_to_ours("huang", "RGBD_encoder.conv1.weight") == "rgbd_encoder.conv1.weight"


# ------------------------------------------------------------------------------------- refusals
@pytest.fixture(scope="module")
def rb15_state():
    return synthetic_state_dict("seq_deepipc_rb15")


def test_missing_key_is_named(rb15_state):
    state = dict(rb15_state)
    del state["gru.weight_ih"]
    with pytest.raises(ValueError) as err:
        load_authors_state_dict("seq_deepipc_rb15", state)
    message = str(err.value)
    assert "1 missing, 0 unexpected, 0 mis-shaped" in message
    assert "'gru.weight_ih' (ours: 'planner.gru.weight_ih') [576, 7]" in message


def test_unexpected_key_is_named(rb15_state):
    state = dict(
        rb15_state, **{"mlp_controller.3.0.weight": torch.zeros(3, 192), "extra_head.bias": torch.zeros(2)}
    )
    with pytest.raises(ValueError) as err:
        load_authors_state_dict("seq_deepipc_rb15", state)
    message = str(err.value)
    assert "0 missing, 2 unexpected, 0 mis-shaped" in message
    assert "'mlp_controller.3.0.weight' (ours: 'control_heads.branches.3.0.weight')" in message
    assert "'extra_head.bias' [2]" in message


def test_misshaped_key_is_named(rb15_state):
    state = dict(rb15_state, **{"mlp_controller.1.0.weight": torch.zeros(4, 192)})
    with pytest.raises(ValueError) as err:
        load_authors_state_dict("seq_deepipc_rb15", state)
    assert (
        "'mlp_controller.1.0.weight' (ours: 'control_heads.branches.1.0.weight'): "
        "got [4, 192], expected [3, 192]" in str(err.value)
    )


def test_wrong_layout_and_bad_input_are_refused(rb15_state):
    with pytest.raises(ValueError, match="authors' layout 'aim_mt': the state dict does not fit aim_mt"):
        load_authors_state_dict("aim_mt", rb15_state)
    with pytest.raises(ValueError, match="unknown authors' layout 'rb16'"):
        load_authors_state_dict("rb16", rb15_state)
    with pytest.raises(ValueError, match="str -> Tensor"):
        load_authors_state_dict("seq_deepipc_rb15", dict(rb15_state, **{"gru.bias_ih": [0.0]}))
    with pytest.raises(ValueError, match="is a huang net"):
        to_authors_state_dict(build_net("aim_mt"), "huang")
    with pytest.raises(ValueError, match="architecture is not layout 'seq_deepipc_rb15'"):
        to_authors_state_dict(build_net("seq_deepipc", control_dim=4), "seq_deepipc_rb15")


def test_long_problem_lists_are_cut(rb15_state):
    with pytest.raises(ValueError, match=r"\.\.\. and \d+ more"):
        load_authors_state_dict("deepipc_xr14", rb15_state)


# ------------------------------------------------------------------------------- files and CLI
def test_converted_net_matches_an_independent_load(tmp_path, rb15_state):
    src = tmp_path / "best_model.pth"
    torch.save(rb15_state, src)
    dst = tmp_path / "rb15.pt"
    assert cli.run("nets.convert", [f"src={src}", f"dst={dst}", "layout=seq_deepipc_rb15"]) == 0
    payload = torch.load(dst, weights_only=True)
    assert {k: payload[k] for k in ("format", "version", "name")} == {
        "format": "seqdeepipc-net", "version": 1, "name": "seq_deepipc",
    }  # fmt: skip
    assert payload["config"] == LAYOUTS["seq_deepipc_rb15"].options | payload["config"]
    loaded = load_net(dst).eval()
    independent = load_authors_state_dict("seq_deepipc_rb15", rb15_state).eval()
    assert loaded.config == independent.config
    # compare on non-zero inputs against an independently loaded net (and a fresh one must differ)
    batch = make_batch(1, 1, 128, 256)
    with torch.no_grad():
        a, b = loaded(batch), independent(batch)
    assert all(torch.equal(a[k], b[k]) for k in a)
    key = "seg_decoder.final.conv_block1.0.weight"  # a freshly built net differs: the load did something
    assert not torch.equal(
        build_net("seq_deepipc", **loaded.config).state_dict()[key], loaded.state_dict()[key]
    )
    back = tmp_path / "back.pth"
    assert (
        cli.run("nets.convert", [f"src={dst}", f"dst={back}", "layout=seq_deepipc_rb15", "to_authors=true"])
        == 0
    )
    exported = torch.load(back, weights_only=True)
    assert list(exported) == list(rb15_state) and all(
        torch.equal(exported[k], rb15_state[k]) for k in rb15_state
    )


def test_cli_reports_errors(tmp_path, capsys):
    out = f"dst={tmp_path / 'out.pt'}"
    assert cli.run("nets.convert", [f"src={tmp_path / 'none.pth'}", out, "layout=aim_mt"]) == 2
    assert "none.pth: no such file" in capsys.readouterr().err
    bad = tmp_path / "list.pth"
    torch.save([1, 2], bad)
    assert cli.run("nets.convert", [f"src={bad}", out, "layout=aim_mt"]) == 2
    assert "list.pth: expected a state dict" in capsys.readouterr().err


@pytest.mark.slow  # a fresh interpreter importing torch: seconds; main() itself is tested above
def test_cli_runs_as_a_module(tmp_path, rb15_state):
    src = tmp_path / "rb15.pth"
    torch.save(rb15_state, src)
    layout = "seq_deepipc_rb15"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "seqdeepipc.nets.convert",
            f"src={src}",
            f"dst={tmp_path / 'rb15.pt'}",
            f"layout={layout}",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "seq_deepipc (12,290,648 parameters) from authors' layout seq_deepipc_rb15" in result.stdout


def test_save_and_load_net_round_trip(tmp_path):
    torch.manual_seed(3)
    options = {"control_dim": 4, "temporal_fusion": "sum", "bev_rows": SMALL[0], "bev_cols": SMALL[1]}
    net = build_net("seq_deepipc", **options).eval()
    path = save_net(net, tmp_path / "sub" / "net.pt")
    again = load_net(path).eval()
    assert again.name == "seq_deepipc" and again.config == net.config
    assert all(again.config[k] == v for k, v in options.items())
    batch = make_batch(1, 2, *SMALL)
    with torch.no_grad():
        a, b = net(batch), again(batch)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_load_net_is_strict_and_checks_fields(tmp_path):
    net = build_net("seq_deepipc")
    payload = {"format": "seqdeepipc-net", "version": 1, "name": "seq_deepipc", "config": net.config}
    state = net.state_dict()
    cut = {k: v for k, v in state.items() if k != "planner.waypoint_head.bias"}
    torch.save(dict(payload, state_dict=cut), tmp_path / "cut.pt")
    with pytest.raises(
        ValueError,
        match=r"(?s)cut.pt: the state dict does not fit seq_deepipc \(1 missing"
        r".*'planner.waypoint_head.bias' \[2\]",
    ):
        load_net(tmp_path / "cut.pt")
    torch.save(dict(payload, version=2, state_dict=state), tmp_path / "v2.pt")
    with pytest.raises(ValueError, match="v2.pt: field 'version' is 2"):
        load_net(tmp_path / "v2.pt")
    torch.save(dict(payload, name="transfuser", state_dict=state), tmp_path / "name.pt")
    with pytest.raises(ValueError, match="name.pt: field 'name' is 'transfuser'"):
        load_net(tmp_path / "name.pt")
    torch.save(state, tmp_path / "raw.pth")
    with pytest.raises(ValueError, match="raw.pth: field 'format' must be 'seqdeepipc-net'"):
        load_net(tmp_path / "raw.pth")
    with pytest.raises(ValueError, match=r"absent.pt: no such file .*; expected a seqdeepipc-net file"):
        load_net(tmp_path / "absent.pt")


def test_load_net_never_fetches_pretrained_weights(tmp_path, monkeypatch):
    net = build_net("aim_mt")
    net.config["pretrained"] = True  # as if it had been built from ImageNet weights
    path = save_net(net, tmp_path / "aim.pt")
    builder, weights = encoders.RESNETS["resnet34"]

    def no_fetch(weights=None):
        assert weights is None, "tried to fetch weights"
        return builder(weights=None)

    monkeypatch.setitem(encoders.RESNETS, "resnet34", (no_fetch, weights))
    again = load_net(path)
    assert again.config["pretrained"] is True

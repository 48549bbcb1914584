"""The same-input baselines aim_mt_si and huang_si: counts derived by hand, the inputs they read (and
the base models do not), shapes, TorchScript, registry facts and config composition."""

from __future__ import annotations

import warnings

import pytest
import torch
from hydra.utils import instantiate
from torchvision import models

from seqdeepipc.config import compose_train
from seqdeepipc.nets import build_net, count_parameters, get_spec, list_models, variant_switches
from test_nets import SMALL, make_batch, meta_net

AIM_MT, HUANG = 27_967_063, 74_953_309
# conv1 gains a depth input channel: 64 kernels of 1 x 7 x 7 (no bias); GRUCell's weight_ih is
# (3 * hidden) x input = 192 x 7 instead of 192 x 6 (gates r, z, n), its other tensors keep their shapes
AIM_MT_SI = AIM_MT + 64 * 1 * 7 * 7 + 3 * 64 * 1
# each of the 3 command heads' first Linear gains 5 input columns (rp1 x, y, rp2 x, y, speed) x 256
HUANG_SI = HUANG + 3 * 5 * 256
BASE = {"aim_mt_si": "aim_mt", "huang_si": "huang"}
# what each model reads: a perturbed input must change exactly these outputs
READS = {
    "aim_mt": {"depth": (), "speed": (), "route_points": ("waypoints",)},
    "aim_mt_si": {"depth": ("seg", "depth", "waypoints"), "speed": ("waypoints",), "route_points": ("waypoints",)},
    "huang": {"depth": ("seg", "control"), "speed": (), "route_points": ()},
    "huang_si": {"depth": ("seg", "control"), "speed": ("control",), "route_points": ("control",)},
}  # fmt: skip


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return {name: build_net(name).eval() for name in READS}


@pytest.fixture(scope="module")
def batch():
    return make_batch(2, 2, *SMALL)


@pytest.fixture(scope="module")
def one():
    """One sample of one frame and each net's outputs on it (the perturbation tests' reference)."""
    return make_batch(1, 1, *SMALL, seed=1), {}


def run(net, batch):
    with torch.no_grad():
        return net(batch)


# ------------------------------------------------------------------------------------- counts
@pytest.mark.parametrize(
    "name, options, expected",
    [
        ("aim_mt", {}, AIM_MT),
        ("aim_mt_si", {}, AIM_MT_SI),
        ("huang", {}, HUANG),
        ("huang_si", {}, HUANG_SI),
        ("huang_si", {"control_dim": 4}, HUANG_SI + 3 * 16 * 1 + 3),  # + a 4th output row of Linear(16, 4)
    ],
)
def test_parameter_counts_by_hand(name, options, expected):
    assert count_parameters(meta_net(name, **options)) == expected
    assert (AIM_MT_SI, HUANG_SI) == (27_970_391, 74_957_149)


@pytest.mark.parametrize("name", list(BASE))
def test_same_state_dict_keys_as_the_base_only_the_input_layers_widen(name):
    """The smallest change: the base's modules in the base's order; only the layers the new inputs
    enter change shape."""
    new = {k: tuple(v.shape) for k, v in meta_net(name).state_dict().items()}
    old = {k: tuple(v.shape) for k, v in meta_net(BASE[name]).state_dict().items()}
    assert list(new) == list(old)
    widened = {k: (old[k], new[k]) for k in new if new[k] != old[k]}
    if name == "aim_mt_si":
        assert widened == {
            "rgb_encoder.conv1.weight": ((64, 3, 7, 7), (64, 4, 7, 7)),
            "planner.gru.weight_ih": ((192, 6), (192, 7)),
        }
    else:
        assert widened == {
            f"control_heads.branches.{i}.0.weight": ((256, 2048), (256, 2053)) for i in range(3)
        }


# ---------------------------------------------------------------------------------- registry
def test_registry_facts():
    aim, huang = get_spec("aim_mt_si"), get_spec("huang_si")
    assert (aim.display, aim.row, aim.study, aim.base) == ("AIM-MT (same inputs)", 21, False, "aim_mt")
    assert (huang.display, huang.row, huang.study, huang.base) == (
        "Huang et al. (same inputs)",
        11,
        False,
        "huang",
    )
    assert aim.inputs_text == huang.inputs_text == "RGB-D, GNSS" == get_spec("seq_deepipc").inputs_text
    assert aim.input_keys == ("rgb", "depth", "route_points", "speed")
    assert huang.input_keys == ("rgb", "depth", "route_points", "speed", "command")
    assert aim.tasks == get_spec("aim_mt").tasks and huang.tasks == get_spec("huang").tasks
    assert (aim.params, huang.params) == (AIM_MT_SI, HUANG_SI)
    # the base's options but the ones the variant fixes
    assert aim.fixed == {"depth_input": True, "speed_input": True} and huang.fixed == {"gnss_input": True}
    assert aim.options == {k: v for k, v in get_spec("aim_mt").options.items() if k not in aim.fixed}
    assert huang.options == {k: v for k, v in get_spec("huang").options.items() if k not in huang.fixed}
    assert variant_switches("aim_mt_si") == variant_switches("aim_mt")
    assert variant_switches("huang_si") == variant_switches("huang") == {"rgb_order": ("rgb", "bgr")}
    order = list_models()
    assert order.index("huang") < order.index("huang_si") < order.index("aim_mt") < order.index("aim_mt_si")
    assert not {"aim_mt_si", "huang_si"} & set(list_models(study_only=True))


@pytest.mark.parametrize("name", list(BASE))
def test_config_composes_and_builds(name):
    cfg = compose_train([f"model={name}", "paths.root_dir=/tmp/seqdeepipc", "variant=authors"])
    assert cfg.model.name == cfg.model.net.name == name
    with torch.device("meta"):
        net = instantiate(cfg.model.net)
    assert net.name == name and count_parameters(net) == get_spec(name).params
    assert net.config["rgb_order"] == "bgr"
    again = meta_net(net.name, **net.config)
    assert again.config == net.config


# ------------------------------------------------------------------------------------ forward
def test_interface_and_mgn_params(nets):
    for name in BASE:
        net = nets[name]
        assert net.name == name and net.speed_dim == 1
        assert net.mgn_params == nets[BASE[name]].mgn_params
        for param in net.mgn_params.values():
            net.get_parameter(param)


def test_output_shapes(nets, batch):
    out = run(nets["aim_mt_si"], batch)
    assert {k: tuple(v.shape) for k, v in out.items()} == {
        "seg": (2, 2, 20, *SMALL), "depth": (2, 2, 1, *SMALL), "waypoints": (2, 5, 2)
    }  # fmt: skip
    out = run(nets["huang_si"], batch)
    assert {k: tuple(v.shape) for k, v in out.items()} == {"seg": (2, 2, 20, *SMALL), "control": (2, 3)}
    assert all(torch.isfinite(v).all() for v in out.values())  # NaN depth holes read as 0


def perturbed(batch, key):
    changed = dict(batch)
    if key == "depth":
        changed["depth"] = torch.rand_like(batch["depth"])
    else:
        changed[key] = batch[key] + 1.5
    return changed


@pytest.mark.parametrize("name", list(READS))
@pytest.mark.parametrize("key", ["depth", "speed", "route_points"])
def test_an_input_changes_exactly_the_outputs_that_read_it(nets, one, name, key):
    batch, reference = one
    if name not in reference:
        reference[name] = run(nets[name], batch)
    before, after = reference[name], run(nets[name], perturbed(batch, key))
    changed = {task for task in before if not torch.equal(before[task], after[task])}
    assert changed == set(READS[name][key])


def test_missing_new_inputs_are_named(nets, one):
    batch = one[0]
    for name, key in [("aim_mt_si", "depth"), ("aim_mt_si", "speed"), ("huang_si", "route_points")]:
        with pytest.raises(ValueError, match=f"batch lacks '{key}'"):
            run(nets[name], {k: v for k, v in batch.items() if k != key})
    frames = [nets["huang_si"].encode_frame(batch["rgb"][:, 0], batch["points"][:, 0], batch["depth"][:, 0])]
    with pytest.raises(ValueError, match="speed must be B x 1"):
        nets["huang_si"].decide(frames, batch["route_points"], torch.zeros(1, 2), batch["command"])


@pytest.mark.parametrize("name", list(BASE))
def test_scripted_equals_eager_and_keeps_the_split(nets, name):
    net, batch = nets[name], make_batch(1, 2, *SMALL, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.script's deprecation notice
        scripted = torch.jit.script(net)
    with torch.no_grad(), torch.jit.optimized_execution(False):
        eager = net(batch)
        frames = [
            scripted.encode_frame(batch["rgb"][:, k], batch["points"][:, k], batch["depth"][:, k])
            for k in range(batch["rgb"].shape[1])
        ]
        for out in (
            scripted(batch),
            scripted.decide(frames, batch["route_points"], batch["speed"], batch["command"]),
        ):
            assert set(out) == set(eager)
            assert max(float((out[k] - eager[k]).abs().max()) for k in eager) <= 1e-5


def test_pretrained_rgb_kernels_go_into_the_first_three_channels(tmp_path):
    torch.manual_seed(1)
    weights = models.resnet34(weights=None).state_dict()
    path = tmp_path / "resnet34.pt"
    torch.save(weights, path)
    encoder = build_net("aim_mt_si", pretrained=str(path)).rgb_encoder
    assert torch.equal(encoder.conv1.weight[:, :3], weights["conv1.weight"])
    assert torch.equal(encoder.layer4[2].conv2.weight, weights["layer4.2.conv2.weight"])


def test_they_join_tables_2_and_3_after_their_base():
    from seqdeepipc import compare

    results = []
    for i, model in enumerate(["seq_deepipc", "huang_si", "aim_mt", "huang", "aim_mt_si", "deepipc"]):
        spec = get_spec(model)
        metrics = {"test/seg_iou": 0.5 + i / 100, "test/wp_mae": 1.0 - i / 100}
        results.append({"model": model, "seq": 3, "seed": 0, "metrics": metrics, "n_params": spec.params,
                        "state_dict_bytes": 4 * spec.params, "tasks": list(spec.tasks)})  # fmt: skip
    table3 = compare.markdown_table3(compare.summarize(results))
    order = [
        "Huang et al.",
        "Huang et al. (same inputs)",
        "AIM-MT",
        "AIM-MT (same inputs)",
        "DeepIPC",
        "Seq-DeepIPC",
    ]
    assert [line.split("|")[1].strip() for line in table3.splitlines()[2:]] == order
    table2 = compare.markdown_table2(compare.table2(results))
    assert f"| AIM-MT (same inputs) | {AIM_MT_SI:,} |" in table2 and "| RGB-D, GNSS |" in table2
    assert f"| Huang et al. (same inputs) | {HUANG_SI:,} |" in table2

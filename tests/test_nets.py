"""The networks: exact parameter counts, declared interface, output shapes, switches, errors."""

from __future__ import annotations

import json

import pytest
import torch

from seqdeepipc.nets import (
    build_net,
    count_parameters,
    list_models,
    variant_options,
    variant_switches,
)

SMALL = (64, 128)
SMALL_BEV = {"bev_rows": SMALL[0], "bev_cols": SMALL[1]}

# (name, options, trainable parameters): the authors' code (3-output heads), Table 2 (4 outputs),
# and DeepIPC's wheelchair configuration xr14
COUNTS = [
    ("seq_deepipc", {"control_dim": 3}, 12_290_648),
    ("seq_deepipc", {"control_dim": 4}, 12_291_227),
    ("deepipc", {"control_dim": 3}, 20_952_567),
    ("deepipc", {"control_dim": 4}, 20_953_266),
    ("deepipc", {"preset": "xr14"}, 20_983_128),
    ("aim_mt", {}, 27_967_063),
    ("huang", {"control_dim": 3}, 74_953_309),
    ("huang", {"control_dim": 4}, 74_953_360),
    # the same-input baselines (derived term by term in tests/test_same_input.py)
    ("aim_mt_si", {}, 27_970_391),
    ("huang_si", {"control_dim": 3}, 74_957_149),
    ("huang_si", {"control_dim": 4}, 74_957_200),
    # the blind policy, from the layer sizes: initial state Linear(4 + 1 + 3 -> 192) 8 * 192 + 192 = 1,728
    # and Linear(192 -> 192) 192 * 192 + 192 = 37,056; GRUCell(7, 192) 3 * 192 * (7 + 192) + 2 * 3 * 192
    # = 115,776; waypoint head Linear(192 -> 2) 386; 3 heads Linear(192 -> C) 3 * (192 C + C) = 1,737 (C=3)
    # or 2,316 (C=4): 1,728 + 37,056 + 115,776 + 386 + 1,737 = 156,683
    ("blind", {"control_dim": 3}, 156_683),
    ("blind", {"control_dim": 4}, 157_262),
]


def make_batch(b: int, k: int, h: int, w: int, speed_dim: int = 1, seed: int = 0) -> dict[str, torch.Tensor]:
    """A batch in the schema of docs/batch.md; points inside the authors' and the paper's BEV grids."""
    g = torch.Generator().manual_seed(seed)
    lateral = torch.rand(b, k, h, w, generator=g) * 14 - 7
    forward = torch.rand(b, k, h, w, generator=g) * 14 + 0.5
    depth = torch.rand(b, k, 1, h, w, generator=g)
    depth[..., :2, :] = float("nan")  # invalid depth exists in real data
    return {
        "rgb": torch.randint(0, 256, (b, k, 3, h, w), dtype=torch.uint8, generator=g),
        "points": torch.stack([lateral, forward], dim=2),
        "depth": depth,
        "route_points": torch.randn(b, 2, 2, generator=g) * 5,
        "speed": torch.rand(b, speed_dim, generator=g),
        "command": torch.arange(b) % 3,
    }


@pytest.fixture(scope="module")
def nets():
    """One full-size net per name (eval mode), the DeepIPC family with a 64 x 128 BEV for small inputs."""
    torch.manual_seed(0)
    built = {
        "seq_deepipc": build_net("seq_deepipc", **SMALL_BEV),
        "deepipc": build_net("deepipc", **SMALL_BEV),
        "xr14": build_net("deepipc", preset="xr14", **SMALL_BEV),
        "aim_mt": build_net("aim_mt"),
        "huang": build_net("huang"),
        "blind": build_net("blind"),
    }
    return {k: v.eval() for k, v in built.items()}


def meta_net(name: str, **options):
    """A net built on the meta device: structure, names, shapes and config, without memory or init."""
    with torch.device("meta"):
        return build_net(name, **options)


def run(net, batch):
    with torch.no_grad():
        return net(batch)


# ------------------------------------------------------------------------------------- counts
@pytest.mark.parametrize("name, options, expected", COUNTS)
def test_exact_parameter_counts(name, options, expected):
    net = meta_net(name, **options)
    assert count_parameters(net) == expected
    assert count_parameters(net, trainable_only=False) == expected


# ---------------------------------------------------------------------------------- interface
EXPECTED_INTERFACE = {
    "seq_deepipc": (
        ("seg", "depth", "bev", "waypoints", "control"),
        ("rgb", "points", "route_points", "speed", "command"),
    ),
    "deepipc": (
        ("seg", "bev", "waypoints", "control"),
        ("rgb", "points", "route_points", "speed", "command"),
    ),
    "xr14": (("seg", "bev", "waypoints", "control"), ("rgb", "points", "route_points", "speed")),
    "aim_mt": (("seg", "depth", "waypoints"), ("rgb", "route_points")),
    "huang": (("seg", "control"), ("rgb", "depth", "command")),
    "blind": (("waypoints", "control"), ("route_points", "speed", "command")),
}


@pytest.mark.parametrize("key", list(EXPECTED_INTERFACE))
def test_declared_tasks_inputs_and_mgn_params(nets, key):
    net = nets[key]
    tasks, inputs = EXPECTED_INTERFACE[key]
    assert net.tasks == tasks and net.input_keys == inputs
    assert set(net.mgn_params) == set(tasks) - {"bev"}
    for name in net.mgn_params.values():
        net.get_parameter(name)  # raises if the name does not exist


def test_mgn_params_resolve_the_authors_indices():
    """The authors' indices (over trainable parameters) land on the names we declare, as_coded."""
    cases = [
        ("seq_deepipc", {"mgn_bottleneck": "as_coded"}, {"seg": 209, "waypoints": 500}),
        ("deepipc", {"preset": "xr14"}, {"seg": 335, "waypoints": 675}),
        ("aim_mt", {}, {"seg": 105, "waypoints": 188}),
        ("huang", {}, {"seg": 156, "control": 156}),
    ]
    for name, options, indices in cases:
        net = meta_net(name, **options)
        names = [n for n, p in net.named_parameters() if p.requires_grad]
        for task, index in indices.items():
            assert net.mgn_params[task] == names[index], (name, task)
    conv = meta_net("seq_deepipc", mgn_bottleneck="conv").mgn_params
    assert conv["seg"] == conv["depth"] == "rgb_encoder.features.8.0.weight"
    assert conv["waypoints"] == conv["control"] == "fusion.0.weight"


@pytest.mark.parametrize("key", ["seq_deepipc", "xr14", "aim_mt", "huang", "blind"])
def test_config_is_json_and_rebuilds_the_net(nets, key):
    net = nets[key]
    config = json.loads(json.dumps(net.config))
    again = meta_net(net.name, **config)
    assert again.config == net.config
    assert {k: v.shape for k, v in again.state_dict().items()} == {
        k: v.shape for k, v in net.state_dict().items()
    }


def test_registry_and_variants():
    assert {"seq_deepipc", "deepipc", "aim_mt", "huang"} <= set(list_models(study_only=True))
    for name in list_models():
        defaults = meta_net(name).config
        assert all(defaults[k] == v for k, v in variant_options(name, "paper").items()), "defaults = paper"
        authors = variant_options(name, "authors")
        assert all(meta_net(name, **authors).config[k] == v for k, v in authors.items())
    assert variant_options("seq_deepipc", "authors") == {
        "rgb_order": "bgr", "rgb_scale": "imagenet_255", "bev_grid": "authors", "temporal_fusion": "sum",
        "ema_alpha": 0.5, "mgn_bottleneck": "as_coded",
    }  # fmt: skip
    # Huang et al. feed /255 RGB-D in both variants: the spec takes only the colour order from a variant
    assert variant_switches("huang") == {"rgb_order": ("rgb", "bgr")}
    assert meta_net("huang", variant="authors").config["rgb_scale"] == "unit"


def test_builder_errors_name_the_option():
    with pytest.raises(ValueError, match=r"unknown options \['colour'\]"):
        build_net("aim_mt", colour="rgb")
    with pytest.raises(ValueError, match="unknown model 'resnet'; expected one of \\["):
        build_net("resnet")
    with pytest.raises(ValueError, match="bev_grid must be one of"):
        build_net("seq_deepipc", bev_grid="polar")
    with pytest.raises(ValueError, match="temporal_fusion must be one of"):
        build_net("deepipc", temporal_fusion="mean")
    with pytest.raises(ValueError, match="ema_alpha must be in"):
        build_net("seq_deepipc", ema_alpha=0.0)
    with pytest.raises(ValueError, match="preset 'xr14' has one controller"):
        build_net("deepipc", preset="xr14", control_dim=3)
    with pytest.raises(ValueError, match="control_dim must be 3"):
        build_net("huang", control_dim=2)


# --------------------------------------------------------------------------------------- shapes
def expected_shapes(key: str, b: int, k: int, h: int, w: int, bev=(128, 256), n_wp=5, c=3):
    shapes = {
        "seg": (b, k, 20, h, w),
        "depth": (b, k, 1, h, w),
        "bev": (b, k, 20) + tuple(bev),
        "waypoints": (b, n_wp, 2),
        "control": (b, c),
    }
    tasks, _ = EXPECTED_INTERFACE[key]
    return {t: shapes[t] for t in tasks}


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("key", list(EXPECTED_INTERFACE))
def test_output_shapes_small(nets, key, k):
    xr14 = key == "xr14"
    out = run(nets[key], make_batch(1, k, *SMALL, speed_dim=2 if xr14 else 1))
    expected = expected_shapes(key, 1, k, *SMALL, bev=SMALL, n_wp=3 if xr14 else 5, c=2 if xr14 else 3)
    assert {n: tuple(v.shape) for n, v in out.items()} == expected
    assert all(bool(torch.isfinite(v).all()) for v in out.values())


@pytest.fixture(scope="module")
def seq_deepipc_full():
    return build_net("seq_deepipc").eval()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_seq_deepipc_shapes_at_128x256(seq_deepipc_full, k):
    out = run(seq_deepipc_full, make_batch(1, k, 128, 256))
    assert {n: tuple(v.shape) for n, v in out.items()} == expected_shapes("seq_deepipc", 1, k, 128, 256)


@pytest.mark.parametrize("name", ["deepipc", "aim_mt", "huang"])
def test_output_shapes_at_128x256_c4(name):
    net = build_net(name, control_dim=4).eval()
    out = run(net, make_batch(1, 1, 128, 256))
    assert {n: tuple(v.shape) for n, v in out.items()} == expected_shapes(name, 1, 1, 128, 256, c=4)


def test_outputs_ranges_and_bev_occupancy(nets):
    out = run(nets["seq_deepipc"], make_batch(1, 2, *SMALL))
    assert float(out["seg"].min()) >= 0.0 and float(out["seg"].max()) <= 1.0  # sigmoid
    assert float(out["depth"].min()) >= 0.0  # ReLU
    bev = out["bev"]
    assert set(bev.unique().tolist()) <= {0.0, 1.0} and float(bev.sum()) > 0
    # a pixel's class is the argmax of its seg scores: every occupied channel is some pixel's argmax
    occupied = bev[0, 1].flatten(1).amax(1) > 0
    argmaxes = torch.zeros(20, dtype=torch.bool)
    argmaxes[out["seg"][0, 1].argmax(0).unique()] = True
    assert bool((occupied <= argmaxes).all())


def test_control_is_the_denormalised_head_output(nets):
    for key, scale, offset in [
        ("seq_deepipc", [2.0, 1.0, 2.0], [-1.0, 0.0, -1.0]),
        ("huang", [2.0, 1.0, 2.0], [-1.0, 0.0, -1.0]),
        ("xr14", [2.0, 0.7], [-1.0, 0.0]),
    ]:
        net = (
            nets[key]
            if key != "xr14"
            else build_net("deepipc", preset="xr14", max_throttle=0.7, **SMALL_BEV).eval()
        )
        captured: dict = {}
        hook = net.control_heads.register_forward_hook(lambda m, i, o, seen=captured: seen.update(raw=o))
        out = run(net, make_batch(2, 1, *SMALL, speed_dim=2 if key == "xr14" else 1))
        hook.remove()
        raw = captured["raw"]
        torch.testing.assert_close(out["control"], raw * torch.tensor(scale) + torch.tensor(offset))
        if key != "huang":  # rb15 / xr14 heads end in ReLU
            assert float(raw.min()) >= 0.0


def test_four_output_heads_denormalise_the_fourth_too():
    net = build_net("seq_deepipc", control_dim=4, **SMALL_BEV).eval()
    captured = {}
    net.control_heads.register_forward_hook(lambda m, i, o: captured.update(raw=o))
    out = run(net, make_batch(1, 1, *SMALL))
    raw = captured["raw"]
    torch.testing.assert_close(
        out["control"], raw * torch.tensor([2.0, 1, 2, 2]) + torch.tensor([-1.0, 0, -1, -1])
    )


def test_batched_commands_equal_per_sample_runs(nets):
    net = nets["seq_deepipc"]
    batch = make_batch(3, 2, *SMALL)
    batch["command"] = torch.tensor([2, 0, 1])
    together = run(net, batch)["control"]
    for i in range(3):
        alone = run(net, {k: v[i : i + 1] for k, v in batch.items()})["control"]
        torch.testing.assert_close(together[i : i + 1], alone, atol=1e-5, rtol=1e-5)
    heads = [net.control_heads.branches[c] for c in range(3)]
    assert not torch.equal(heads[0][0].weight, heads[1][0].weight)


def test_gru_context_is_route_points_then_speed(nets):
    net = nets["seq_deepipc"]
    batch = make_batch(2, 1, *SMALL)
    seen = {}

    def grab(module, args):
        seen["context"] = args[1]

    hook = net.planner.register_forward_pre_hook(grab)
    run(net, batch)
    hook.remove()
    rp = batch["route_points"]
    torch.testing.assert_close(seen["context"], torch.cat([rp[:, 0], rp[:, 1], batch["speed"]], 1))


def test_rgb_order_switch_sees_the_flipped_image():
    torch.manual_seed(0)
    rgb_net = build_net("seq_deepipc", rgb_order="rgb", **SMALL_BEV).eval()
    bgr_net = build_net("seq_deepipc", rgb_order="bgr", **SMALL_BEV).eval()
    bgr_net.load_state_dict(rgb_net.state_dict())
    batch = make_batch(1, 2, *SMALL)
    flipped = dict(batch, rgb=batch["rgb"].flip(2))
    a, b = run(rgb_net, batch), run(bgr_net, flipped)
    for key in a:
        torch.testing.assert_close(a[key], b[key], atol=1e-5, rtol=1e-5)
    assert not torch.allclose(run(bgr_net, batch)["seg"], a["seg"])


def test_rgb_scale_switch_matches_rescaled_input():
    """'imagenet' on x equals 'imagenet_255' on x / 255 (the /255 is the whole difference)."""
    torch.manual_seed(0)
    paper = build_net("aim_mt", rgb_scale="imagenet").eval()
    authors = build_net("aim_mt", rgb_scale="imagenet_255").eval()
    authors.load_state_dict(paper.state_dict())
    batch = make_batch(1, 1, *SMALL)
    scaled = dict(batch, rgb=batch["rgb"].float() / 255.0)
    a, b = run(paper, batch), run(authors, scaled)
    for key in a:
        torch.testing.assert_close(a[key], b[key], atol=1e-4, rtol=1e-4)


def test_uint8_and_float_rgb_agree(nets):
    batch = make_batch(1, 1, *SMALL)
    a = run(nets["aim_mt"], batch)
    b = run(nets["aim_mt"], dict(batch, rgb=batch["rgb"].float()))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_huang_reads_depth_with_nan_as_zero(nets):
    batch = make_batch(1, 1, *SMALL)
    zeroed = dict(batch, depth=torch.nan_to_num(batch["depth"], nan=0.0))
    a, b = run(nets["huang"], batch), run(nets["huang"], zeroed)
    assert bool(torch.isnan(batch["depth"]).any())
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_bev_grid_switch_changes_the_bev():
    paper = meta_net("seq_deepipc", bev_grid="paper")
    authors = meta_net("seq_deepipc", bev_grid="authors")
    assert paper.bev_projector.lateral_m == 16.0 and authors.bev_projector.lateral_m == 8.0
    xr14 = meta_net("deepipc", preset="xr14")
    assert (xr14.bev_projector.rows, xr14.bev_projector.cols, xr14.bev_projector.lateral_m) == (
        256,
        512,
        24.0,
    )


# --------------------------------------------------------------------------------------- errors
def _without(key):
    return lambda b: {k: v for k, v in b.items() if k != key}


def _with(**changes):
    return lambda b: dict(b, **{k: v(b) if callable(v) else v for k, v in changes.items()})


# net -> (the batch's B, K), then (what is wrong with it, the message that names it)
BATCH_ERRORS = {
    "seq_deepipc": (
        (1, 2),
        [
            (_without("points"), "batch lacks 'points'"),
            (_with(speed=torch.zeros(1, 2)), r"batch 'speed' must be B x S \[1, 1\], got \[1, 2\]"),
            (_with(route_points=torch.zeros(1, 4)), "batch 'route_points' must be B x 2 x 2"),
            (lambda b: make_batch(1, 1, 60, 128), "multiples of 32"),
            (_with(rgb=lambda b: b["rgb"][:, 0]), "B x K x 3 x H x W"),
            (_with(command=torch.tensor([5])), "command values must be in 0..2"),
            (
                lambda b: make_batch(1, 1, 128, 256),
                r"BEV grid \(bev_rows x bev_cols = \[64, 128\]\) must equal",
            ),
        ],
    ),
    "blind": (
        (2, 1),
        [
            (_without("speed"), "blind: batch lacks 'speed'"),
            (
                _with(command=torch.tensor([0, 1, 2])),
                r"blind: batch 'command' must be B int64 \[2\], got \[3\]",
            ),
            (_with(command=torch.tensor([0, 3])), "command values must be in 0..2"),
        ],
    ),
}


@pytest.mark.parametrize("name", sorted(BATCH_ERRORS))
def test_batch_errors_name_the_key(nets, name):
    (b, k), cases = BATCH_ERRORS[name]
    batch = make_batch(b, k, *SMALL)
    for broken, message in cases:
        with pytest.raises(ValueError, match=message):
            run(nets[name], broken(batch))


def test_blind_refuses_a_control_size_by_name():
    with pytest.raises(ValueError, match=r"blind: control_dim must be 3 \(x, y, theta\) or 4"):
        build_net("blind", control_dim=2)


def test_aim_mt_needs_only_rgb_and_route_points(nets):
    batch = make_batch(1, 2, *SMALL)
    out = run(nets["aim_mt"], {"rgb": batch["rgb"], "route_points": batch["route_points"]})
    assert out["waypoints"].shape == (1, 5, 2)


@pytest.mark.parametrize("name", ["seq_deepipc", "deepipc", "blind"])
def test_sigmoid_control_head_keeps_the_state_dict_and_bounds_the_output(name):
    relu = build_net(name, control_activation="relu")
    sig = build_net(name, control_activation="sigmoid")
    assert sig.config["control_activation"] == "sigmoid"
    assert list(relu.state_dict()) == list(sig.state_dict())
    assert count_parameters(relu) == count_parameters(sig)
    # a pre-activation of 0: the sigmoid head says "centre" (no strafe, half forward, no yaw), the
    # authors' ReLU head says full left strafe and full left yaw
    zero = torch.zeros(1, 3)
    centre = sig.control_denorm(sig.control_heads.branches[0][1](zero))
    assert centre.tolist() == [[0.0, 0.5, 0.0]]
    assert relu.control_denorm(relu.control_heads.branches[0][1](zero)).tolist() == [[-1.0, 0.0, -1.0]]


@pytest.mark.parametrize(
    ("name", "kw"), [("deepipc", {"preset": "xr14"}), ("deepipc", {}), ("seq_deepipc", {}), ("blind", {})]
)
def test_unknown_control_activation_is_refused_by_the_builder(name, kw):
    with pytest.raises(
        ValueError, match=rf"^{name}: control_activation must be one of \['relu', 'sigmoid'\], got 'tanh'"
    ):
        build_net(name, control_activation="tanh", **kw)


# ------------------------------------------------------------------------------------- the blind policy
def test_blind_has_seq_deepipcs_planner_and_heads():
    blind, seq = meta_net("blind"), meta_net("seq_deepipc")

    def part(net):
        keys = ("planner.", "control_heads.")
        return {k: v.shape for k, v in net.state_dict().items() if k.startswith(keys)}

    assert part(blind) == part(seq) and len(part(blind)) == 12
    assert type(blind.planner) is type(seq.planner) and type(blind.control_heads) is type(seq.control_heads)


def test_blind_reads_no_frame_whatever_k(nets):
    net = nets["blind"]
    batch = make_batch(3, 3, *SMALL)
    route = {k: batch[k] for k in ("route_points", "speed", "command")}
    alone = run(net, route)  # no rgb at all
    for k in (1, 2, 3):
        frames = {key: batch[key][:, :k] for key in ("rgb", "points", "depth")}
        out = run(net, {**route, **frames})
        assert set(out) == {"waypoints", "control"} and all(torch.equal(out[t], alone[t]) for t in out)
    assert net.encode_frame(batch["rgb"][:, 0], batch["points"][:, 0], batch["depth"][:, 0]) == {}
    with torch.no_grad():
        decided = net.decide([{}, {}], route["route_points"], route["speed"], route["command"])
    assert all(torch.equal(decided[t], alone[t]) for t in alone)


def test_blind_initial_state_is_an_mlp_of_route_points_speed_and_command(nets):
    net = nets["blind"]
    batch = make_batch(3, 1, *SMALL)
    seen = {}
    hooks = [
        net.initial_state.register_forward_pre_hook(lambda m, a: seen.update(mlp_in=a[0])),
        net.planner.register_forward_pre_hook(lambda m, a: seen.update(h0=a[0], context=a[1])),
    ]
    out = run(net, batch)
    for h in hooks:
        h.remove()
    rp = batch["route_points"]
    context = torch.cat([rp[:, 0], rp[:, 1], batch["speed"]], 1)
    one_hot = torch.nn.functional.one_hot(batch["command"], 3).float()
    torch.testing.assert_close(seen["context"], context)  # the GRU's context, as Seq-DeepIPC's
    torch.testing.assert_close(seen["mlp_in"], torch.cat([context, one_hot], 1))
    with torch.no_grad():
        torch.testing.assert_close(seen["h0"], net.initial_state(seen["mlp_in"]))
    turned = run(net, dict(batch, command=(batch["command"] + 1) % 3))  # the command moves h0 too
    assert not torch.allclose(turned["waypoints"], out["waypoints"])

"""Per-frame split (encode_frame + decide) == forward, TorchScript == eager, temporal-fusion wiring."""

from __future__ import annotations

import warnings

import pytest
import torch

from seqdeepipc.nets import build_net
from seqdeepipc.nets.bev import ema_fuse
from test_nets import SMALL, SMALL_BEV, make_batch

NETS = {
    "seq_deepipc_ema": ("seq_deepipc", {"temporal_fusion": "ema", **SMALL_BEV}),
    "seq_deepipc_sum": ("seq_deepipc", {"temporal_fusion": "sum", **SMALL_BEV}),
    "deepipc": ("deepipc", SMALL_BEV),
    "xr14": ("deepipc", {"preset": "xr14", **SMALL_BEV}),
    "aim_mt": ("aim_mt", {}),
    "huang": ("huang", {}),
    "blind": ("blind", {}),
}


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return {key: build_net(name, **options).eval() for key, (name, options) in NETS.items()}


class Scripted(dict):
    """``torch.jit.script`` of a net of ``nets``, made when first asked for (once per module)."""

    def __init__(self, nets) -> None:
        super().__init__()
        self.nets = nets

    def __missing__(self, key: str):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch.jit.script's deprecation notice
            self[key] = torch.jit.script(self.nets[key])
        return self[key]


@pytest.fixture(scope="module")
def scripted(nets):
    return Scripted(nets)


def batch_for(key: str, k: int, b: int = 1):
    return make_batch(b, k, *SMALL, speed_dim=2 if key == "xr14" else 1, seed=k)


def split_run(net, batch):
    """What an onboard runtime does: encode each frame once, then decide on the cached frames."""
    k_frames = batch["rgb"].shape[1]
    frames = [
        net.encode_frame(batch["rgb"][:, k], batch["points"][:, k], batch["depth"][:, k])
        for k in range(k_frames)
    ]
    return net.decide(frames, batch["route_points"], batch["speed"], batch["command"])


def max_diff(a, b) -> float:
    assert set(a) == set(b)
    return max(float((a[key] - b[key]).abs().max()) for key in a)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("key", list(NETS))
def test_split_equals_forward(nets, key, k):
    net, batch = nets[key], batch_for(key, k)
    with torch.no_grad():
        assert max_diff(net(batch), split_run(net, batch)) <= 1e-5


# The registry's study nets at their defaults are scripted by the export tests, whose artifacts equal the
# eager net for K = 1, 2, 3 (test_export::test_fresh_process_matches_eager_for_every_model_and_k) and stream
# through encode_frame + decide exactly as their forward (test_runtime::test_streaming_with_the_feature_cache_
# equals_full_reencoding). Here in make test: the variant no export makes (xr14), Seq-DeepIPC (the error
# message test below scripts it anyway) and the blind net (a fraction of a second); the rest in make test-full.
EXPORTED_DEFAULTS = ("deepipc", "aim_mt", "huang")


@pytest.mark.parametrize(
    "key",
    [
        pytest.param(k, marks=pytest.mark.slow) if k in EXPORTED_DEFAULTS else k
        for k in NETS
        if k != "seq_deepipc_sum"
    ],
)
def test_scripted_equals_eager(nets, scripted, key):
    batch = batch_for(key, 2)
    # no graph optimisation passes: the same ops, without the profiling runs' cost
    with torch.no_grad(), torch.jit.optimized_execution(False):
        eager = nets[key](batch)
        assert max_diff(eager, scripted[key](batch)) <= 1e-5
        # the split survives scripting (the onboard runtime calls these two)
        assert max_diff(eager, split_run(scripted[key], batch)) <= 1e-5


def test_scripted_net_keeps_the_error_messages(scripted):
    batch = batch_for("seq_deepipc_ema", 1)
    with pytest.raises(Exception, match="batch lacks 'speed'"):
        scripted["seq_deepipc_ema"]({k: v for k, v in batch.items() if k != "speed"})


def test_frames_are_fused_in_order_ema_and_summed_rgb(nets):
    """EMA: the BEV encoder sees alpha * M_2 + (1 - alpha) * M_1 once; RGB f8 are summed over K."""
    net = nets["seq_deepipc_ema"]
    batch = batch_for("seq_deepipc_ema", 2)
    seen = {"bev_in": [], "fusion_in": []}
    hooks = [
        net.bev_encoder.register_forward_pre_hook(lambda m, a: seen["bev_in"].append(a[0])),
        net.fusion.register_forward_pre_hook(lambda m, a: seen["fusion_in"].append(a[0])),
    ]
    with torch.no_grad():
        frames = [
            net.encode_frame(batch["rgb"][:, k], batch["points"][:, k], batch["depth"][:, k])
            for k in range(2)
        ]
        assert seen["bev_in"] == []  # nothing per frame: the EMA map is encoded once in decide
        out = net.decide(frames, batch["route_points"], batch["speed"], batch["command"])
    for h in hooks:
        h.remove()
    bev = out["bev"]
    assert len(seen["bev_in"]) == 1
    torch.testing.assert_close(seen["bev_in"][0], 0.5 * bev[:, 1] + 0.5 * bev[:, 0])
    torch.testing.assert_close(seen["bev_in"][0], ema_fuse(bev, 0.5))
    rgb_sum = frames[0]["rgb_features"] + frames[1]["rgb_features"]
    torch.testing.assert_close(seen["fusion_in"][0][:, :1280], rgb_sum)


def test_sum_fusion_adds_per_frame_bev_features(nets):
    net = nets["seq_deepipc_sum"]
    batch = batch_for("seq_deepipc_sum", 3)
    seen = []
    hook = net.fusion.register_forward_pre_hook(lambda m, a: seen.append(a[0]))
    with torch.no_grad():
        frames = [
            net.encode_frame(batch["rgb"][:, k], batch["points"][:, k], batch["depth"][:, k])
            for k in range(3)
        ]
        net.decide(frames, batch["route_points"], batch["speed"], batch["command"])
        one = net.bev_encoder(frames[2]["bev"])[-1]
    hook.remove()
    torch.testing.assert_close(frames[2]["bev_features"], one)
    expected = sum(f["bev_features"] for f in frames)
    torch.testing.assert_close(seen[0][:, 1280:], expected)


def fusion_input(net, batch):
    """The fusion conv's input: RGB features (first 1280 channels) then BEV features."""
    seen = []
    hook = net.fusion.register_forward_pre_hook(lambda m, a: seen.append(a[0]))
    with torch.no_grad():
        out = net(batch)
    hook.remove()
    return seen[0], out


def test_ema_and_sum_agree_for_one_frame_only(nets):
    ema, summed = nets["seq_deepipc_ema"], nets["seq_deepipc_sum"]
    summed.load_state_dict(ema.state_dict())
    batch = batch_for("seq_deepipc_ema", 1)
    with torch.no_grad():
        assert max_diff(ema(batch), summed(batch)) <= 1e-5
    batch3 = batch_for("seq_deepipc_ema", 3)
    a, b = fusion_input(ema, batch3)[0], fusion_input(summed, batch3)[0]
    torch.testing.assert_close(a[:, :1280], b[:, :1280])  # RGB: summed in both
    # an untrained, kaiming-initialised BEV encoder shrinks its input a lot: compare relatively
    assert not torch.allclose(a[:, 1280:], b[:, 1280:], rtol=0.05, atol=0.0)


def test_frame_order_matters_for_ema_only_in_the_bev_branch(nets):
    """Reversing the frames changes the EMA result but not the (permutation-invariant) RGB sum.

    K = 3: with alpha = 0.5 the EMA of two frames is symmetric (0.5 M_1 + 0.5 M_2)."""
    net = nets["seq_deepipc_ema"]
    batch = batch_for("seq_deepipc_ema", 3)
    reverse = {k: (v.flip(1) if k in ("rgb", "points", "depth") else v) for k, v in batch.items()}
    (a, out_a), (b, out_b) = fusion_input(net, batch), fusion_input(net, reverse)
    torch.testing.assert_close(a[:, :1280], b[:, :1280])
    assert not torch.allclose(a[:, 1280:], b[:, 1280:], rtol=0.05, atol=0.0)
    torch.testing.assert_close(out_a["seg"].flip(1), out_b["seg"])

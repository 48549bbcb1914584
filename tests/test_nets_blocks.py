"""Blocks and encoders of seqdeepipc.nets: structure, numerics against independent formulas."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torchvision import models

from seqdeepipc.nets import blocks, encoders
from seqdeepipc.nets.blocks import (
    CommandHeads,
    ControlDenorm,
    ConvBlock,
    RgbPreprocess,
    UNetDecoder,
    WaypointPlanner,
    joystick_denorm,
)
from seqdeepipc.nets.encoders import EfficientNetEncoder, ResNetEncoder

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


@pytest.fixture
def image() -> torch.Tensor:
    return torch.randint(0, 256, (2, 3, 8, 16), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))


# ------------------------------------------------------------------------------- preprocessing
def test_preprocess_scales_match_their_formulas(image):
    x = image.double().float()
    torch.testing.assert_close(RgbPreprocess("rgb", "imagenet")(image), (x / 255.0 - MEAN) / STD)
    torch.testing.assert_close(RgbPreprocess("rgb", "imagenet_255")(image), (x - MEAN) / STD)
    torch.testing.assert_close(RgbPreprocess("rgb", "unit")(image), x / 255.0)


def test_preprocess_bgr_flips_before_normalising(image):
    x = image.float()
    bgr = x[:, [2, 1, 0]]
    # the authors' mean/std (listed R, G, B) land on B, G, R: their cv2 quirk
    torch.testing.assert_close(RgbPreprocess("bgr", "imagenet_255")(image), (bgr - MEAN) / STD)
    flipped = image.flip(1)
    torch.testing.assert_close(
        RgbPreprocess("bgr", "imagenet")(flipped), RgbPreprocess("rgb", "imagenet")(image)
    )


def test_preprocess_uint8_and_float_inputs_agree(image):
    pre = RgbPreprocess("rgb", "imagenet")
    assert torch.equal(pre(image), pre(image.float()))


def test_preprocess_rejects_bad_switches_and_shapes():
    with pytest.raises(ValueError, match="rgb_order must be one of"):
        RgbPreprocess("rbg")
    with pytest.raises(ValueError, match="rgb_scale must be one of"):
        RgbPreprocess("rgb", "0..1")
    with pytest.raises(ValueError, match=r"B x 3 x H x W"):
        RgbPreprocess()(torch.zeros(1, 4, 8, 8))


def test_preprocess_has_no_state_dict_entries():
    assert list(RgbPreprocess().state_dict()) == []
    assert list(joystick_denorm(3).state_dict()) == []


# ------------------------------------------------------------------------------------- blocks
def test_conv_block_keys_are_the_authors():
    assert list(ConvBlock(4, 6).state_dict()) == [
        f"conv_block{i}.{part}"
        for i in (0, 1)
        for part in (
            "conv.weight", "conv.bias", "bn.weight", "bn.bias", "bn.running_mean", "bn.running_var",
            "bn.num_batches_tracked",
        )
    ]  # fmt: skip
    final = ConvBlock(6, 20, final=True, activation="sigmoid")
    assert final.state_dict()["conv_block0.conv.weight"].shape == (6, 6, 3, 3)
    assert final.state_dict()["conv_block1.0.weight"].shape == (20, 6, 1, 1)


def test_final_block_activations():
    x = torch.randn(1, 4, 5, 5)
    seg = ConvBlock(4, 3, final=True, activation="sigmoid").eval().requires_grad_(False)
    dep = ConvBlock(4, 1, final=True, activation="relu").eval().requires_grad_(False)
    s, d = seg(x), dep(x)
    assert float(s.min()) > 0.0 and float(s.max()) < 1.0
    assert float(d.min()) >= 0.0
    raw = seg.conv_block1[0](seg.conv_block0(x))
    torch.testing.assert_close(s, torch.sigmoid(raw))


def test_kaiming_init_std():
    block = ConvBlock(512, 256)
    w = block.conv_block0.conv.weight
    expected = (2.0 / (512 * 9)) ** 0.5  # kaiming normal, ReLU gain, fan_in
    assert abs(float(w.detach().std()) / expected - 1.0) < 0.02


def test_unet_decoder_channels_and_resolution():
    dec = UNetDecoder(1280, [112, 40, 24, 16], [112, 40, 24, 32], 20, "sigmoid").eval()
    assert dec.block3.conv_block0.conv.in_channels == 1392
    assert dec.block2.conv_block0.conv.in_channels == 152
    assert dec.block1.conv_block0.conv.in_channels == 64
    assert dec.block0.conv_block0.conv.in_channels == 40
    neck = torch.randn(1, 1392, 4, 8)
    skips = [torch.randn(1, 40, 8, 16), torch.randn(1, 24, 16, 32), torch.randn(1, 16, 32, 64)]
    assert dec(neck, skips).shape == (1, 20, 64, 128)


def test_up2_is_bilinear_align_corners():
    x = torch.tensor([[[[0.0, 3.0]]]])
    assert torch.allclose(blocks.up2(x), torch.tensor([[[[0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0, 3.0]]]]))


def _manual_gru(cell: nn.GRUCell, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """The GRU equations written out (torch's gate order r, z, n)."""
    wi = x @ cell.weight_ih.T + cell.bias_ih
    wh = h @ cell.weight_hh.T + cell.bias_hh
    n = cell.hidden_size
    r = torch.sigmoid(wi[:, :n] + wh[:, :n])
    z = torch.sigmoid(wi[:, n : 2 * n] + wh[:, n : 2 * n])
    cand = torch.tanh(wi[:, 2 * n :] + r * wh[:, 2 * n :])
    return (1 - z) * cand + z * h


def test_waypoint_planner_rollout_matches_the_equations():
    torch.manual_seed(0)
    planner = WaypointPlanner(context_size=5, hidden_size=16, n_waypoints=4)
    h0, ctx = torch.randn(3, 16), torch.randn(3, 5)
    wps, h_final = planner(h0, ctx)
    xy, h, expected = torch.zeros(3, 2), h0, []
    for _ in range(4):
        h = _manual_gru(planner.gru, torch.cat([xy, ctx], 1), h)
        xy = xy + h @ planner.waypoint_head.weight.T + planner.waypoint_head.bias
        expected.append(xy)
    torch.testing.assert_close(wps, torch.stack(expected, 1), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(h_final, h, atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match="context must be B x 5"):
        planner(h0, torch.randn(3, 4))


def test_command_heads_gather_equals_the_authors_per_sample_loop():
    torch.manual_seed(0)
    heads = CommandHeads([nn.Sequential(nn.Linear(8, 3), nn.ReLU()) for _ in range(3)])
    x = torch.randn(6, 8)
    command = torch.tensor([0, 2, 1, 1, 0, 2])
    with torch.no_grad():
        got = heads(x, command)
        # the selection itself is exact: the row of the chosen head's batched output
        picked = torch.stack([heads.branches[int(c)](x)[i] for i, c in enumerate(command)])
        # the authors' loop runs each sample alone; batched matmuls may differ in the last bit
        loop = torch.cat([heads.branches[int(c)](x[i : i + 1]) for i, c in enumerate(command)])
    assert torch.equal(got, picked)
    torch.testing.assert_close(got, loop, atol=1e-6, rtol=0)


def test_command_heads_reject_bad_commands():
    heads = CommandHeads([nn.Linear(4, 2) for _ in range(3)])
    x = torch.randn(2, 4)
    with pytest.raises(ValueError, match=r"command values must be in 0..2"):
        heads(x, torch.tensor([0, 3]))
    with pytest.raises(ValueError, match="integer tensor"):
        heads(x, torch.tensor([0.0, 1.0]))
    with pytest.raises(ValueError, match="B = 2 vector"):
        heads(x, torch.tensor([0]))


def test_single_command_head_ignores_the_command():
    head = CommandHeads([nn.Linear(4, 2)])
    x = torch.randn(2, 4)
    assert torch.equal(head(x, torch.zeros(0, dtype=torch.int64)), head.branches[0](x))


def test_denormalisation():
    out = torch.tensor([[0.0, 0.25, 1.0, 0.5], [0.5, 0.75, 0.0, 1.0]])
    torch.testing.assert_close(
        joystick_denorm(4)(out),
        torch.stack([out[:, 0] * 2 - 1, out[:, 1], out[:, 2] * 2 - 1, out[:, 3] * 2 - 1], 1),
    )
    torch.testing.assert_close(joystick_denorm(3)(out[:, :3]), joystick_denorm(4)(out)[:, :3])
    xr14 = ControlDenorm([2.0, 0.7], [-1.0, 0.0])
    torch.testing.assert_close(xr14(out[:, :2]), torch.stack([out[:, 0] * 2 - 1, out[:, 1] * 0.7], 1))
    with pytest.raises(ValueError, match="control_dim must be 3"):
        joystick_denorm(2)


# ----------------------------------------------------------------------------------- encoders
@pytest.mark.parametrize(
    "variant, channels",
    [
        ("b0", [32, 16, 24, 40, 80, 112, 192, 320, 1280]),
        ("b1", [32, 16, 24, 40, 80, 112, 192, 320, 1280]),
        ("b3", [40, 24, 32, 48, 96, 136, 232, 384, 1536]),
    ],
)
def test_efficientnet_channels(variant, channels):
    assert EfficientNetEncoder(variant).channels == channels


def test_efficientnet_b0_feature_shapes_at_128x256():
    enc = EfficientNetEncoder("b0").eval()
    with torch.no_grad():
        feats = enc(torch.randn(1, 3, 128, 256))
    assert [tuple(f.shape[1:]) for f in feats] == [
        (32, 64, 128), (16, 64, 128), (24, 32, 64), (40, 16, 32), (80, 8, 16), (112, 8, 16), (192, 4, 8),
        (320, 4, 8), (1280, 4, 8),
    ]  # fmt: skip


def test_bev_stem_and_kaiming_reinit():
    enc = EfficientNetEncoder("b1", in_channels=20, kaiming_reinit=True)
    stem = enc.features[0][0]
    assert stem.weight.shape == (32, 20, 3, 3) and stem.bias is None and stem.stride == (2, 2)
    head = enc.features[8][0].weight  # 1280 x 320 x 1 x 1, fan_in 320
    assert abs(float(head.detach().std()) / (2.0 / 320) ** 0.5 - 1.0) < 0.02


@pytest.mark.parametrize(
    "variant, channels", [("resnet34", [64, 64, 128, 256, 512]), ("resnet50", [64, 256, 512, 1024, 2048])]
)
def test_resnet_channels_and_shapes(variant, channels):
    enc = ResNetEncoder(variant).eval()
    assert enc.channels == channels
    with torch.no_grad():
        feats = enc(torch.randn(1, 3, 64, 128))
    assert [tuple(f.shape[1:]) for f in feats] == [
        (c, 64 // s, 128 // s) for c, s in zip(channels, (2, 4, 8, 16, 32))
    ]


def test_resnet_four_channel_stem():
    conv1 = ResNetEncoder("resnet50", in_channels=4).conv1
    assert conv1.weight.shape == (64, 4, 7, 7) and conv1.bias is None
    assert conv1.stride == (2, 2) and conv1.padding == (3, 3)


def test_pretrained_from_a_local_file(tmp_path):
    torch.manual_seed(1)
    reference = models.resnet34(weights=None)
    path = tmp_path / "resnet34.pth"
    torch.save(reference.state_dict(), path)
    enc = ResNetEncoder("resnet34", pretrained=str(path))
    assert torch.equal(enc.layer3[0].conv1.weight, reference.layer3[0].conv1.weight)
    rgbd = ResNetEncoder("resnet34", in_channels=4, pretrained=str(path))
    assert torch.equal(rgbd.conv1.weight[:, :3], reference.conv1.weight)


def test_pretrained_errors(tmp_path):
    with pytest.raises(
        ValueError, match=r"no/such/file.pth: no such file \(no folder no/such\); expected pretrained"
    ):
        EfficientNetEncoder("b0", pretrained="no/such/file.pth")
    with pytest.raises(
        ValueError, match="pretrained='IMAGENET9' is neither an existing file nor one of the weights"
    ):
        EfficientNetEncoder("b0", pretrained="IMAGENET9")
    wrong = tmp_path / "wrong.pth"
    torch.save({"foo": torch.zeros(1)}, wrong)
    with pytest.raises(ValueError, match="wrong.pth: not a resnet34 state dict"):
        ResNetEncoder("resnet34", pretrained=str(wrong))
    with pytest.raises(ValueError, match="variant must be one of"):
        EfficientNetEncoder("b7")


def test_pretrained_true_means_imagenet1k_v1(monkeypatch):
    seen = {}

    def fake_builder(weights=None):
        seen["weights"] = weights
        return models.efficientnet_b0(weights=None)  # nothing is downloaded

    monkeypatch.setitem(encoders.EFFICIENTNETS, "b0", (fake_builder, models.EfficientNet_B0_Weights))
    EfficientNetEncoder("b0", pretrained=True)
    assert seen["weights"] is models.EfficientNet_B0_Weights.IMAGENET1K_V1
    EfficientNetEncoder("b0", pretrained=False)
    assert seen["weights"] is None

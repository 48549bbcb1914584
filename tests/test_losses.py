"""Task losses against independent numpy formulas, masking, K averaging and the NaN error text."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seqdeepipc.training.losses import bce_dice, depth_loss, l1_l2, seg_loss, task_losses


def np_bce_dice(p: np.ndarray, t: np.ndarray) -> float:
    p, t = p.astype(np.float64).ravel(), t.astype(np.float64).ravel()
    bce = -np.mean(t * np.log(p) + (1 - t) * np.log(1 - p))
    dice = 1 - (2 * np.sum(p * t) + 1e-7) / (np.sum(p) + np.sum(t) + 1e-7)
    return float(bce + dice)


def test_bce_dice_tiny_case_by_hand():
    p = torch.tensor([0.9, 0.2, 0.6, 0.1])
    t = torch.tensor([1.0, 0.0, 1.0, 0.0])
    bce = -(np.log(0.9) + np.log(0.8) + np.log(0.6) + np.log(0.9)) / 4
    dice = 1 - (2 * (0.9 + 0.6) + 1e-7) / (1.8 + 2.0 + 1e-7)
    assert bce_dice(p, t).item() == pytest.approx(bce + dice, rel=1e-6)


def test_bce_dice_matches_numpy_on_random_maps():
    rng = np.random.default_rng(0)
    p = rng.uniform(0.01, 0.99, (2, 5, 3, 4)).astype(np.float32)
    t = np.eye(5, dtype=np.float32)[rng.integers(0, 5, (2, 3, 4))].transpose(0, 3, 1, 2)
    assert bce_dice(torch.from_numpy(p), torch.from_numpy(t)).item() == pytest.approx(
        np_bce_dice(p, t), rel=1e-5
    )


def test_seg_loss_averages_frames_with_one_hot_targets():
    rng = np.random.default_rng(1)
    b, k, c, h, w = 2, 3, 4, 3, 5
    p = rng.uniform(0.01, 0.99, (b, k, c, h, w)).astype(np.float32)
    labels = rng.integers(0, c, (b, k, h, w))
    onehot = np.eye(c)[labels].transpose(0, 1, 4, 2, 3)  # B K C H W
    expected = np.mean([np_bce_dice(p[:, i], onehot[:, i]) for i in range(k)])
    got = seg_loss(torch.from_numpy(p), torch.from_numpy(labels))
    assert got.item() == pytest.approx(expected, rel=1e-5)


def test_seg_loss_rejects_labels_out_of_range():
    with pytest.raises(ValueError, match=r"seg labels must be in \[0, 3\], got values in \[0, 7\]"):
        seg_loss(torch.rand(1, 1, 4, 2, 2), torch.tensor([[[[0, 7], [1, 2]]]]))


def test_l1_l2_plain_and_masked():
    pred = torch.tensor([1.0, 2.0, 3.0, 4.0])
    target = torch.tensor([0.0, 4.0, float("nan"), 3.5])
    mask = ~torch.isnan(target)
    d = np.array([1.0, -2.0, 0.5])
    assert l1_l2(pred, target, mask).item() == pytest.approx(np.mean(np.abs(d)) + np.mean(d**2))
    both = torch.tensor([0.0, 4.0, 3.0, 3.5])
    d = np.array([1.0, -2.0, 0.0, 0.5])
    assert l1_l2(pred, both).item() == pytest.approx(np.mean(np.abs(d)) + np.mean(d**2))
    assert torch.isnan(l1_l2(pred, target))  # unmasked NaN is not hidden


def test_masked_nan_targets_give_finite_gradients():
    pred = torch.tensor([1.0, 2.0, 3.0], requires_grad=True)
    target = torch.tensor([0.0, float("nan"), 1.0])
    l1_l2(pred, target, ~torch.isnan(target)).backward()
    # d/dp (|d| + d^2) / 2 over the two valid elements
    assert pred.grad.tolist() == pytest.approx([(1 + 2) / 2, 0.0, (1 + 4) / 2])


def test_depth_loss_masks_nan_and_averages_frames():
    rng = np.random.default_rng(2)
    pred = rng.uniform(0, 1, (2, 3, 1, 2, 3))
    target = rng.uniform(0, 1, (2, 3, 1, 2, 3))
    target[0, 0, 0, 0, :2] = np.nan
    target[:, 2] = np.nan  # frame 2 has no valid pixel: left out of the frame mean
    per_frame = []
    for k in range(2):
        d = (pred[:, k] - target[:, k]).ravel()
        d = d[~np.isnan(d)]
        per_frame.append(np.mean(np.abs(d)) + np.mean(d**2))
    got = depth_loss(torch.from_numpy(pred), torch.from_numpy(target))
    assert got.item() == pytest.approx(np.mean(per_frame))
    all_invalid = torch.full((1, 2, 1, 2, 2), float("nan"))
    p = torch.rand(1, 2, 1, 2, 2, requires_grad=True)
    zero = depth_loss(p, all_invalid)
    assert zero.item() == 0.0 and zero.requires_grad


def make_batch(b=2, k=2, c=5, h=3, w=4, n=5, cc=3):
    g = torch.Generator().manual_seed(3)
    outputs = {
        "seg": torch.rand(b, k, c, h, w, generator=g) * 0.9 + 0.05,
        "depth": torch.rand(b, k, 1, h, w, generator=g),
        "bev": torch.rand(b, k, c, 8, 8, generator=g),
        "waypoints": torch.randn(b, n, 2, generator=g),
        "control": torch.randn(b, cc, generator=g),
    }
    batch = {
        "seg": torch.randint(0, c, (b, k, h, w), generator=g),
        "depth": torch.rand(b, k, 1, h, w, generator=g),
        "waypoints": torch.randn(b, n, 2, generator=g),
        "control": torch.randn(b, cc, generator=g),
        "meta": [{"route": "route_b", "stem": "000012"}, {"route": "route_a", "stem": "000040"}],
    }
    return outputs, batch


def test_task_losses_computes_only_declared_tasks():
    outputs, batch = make_batch()
    losses = task_losses(outputs, batch, ["seg", "bev", "control"])
    assert list(losses) == ["seg", "control"]
    all_tasks = task_losses(outputs, batch, ["seg", "depth", "bev", "waypoints", "control"])
    assert list(all_tasks) == ["seg", "depth", "waypoints", "control"]
    d = (outputs["waypoints"] - batch["waypoints"]).numpy()
    assert all_tasks["waypoints"].item() == pytest.approx(np.mean(np.abs(d)) + np.mean(d**2), rel=1e-6)


def test_task_losses_nan_error_names_task_routes_and_frames():
    outputs, batch = make_batch()
    outputs["control"][1, 0] = float("nan")
    with pytest.raises(ValueError) as err:
        task_losses(outputs, batch, ["seg", "waypoints", "control"])
    assert str(err.value) == (
        "non-finite control loss (nan); batch routes ['route_a', 'route_b']; "
        "frames ['route_b/000012', 'route_a/000040']"
    )
    outputs, batch = make_batch()
    batch["waypoints"][0, 0, 0] = float("inf")
    del batch["meta"]
    with pytest.raises(ValueError, match=r"^non-finite waypoints loss \(inf\)$"):
        task_losses(outputs, batch, ["waypoints"])


def test_task_losses_reports_missing_keys_and_shapes():
    outputs, batch = make_batch()
    with pytest.raises(ValueError, match="unknown task 'speed'"):
        task_losses(outputs, batch, ["speed"])
    del outputs["depth"]
    with pytest.raises(ValueError, match="outputs lack key 'depth'"):
        task_losses(outputs, batch, ["depth"])
    outputs, batch = make_batch(cc=4)
    batch["control"] = batch["control"][:, :3]
    with pytest.raises(
        ValueError, match=r"task 'control': regression loss: pred \(2, 4\) and target \(2, 3\)"
    ):
        task_losses(outputs, batch, ["control"])

"""Metrics against independent numpy computations; accumulation over batches == one pass over all."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seqdeepipc.training.metrics import METRICS, MetricSet, get_metric, per_frame_metrics

C, H, W, K, N = 6, 4, 5, 2, 5


def random_batches(n_batches=3, b=4, seed=0):
    """Batches of (outputs, batch) with some absent classes and some NaN depth."""
    rng = np.random.default_rng(seed)
    result = []
    for _ in range(n_batches):
        seg_p = rng.uniform(0, 1, (b, K, C, H, W)) ** 2  # mostly below 0.5: several channels stay empty
        seg_p[:, :, 5] = 0.0  # class 5 never predicted (not even by argmax) ...
        labels = rng.integers(0, 4, (b, K, H, W))  # ... nor labelled: excluded from the mean IoU
        depth_t = rng.uniform(0, 1, (b, K, 1, H, W))
        depth_t[0, -1, 0, 0, :3] = np.nan
        outputs = {
            "seg": torch.from_numpy(seg_p).float(),
            "depth": torch.from_numpy(rng.uniform(0, 1, (b, K, 1, H, W))).float(),
            "waypoints": torch.from_numpy(rng.normal(0, 2, (b, N, 2))).float(),
            "control": torch.from_numpy(rng.normal(0, 1, (b, 3))).float(),
        }
        batch = {
            "seg": torch.from_numpy(labels),
            "depth": torch.from_numpy(depth_t).float(),
            "waypoints": torch.from_numpy(rng.normal(0, 2, (b, N, 2))).float(),
            "control": torch.from_numpy(rng.normal(0, 1, (b, 3))).float(),
            "meta": [{"route": "r", "stem": f"{i:06d}"} for i in range(b)],
        }
        result.append((outputs, batch))
    return result


def cat(batches, source, key):
    return np.concatenate([(o if source == "out" else b)[key].numpy() for o, b in batches])


def np_onehot(labels):
    return np.moveaxis(np.eye(C, dtype=bool)[labels], -1, 1)  # B x C x H x W


def np_global_iou(pred, labels):
    p, t = pred > 0.5, np_onehot(labels)
    inter = (p & t).reshape(len(p), -1).sum(1)
    union = (p | t).reshape(len(p), -1).sum(1)
    return inter / union


def np_class_iou(pred, labels, first=1, argmax=False):
    p = np_onehot(pred.argmax(1)) if argmax else pred > 0.5
    t = np_onehot(labels)
    inter = (p & t).sum(axis=(0, 2, 3)).astype(float)
    union = (p | t).sum(axis=(0, 2, 3)).astype(float)
    iou = np.full(C, np.nan)
    present = union > 0
    iou[present] = inter[present] / union[present]
    iou[:first] = np.nan
    return iou, np.nanmean(iou)


def score(batches, outputs=("seg", "depth", "waypoints", "control"), **options) -> dict[str, float]:
    """The MetricSet's test values over ``batches`` for the given output keys."""
    metric = MetricSet(outputs, n_classes=C, **options)
    for o, b in batches:
        metric.update(o, b)
    return {k: v.item() for k, v in metric.compute().items()}


def test_global_iou_is_mean_of_last_frame_values():
    batches = random_batches()
    expected = np_global_iou(cat(batches, "out", "seg")[:, -1], cat(batches, "batch", "seg")[:, -1])
    assert score(batches)["seg_iou"] == pytest.approx(expected.mean(), rel=1e-6)
    # earlier frames do not matter
    o, b = batches[0]
    o2 = dict(o, seg=o["seg"].clone())
    o2["seg"][:, 0] = 1.0
    assert score([(o, b)], ["seg"])["seg_iou"] == score([(o2, b)], ["seg"])["seg_iou"]


def test_global_iou_of_a_perfect_prediction_is_one():
    labels = torch.randint(0, C, (2, K, H, W))
    pred = torch.nn.functional.one_hot(labels, C).movedim(-1, 2).float()
    assert score([({"seg": pred}, {"seg": labels})], ["seg"])["seg_iou"] == 1.0


@pytest.mark.parametrize("include_none, argmax", [(False, False), (True, False), (False, True)])
def test_class_iou_accumulates_over_the_test_set(include_none, argmax):
    batches = random_batches()
    metric = MetricSet(["seg"], C, include_none=include_none, mode="argmax" if argmax else "threshold")
    for o, b in batches:
        metric.update(o, b)
    per_class, mean = np_class_iou(
        cat(batches, "out", "seg")[:, -1],
        cat(batches, "batch", "seg")[:, -1],
        0 if include_none else 1,
        argmax,
    )
    got = metric.per_class_iou().numpy()
    assert np.isnan(got[5]) and np.isnan(per_class[5])  # absent from prediction and truth: excluded
    np.testing.assert_allclose(got, per_class, rtol=1e-12, equal_nan=True)
    assert metric.compute()["seg_miou"].item() == pytest.approx(mean, rel=1e-6)
    assert np.isnan(got[0]) != include_none


def test_masked_depth_mae_skips_nan_pixels_and_empty_frames():
    batches = random_batches()
    batches[1][1]["depth"][2, -1] = float("nan")  # one frame with no valid pixel
    pred = cat(batches, "out", "depth")[:, -1].reshape(12, -1)
    target = cat(batches, "batch", "depth")[:, -1].reshape(12, -1)
    per_frame = [np.nanmean(np.abs(p - t)) for p, t in zip(pred, target) if not np.isnan(t).all()]
    assert len(per_frame) == 11
    assert score(batches)["depth_mae"] == pytest.approx(np.mean(per_frame), rel=1e-6)


def test_waypoint_mae_authors_and_paper():
    batches = random_batches()
    values = score(batches, ["waypoints"])
    authors, paper = values["wp_mae"], values["wp_mae_paper"]
    d = np.abs(cat(batches, "out", "waypoints") - cat(batches, "batch", "waypoints"))
    assert authors == pytest.approx(d.mean(), rel=1e-6)  # F.l1_loss over N x 2
    expected_paper = np.mean([np.mean(np.sum(s, axis=1)) for s in d])  # (1/N) sum_l ||.||_1
    assert paper == pytest.approx(expected_paper, rel=1e-6)
    assert paper == pytest.approx(2 * authors, rel=1e-6)


def test_control_mae_on_head_and_on_blended_control():
    batches = random_batches()
    blended = [({**o, "control_blended": torch.zeros_like(b["control"])}, b) for o, b in batches]
    values = score(blended, ["control", "control_blended"])
    target = cat(batches, "batch", "control")
    assert values["ctrl_mae"] == pytest.approx(
        np.abs(cat(batches, "out", "control") - target).mean(), rel=1e-6
    )
    assert values["ctrl_mae_blended"] == pytest.approx(np.abs(target).mean(), rel=1e-6)


CHANNELS = ("ctrl_mae_x", "ctrl_mae_y", "ctrl_mae_theta")


def test_per_frame_metrics_match_numpy():
    ((o, b),) = random_batches(1)
    frame = per_frame_metrics(o, b)
    assert set(frame) == {"seg_iou", "seg_miou", "depth_mae", "wp_mae", "wp_mae_paper", "ctrl_mae", *CHANNELS}
    assert all(v.shape == (4,) for v in frame.values())
    np.testing.assert_allclose(
        frame["seg_iou"], np_global_iou(o["seg"][:, -1].numpy(), b["seg"][:, -1].numpy())
    )
    for i in range(4):
        _, miou = np_class_iou(o["seg"][i : i + 1, -1].numpy(), b["seg"][i : i + 1, -1].numpy())
        assert frame["seg_miou"][i].item() == pytest.approx(miou)
    d = np.abs(o["waypoints"].numpy() - b["waypoints"].numpy())
    np.testing.assert_allclose(frame["wp_mae"], d.reshape(4, -1).mean(1), rtol=1e-6)
    np.testing.assert_allclose(frame["wp_mae_paper"], d.sum(2).mean(1), rtol=1e-6)
    np.testing.assert_allclose(
        frame["ctrl_mae"], np.abs(o["control"] - b["control"]).mean(1).numpy(), rtol=1e-6
    )
    for c, name in enumerate(CHANNELS):
        np.testing.assert_allclose(frame[name], np.abs(o["control"] - b["control"])[:, c].numpy(), rtol=1e-6)
    np.testing.assert_allclose(sum(frame[n] for n in CHANNELS) / 3, frame["ctrl_mae"], rtol=1e-9)  # (1/3) sum
    dp, dt = o["depth"][:, -1].numpy().reshape(4, -1), b["depth"][:, -1].numpy().reshape(4, -1)
    np.testing.assert_allclose(frame["depth_mae"], np.nanmean(np.abs(dp - dt), axis=1), rtol=1e-6)
    only_seg = per_frame_metrics({"seg": o["seg"]}, b)
    assert set(only_seg) == {"seg_iou", "seg_miou"}


@pytest.mark.parametrize(
    "tasks, keys",
    [
        (
            ["seg", "depth", "bev", "waypoints", "control"],
            {"seg_iou", "seg_miou", "depth_mae", "wp_mae", "wp_mae_paper", "ctrl_mae", *CHANNELS},
        ),
        (["seg", "depth", "waypoints"], {"seg_iou", "seg_miou", "depth_mae", "wp_mae", "wp_mae_paper"}),
        (["seg", "control"], {"seg_iou", "seg_miou", "ctrl_mae", *CHANNELS}),
    ],
)
def test_metric_collection_follows_tasks(tasks, keys):
    batches = random_batches()
    coll = MetricSet(tasks, n_classes=C)
    for o, b in batches:
        coll.update(o, b)
        assert set(coll.frame_values) == keys
        alone = per_frame_metrics(o, b)  # the per-frame values, however the set computed them
        assert all(
            torch.allclose(v, alone[k], equal_nan=True) for k, v in coll.frame_values.items()
        )  # the per-frame values it accumulated, for the CSV rows
    values = coll.compute()
    assert set(values) == keys
    assert all(torch.isfinite(v) for v in values.values())
    once = MetricSet(tasks, n_classes=C)
    o_all = {k: torch.cat([o[k] for o, _ in batches]) for k in batches[0][0]}
    b_all = {k: torch.cat([b[k] for _, b in batches]) for k in batches[0][1] if k != "meta"}
    once.update(o_all, b_all)
    for k, v in once.compute().items():
        assert values[k].item() == pytest.approx(v.item(), rel=1e-6)
    coll.reset()
    with pytest.warns(UserWarning, match="called before the ``update``"):
        assert torch.isnan(coll.compute()["seg_iou"])


def test_missing_keys_raise_clear_errors():
    with pytest.raises(ValueError, match=r"outputs\['control_blended'\] is missing"):
        MetricSet(["control_blended"]).update({"control": torch.zeros(1, 3)}, {"control": torch.zeros(1, 3)})
    with pytest.raises(ValueError, match=r"outputs\['seg'\] must have 5 dims"):
        MetricSet(["seg"], C).update(
            {"seg": torch.zeros(1, C, H, W)}, {"seg": torch.zeros(1, 1, H, W, dtype=torch.int64)}
        )
    with pytest.raises(ValueError, match="unknown metric 'iou'; expected one of"):
        get_metric("iou")


def test_the_spec_is_the_one_list():
    names = [m.name for m in METRICS]
    assert len(names) == len(set(names))
    assert [m.name for m in METRICS if m.table3] == ["seg_iou", "depth_mae", "wp_mae", "ctrl_mae"]  # Table 3
    assert [m.name for m in METRICS if m.pooled] == ["seg_miou"]  # the only one not a mean of frames
    assert {m.name for m in METRICS if m.higher_is_better} == {"seg_iou", "seg_miou"}

"""The reader, the checker and the DataModule on a tiny dataset written by the synthetic generator."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from seqdeepipc.data import layout
from seqdeepipc.data.check import check_root
from seqdeepipc.data.datamodule import Go2DataModule


def test_check_passes_on_synthetic(synthetic_root):
    report = check_root(synthetic_root, full=True)
    assert report.usable, "\n".join(map(str, report.problems))
    splits = report.stats["splits"]
    assert [splits[s]["routes"] for s in layout.SPLITS] == [2, 1, 1]
    assert all(splits[s]["frames"] == 45 * splits[s]["routes"] for s in layout.SPLITS)
    # 45 frames: K=1 range(5, 20) = 15, K=2 range(5, 17) = 12, K=3 range(5, 14) = 9 windows per route
    assert [splits["train"][f"windows_k{k}"] for k in (1, 2, 3)] == [30, 24, 18]
    assert sum(splits["train"]["class_frequency"].values()) == pytest.approx(1.0, abs=1e-4)


def test_datamodule_on_synthetic(synthetic_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dm = Go2DataModule(synthetic_root, seq_len=3, input_size=(32, 64), batch_size=5)
        batch = next(iter(dm.train_dataloader()))
    assert dm.frame_rate_hz == float(layout.read_metadata(synthetic_root).get("frame_rate_hz", 1.0))
    assert batch["rgb"].shape == (5, 3, 3, 32, 64) and batch["rgb"].dtype == torch.uint8
    assert batch["points"].shape == (5, 3, 2, 32, 64) and batch["depth"].shape == (5, 3, 1, 32, 64)
    assert batch["seg"].shape == (5, 3, 32, 64) and batch["seg"].dtype == torch.int64
    assert int(batch["seg"].min()) >= 0 and int(batch["seg"].max()) < layout.N_CLASSES
    depth = batch["depth"][torch.isfinite(batch["depth"])]
    assert depth.numel() > 0 and float(depth.min()) >= 0.0 and float(depth.max()) <= 1.0
    # invalid points and depth agree (both NaN in the paper's mode)
    assert torch.equal(torch.isnan(batch["points"][:, :, :1]), torch.isnan(batch["depth"]))
    assert set(batch["command"].tolist()) <= {0, 1, 2}
    assert torch.isfinite(batch["waypoints"]).all() and torch.isfinite(batch["route_points"]).all()
    assert torch.isfinite(batch["speed"]).all() and (batch["speed"] >= 0).all()
    assert (batch["control"].abs() <= 1).all()
    # the robot walks forward: the last waypoint is ahead (y > 0) and a few metres away
    last = batch["waypoints"][:, -1]
    assert (last[:, 1] > 0).all(), last
    d = dm.describe()
    assert d["splits"]["train"]["routes"] == 2 and d["splits"]["val"]["windows"] == 9


def test_mean_speed_is_walking_pace(synthetic_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dm = Go2DataModule(synthetic_root, seq_len=1, input_size=(8, 16))
    speed = dm.dataset("train").index.speed
    assert 0.2 < float(np.median(speed)) < 2.0  # Go2 teleoperated walking, m/s

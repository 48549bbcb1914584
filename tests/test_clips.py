"""Clip batching: clips of consecutive windows, every window once an epoch, each distinct frame encoded once."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seqdeepipc.data.clips import ClipBatchSampler, shared_frames, window_clips
from seqdeepipc.data.datamodule import Go2DataModule
from seqdeepipc.nets import build_net
from seqdeepipc.nets.registry import list_models
from seqdeepipc.training.clips import clip_forward, clip_targets, distinct
from seqdeepipc.training.losses import LOSS_TASKS, task_losses
from test_nets import SMALL, SMALL_BEV, make_batch

DM = dict(seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1, input_size=(2, 4), drop_last=False)


@pytest.fixture
def clip_root(root, write_route):
    write_route("train", "a", 12)  # K = 3 with DM's gaps: 7 windows
    write_route("train", "b", 15)  # 10 windows
    write_route("val", "c", 9)
    write_route("test", "d", 8)
    return root


def test_clips_are_consecutive_windows_of_one_route():
    route = np.array([0] * 9 + [1] * 4)
    start = np.array(list(range(9)) + list(range(4)))
    clips = window_clips(route, start, seq_gap=3, length=2)
    assert sorted(w for c in clips for w in c) == list(range(13))  # every window exactly once
    for clip in clips:
        assert len(clip) <= 2 and len({int(route[w]) for w in clip}) == 1
        assert all(start[b] == start[a] + 3 for a, b in zip(clip, clip[1:]))
    # route 0's chains 0,3,6 / 1,4,7 / 2,5,8 cut into pairs; route 1's 0,3 / 1 / 2
    assert [list(start[c]) for c in clips] == [[0, 3], [6], [1, 4], [7], [2, 5], [8], [0, 3], [1], [2]]
    assert window_clips(route, start, 3, 1) == [[w] for w in np.lexsort((start, start % 3, route))]
    with pytest.raises(ValueError, match="clip_windows must be an integer >= 1"):
        window_clips(route, start, 3, 0)


def test_clip_sampler_covers_every_window_once_and_follows_seed_and_epoch():
    clips = [[0, 1, 2], [3, 4], [5], [6, 7, 8]]
    sampler = ClipBatchSampler(clips, batch_size=4, seed=1)
    first = list(sampler)
    assert len(first) == len(sampler) == 3 and [len(b) for b in first] == [4, 4, 1]
    assert sorted(w for b in first for w in b) == list(range(9))
    assert list(ClipBatchSampler(clips, 4, seed=1)) == first  # same seed, same epoch: same order
    sampler.set_epoch(1)
    orders = {tuple(tuple(b) for b in ClipBatchSampler(clips, 4, seed=s)) for s in range(6)}
    assert len(orders) > 1
    assert len(ClipBatchSampler(clips, 4, drop_last=True)) == 2
    flat = [w for b in first for w in b]
    for clip in clips:  # a clip stays in order and in one piece in the window order
        at = flat.index(clip[0])
        assert flat[at : at + len(clip)] == clip


def test_shared_frames_index_the_distinct_frames():
    meta = [{"route": "a", "frames": ["1", "2", "3"]}, {"route": "a", "frames": ["2", "3", "4"]}]
    meta.append({"route": "b", "frames": ["2", "3", "4"]})
    first, inverse = shared_frames(meta)
    assert first.tolist() == [0, 1, 2, 5, 6, 7, 8]
    assert inverse.tolist() == [[0, 1, 2], [1, 2, 3], [4, 5, 6]]


def _windows(loader):
    return [(m["route"], m["stem"]) for batch in loader for m in batch["meta"]]


def test_clip_loader_covers_every_window_and_its_index_rebuilds_the_batch(clip_root):
    single = Go2DataModule(clip_root, seq_len=3, batch_size=4, **DM)
    clips = Go2DataModule(clip_root, seq_len=3, batch_size=4, clip_windows=4, **DM)
    windows = _windows(clips.train_dataloader())
    assert sorted(windows) == sorted(_windows(single.train_dataloader())) and len(set(windows)) == 17
    n_distinct = 0
    for batch in clips.train_dataloader():
        first, inverse = batch["frame_first"], batch["frame_inverse"]
        n_distinct += len(first)
        for key in ("rgb", "points", "depth", "seg"):
            x = batch[key]
            rebuilt = distinct(x, first)[inverse.flatten()].view_as(x)
            assert torch.equal(rebuilt.nan_to_num(-9), x.nan_to_num(-9)), key
    assert n_distinct < 17 * 3  # windows of one clip share frames
    val = [_windows(clips.val_dataloader()) for _ in range(2)]  # clips in their own order, every window once
    assert val[0] == val[1] and sorted(val[0]) == sorted(_windows(single.val_dataloader()))
    assert all("frame_first" in b for b in clips.val_dataloader())
    test = list(clips.test_dataloader())  # frame order (the stepped controller), shared frames marked
    assert _windows(test) == _windows(single.test_dataloader())
    assert all("frame_first" in b and len(b["frame_first"]) < b["rgb"].shape[0] * 3 for b in test[:-1])


def test_clip_windows_1_is_todays_loader(clip_root):
    kw = dict(seq_len=3, batch_size=3, seed=2, **DM)
    today = list(Go2DataModule(clip_root, **kw).train_dataloader())
    again = list(Go2DataModule(clip_root, clip_windows=1, **kw).train_dataloader())
    assert len(today) == len(again)
    for a, b in zip(today, again):
        assert "frame_first" not in b and a["meta"] == b["meta"]
        assert all(torch.equal(a[k].nan_to_num(-9), b[k].nan_to_num(-9)) for k in a if k != "meta")
    with pytest.raises(ValueError, match="data.clip_windows must be an integer >= 1, got 0"):
        Go2DataModule(clip_root, clip_windows=0, **kw)


def clip_batch(k: int, n_windows: int, size: tuple[int, int] = SMALL) -> dict:
    """Windows w_i = frames i .. i + K - 1 of one route of n_windows + K - 1 frames, as a clip batch."""
    n_frames = n_windows + k - 1
    frames = make_batch(n_frames, 1, *size, seed=k)
    batch = {
        key: torch.stack([frames[key][i : i + k, 0] for i in range(n_windows)])
        for key in frames
        if frames[key].dim() == 5
    }
    batch.update({key: frames[key][:n_windows] for key in ("route_points", "speed", "command")})
    batch["frame_first"] = torch.tensor(
        [i * k for i in range(n_windows)] + [(n_windows - 1) * k + j for j in range(1, k)]
    )
    batch["frame_inverse"] = torch.arange(n_windows).view(-1, 1) + torch.arange(k).view(1, -1)
    return batch


TINY = (32, 64)


# the proposed net and the one without a camera in the fast suite, every registry model in the slow one
FAST = ("seq_deepipc", "blind")


@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in list_models()]
)
def test_clip_forward_equals_the_windows_one_by_one(name):
    torch.manual_seed(0)
    # float64: the comparison sees the clip path's indexing, not the rounding of a different batch size
    options = {"bev_rows": TINY[0], "bev_cols": TINY[1]} if "deepipc" in name else {}
    net = build_net(name, **options).eval().double()
    for k in (1, 3):
        batch = {
            key: v.double() if v.dtype != torch.int64 else v for key, v in clip_batch(k, 3, TINY).items()
        }
        with torch.no_grad():
            outputs, encoded = clip_forward(net, batch)
            for i in range(3):
                one = net({key: v[i : i + 1] for key, v in batch.items() if not key.startswith("frame_")})
                for key, value in one.items():
                    assert torch.allclose(outputs[key][i : i + 1], value, atol=1e-6, rtol=0), (key, i, k)
        if "rgb" in net.input_keys:
            assert encoded["seg"].shape[0] == 3 + k - 1  # each distinct frame encoded once


@pytest.mark.parametrize("k", [1, 3])
def test_clip_losses_per_window_are_the_authors_and_distinct_counts_each_frame_once(k):
    torch.manual_seed(0)
    net = build_net("seq_deepipc", **SMALL_BEV).eval()
    batch = clip_batch(k, n_windows=3)
    batch["seg"] = torch.randint(0, 20, (*batch["rgb"].shape[:2], *SMALL))
    batch.update(waypoints=torch.randn(3, 5, 2), control=torch.rand(3, 3))
    tasks = [t for t in LOSS_TASKS if t in net.tasks]
    labels = {**batch, "depth": batch["depth"] * 0 + 0.5}  # the depth target (the input keeps its NaN rows)
    with torch.no_grad():
        plain = task_losses(
            net({key: v for key, v in batch.items() if not key.startswith("frame_")}), labels, tasks
        )
        outputs, encoded = clip_forward(net, batch)
        per_window = task_losses(*clip_targets(outputs, encoded, labels, "per_window"), tasks)
        once = task_losses(*clip_targets(outputs, encoded, labels, "distinct"), tasks)
    for task in tasks:
        assert torch.allclose(per_window[task], plain[task], atol=1e-6), task
    from seqdeepipc.training.losses import bce_dice, one_hot_frames

    seg_once = bce_dice(encoded["seg"], one_hot_frames(distinct(batch["seg"], batch["frame_first"]), 20))
    assert torch.allclose(once["seg"], seg_once, atol=1e-6)
    assert torch.equal(once["waypoints"], per_window["waypoints"])
    assert torch.equal(once["control"], per_window["control"])
    if k == 1:  # no frame is shared: one slot of N frames is the mean over the batch's frames at K = 1
        assert torch.allclose(once["seg"], plain["seg"], atol=1e-6)
    with pytest.raises(ValueError, match="perception_frames must be one of"):
        clip_targets(outputs, encoded, labels, "twice")


def test_the_module_picks_adamws_implementation_and_refuses_others():
    from functools import partial

    from seqdeepipc.training.lit import NavModule
    from seqdeepipc.training.weighting import FixedWeights
    from test_export import PAPER_PROTOCOL

    net = build_net("blind")
    for name, flag in (("default", None), ("foreach", "foreach"), ("fused", "fused")):
        module = NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL, adamw=name)
        optimizer = module.configure_optimizers()["optimizer"]
        assert isinstance(optimizer, torch.optim.AdamW)
        if flag:
            assert optimizer.defaults[flag] is True
    with pytest.raises(
        ValueError, match=r"adamw must be one of \('default', 'foreach', 'fused'\), got 'fast'"
    ):
        NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL, adamw="fast")
    with pytest.raises(ValueError, match="perception_frames must be one of"):
        NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL, perception_frames="all")


@pytest.mark.slow  # a Lightning fit per training path (about a minute on 2 cores)
def test_bench_fit_records_windows_per_second_for_each_path(synthetic_root, tmp_path):
    import json

    from seqdeepipc.bench import run
    from seqdeepipc.benchmarks.args import parse_args

    argv = ["what=fit", "models=seq_deepipc", "seq=3", "size=32x64", "fit_steps=1", "warmup=1",
            "train_repeats=1", f"root={synthetic_root}", f"out={tmp_path}"]  # fmt: skip
    run(parse_args(argv), argv)
    records = json.loads((tmp_path / "results.json").read_text())
    fits = {r["path"]: r for r in records if r["what"] == "fit"}
    assert set(fits) == {"reference", "fast"}
    for r in fits.values():
        assert r["model"] == "seq_deepipc" and r["seq"] == 3 and r["device"] == "cpu" and r["threads"] >= 1
        assert r["windows_per_s"] == r["median"] > 0 and r["unit"] == "windows/s"
    assert [r["path"] for r in records if r["what"] == "fit_speedup"] == ["fast"]
    assert {r["path"] for r in records if r["what"] == "fit_overhead"} == {"reference", "fast"}


def test_the_speed_groups_set_the_fast_path_and_its_switches_apply():
    from omegaconf import OmegaConf

    from seqdeepipc.config import compose_train
    from seqdeepipc.training.build import apply_backend_switches

    fast = compose_train(["profile=quick", "seq=3"])
    assert (fast.data.clip_windows, fast.adamw, fast.compile, fast.fill_uninitialized_memory) == (
        5,
        "fused",
        False,
        False,
    )
    assert compose_train(["profile=quick", "seq=1"]).data.clip_windows == 1  # K = 1 windows share no frame
    reference = compose_train(["profile=quick", "seq=3", "speed=reference"])
    assert (reference.data.clip_windows, reference.adamw, reference.fill_uninitialized_memory) == (
        1,
        "default",
        True,
    )
    assert compose_train(["seq=3"]).data.clip_windows == 1  # the paper profile: the authors' path
    try:
        apply_backend_switches(fast)
        assert torch.utils.deterministic.fill_uninitialized_memory is False
        apply_backend_switches(reference)
        assert torch.utils.deterministic.fill_uninitialized_memory is True
        with pytest.raises(ValueError, match="fill_uninitialized_memory='no': expected true or false"):
            apply_backend_switches(OmegaConf.create({"fill_uninitialized_memory": "no"}))
    finally:
        torch.utils.deterministic.fill_uninitialized_memory = True


@pytest.mark.slow  # torch.compile on a CPU: tens of seconds even for the small blind net
def test_compile_keeps_the_networks_outputs_and_state_dict():
    from functools import partial

    from seqdeepipc.training.lit import NavModule
    from seqdeepipc.training.weighting import FixedWeights
    from test_export import PAPER_PROTOCOL

    torch.manual_seed(0)
    net = build_net("blind").eval()
    batch = make_batch(4, 1, *TINY)
    eager = net(batch)
    module = NavModule(net, weighting=partial(FixedWeights), protocol=PAPER_PROTOCOL, compile=True).eval()
    compiled = module(batch)
    for key, value in eager.items():
        assert torch.allclose(compiled[key], value, atol=1e-5), key
    assert set(module.state_dict()) == {f"net.{k}" for k in net.state_dict()} | {
        k for k in module.state_dict() if not k.startswith("net.")
    }
    assert not any("_orig_mod" in k for k in module.state_dict())

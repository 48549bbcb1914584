"""The packed training cache: batches identical to the raw loader's, incremental packing, the CLI,
and every way a cache can be wrong (stale, other preprocessing, truncated, killed, disk full)."""

from __future__ import annotations

import errno
import json
import os
import pickle
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from seqdeepipc import cli
from seqdeepipc.config import CONF_DIR
from seqdeepipc.data import layout, pack
from seqdeepipc.data.datamodule import Go2DataModule
from seqdeepipc.data.packed import (
    CacheError,
    PackedWindowDataset,
    Preprocessing,
    open_shard,
    pack_dir,
    read_manifest,
)
from seqdeepipc.data.windows import WindowDataset

SMALL = dict(seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1)
HW = (12, 20)  # raw frames; the loader resizes to SIZE in both axes
SIZE = (8, 12)
# the data-module switches a variant sets (conf/variant/*.yaml): the preprocessing and the targets
VARIANT_KEYS = (
    "invalid_points", "depth_range_m", "command_priority", "speed_unit", "geo_constants", "bearing_hold",
    "rp_track_from",
)  # fmt: skip


def variant_options(name: str) -> dict:
    conf = yaml.safe_load((CONF_DIR / "variant" / f"{name}.yaml").read_text())
    return {k: conf[k] for k in VARIANT_KEYS}


def random_frames(seed: int):
    """rgb / cloud / seg writers with seeded noise: NaN, +inf and -inf points and ignore (255) labels."""

    def rgb(i, hw):
        return np.random.default_rng([seed, i, 0]).integers(0, 256, (*hw, 3), dtype=np.uint8)

    def cloud(i, hw):
        rng = np.random.default_rng([seed, i, 1])
        xyz = rng.normal(0.0, 20.0, (*hw, 3)).astype(np.float32)
        for value in (np.nan, np.inf, -np.inf):
            xyz[rng.random(hw) < 0.05, rng.integers(0, 3)] = value
        return xyz

    def seg(i, hw):
        ids = np.array([*range(19), 255], dtype=np.uint8)
        return ids[np.random.default_rng([seed, i, 2]).integers(0, len(ids), hw)]

    return dict(rgb=rgb, cloud=cloud, seg=seg)


@pytest.fixture
def noisy_root(root, write_route):
    """Four splits' worth of routes whose frames differ pixel by pixel (resizing and masking show)."""
    for seed, (split, name, n) in enumerate(
        [("train", "a", 9), ("train", "b", 12), ("val", "c", 10), ("test", "d", 9)]
    ):
        write_route(split, name, n, hw=HW, **random_frames(seed))
    return root


def datamodule(root, cache, **kw) -> Go2DataModule:
    opts = dict(seq_len=3, input_size=SIZE, batch_size=3, num_workers=0, drop_last=False, seed=4, **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # routes too short for a K
        return Go2DataModule(root, cache=cache, **{**opts, **kw})


def batches(dm: Go2DataModule, split: str) -> list[dict]:
    return list({"train": dm.train_dataloader, "val": dm.val_dataloader, "test": dm.test_dataloader}[split]())


def assert_same_batches(raw: list[dict], packed: list[dict]) -> None:
    assert len(raw) == len(packed) > 0
    for a, b in zip(raw, packed):
        assert a.keys() == b.keys()
        assert a["meta"] == b["meta"]
        for key in a.keys() - {"meta"}:
            assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, equal_nan=True, msg=key)


def shard_files(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*.npy"))}


# ---------------------------------------------------------------------------------------------
# packed == raw
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["paper", "authors"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_packed_batches_equal_raw_batches(noisy_root, k, variant, capsys):
    opts = dict(seq_len=k, **variant_options(variant))
    raw, packed = datamodule(noisy_root, "none", **opts), datamodule(noisy_root, "packed", **opts)
    for split in layout.SPLITS:
        assert_same_batches(batches(raw, split), batches(packed, split))
        assert isinstance(packed.dataset(split), PackedWindowDataset)
        assert type(raw.dataset(split)) is WindowDataset
    points = torch.cat([b["points"] for b in batches(raw, "train")])
    if variant == "paper":
        assert points.isnan().any()  # invalid points stay NaN: the masking is part of what is compared
    else:
        assert not points.isnan().any() and (points == 39.99999).any()  # the authors' nan_to_num
    err = capsys.readouterr().err
    assert "packed cache" in err and "missing; packing 2 route(s), 21 frames at 8x12" in err


def test_packed_equals_raw_on_the_synthetic_set_with_workers(synthetic_root, tmp_path):
    # real renders (sky = invalid points), packing through DataLoader workers, loading with workers
    opts = dict(seq_len=3, input_size=(24, 40), batch_size=4, seed=1, cache_dir=tmp_path)
    raw = Go2DataModule(synthetic_root, cache="none", num_workers=0, **opts)
    packed = Go2DataModule(synthetic_root, cache="packed", num_workers=2, **opts)
    rng = torch.get_rng_state()
    packed.setup("fit")  # packs through 2 loader workers
    # the global RNG is left alone: a run that packs first draws the same dropout as one that finds the cache
    assert torch.equal(torch.get_rng_state(), rng)
    assert_same_batches(batches(raw, "train"), batches(packed, "train"))
    (cache,) = (tmp_path / "packed").iterdir()  # cache_dir holds it (other tests pack into the dataset's own)
    assert cache.name.startswith("24x40-") and (cache / "manifest.json").is_file()


def test_float16_cache_error_is_within_half_precision(noisy_root):
    raw = batches(datamodule(noisy_root, "none", seq_len=1), "val")
    half = datamodule(noisy_root, "packed", seq_len=1, cache_dtype="float16")
    got = batches(half, "val")
    for a, b in zip(raw, got):
        assert b["points"].dtype == torch.float32
        for key in ("rgb", "seg", "waypoints", "control"):
            assert torch.equal(a[key], b[key])
        for key, bound in (("points", 2.0**-11), ("depth", 2.0**-11)):
            assert torch.equal(a[key].isnan(), b[key].isnan())
            ok = ~a[key].isnan()
            rel = (a[key][ok] - b[key][ok]).abs() / a[key][ok].abs().clamp_min(2.0**-14)
            assert 0 < rel.max() <= bound, key  # round to nearest: half an ulp, 2^-11 of the value
    folder = pack_dir(noisy_root, half.preprocessing())
    assert folder.name.startswith("8x12-nan-f16-")
    assert Preprocessing(SIZE, float_dtype="float16").frame_bytes() == 8 * 12 * (3 + 1 + 2 * 2 + 2)


# ---------------------------------------------------------------------------------------------
# incremental packing and the command line
# ---------------------------------------------------------------------------------------------


def test_pack_cli_packs_everything_once_then_only_new_routes(noisy_root, write_route, capsys):
    argv = [f"root={noisy_root}", "size=8x12", "workers=0", "seq=1,3", "progress=false"]
    argv += [f"data.{k}={v}" for k, v in SMALL.items()]
    assert cli.run("data.pack", argv) == 0
    out = capsys.readouterr()
    folder = pack_dir(noisy_root, Preprocessing(SIZE))
    assert "missing; packing 4 route(s), 40 frames at 8x12" in out.err
    assert f"{folder}: 4 routes, 40 frames" in out.out
    assert "K=1: train 15, val 7, test 6 windows (index written)" in out.out
    assert "K=3: train 11, val 5, test 4 windows (index written)" in out.out
    manifest, why = read_manifest(folder, Preprocessing(SIZE))
    assert why is None and sorted(manifest["routes"]) == ["test/d", "train/a", "train/b", "val/c"]
    assert manifest["routes"]["train/b"]["shards"]["rgb"]["shape"] == [12, 3, 8, 12]
    before = shard_files(folder)
    assert cli.run("data.pack", [*argv, "check=true"]) == 0 and "fresh" in capsys.readouterr().out

    write_route("train", "e", 9, hw=HW, **random_frames(9))
    assert cli.run("data.pack", [*argv, "check=true"]) == 1
    assert "train/e: not packed yet" in capsys.readouterr().out
    assert cli.run("data.pack", argv) == 0
    assert "1 new route(s); packing 1 route(s), 9 frames" in capsys.readouterr().err
    after = shard_files(folder)
    assert {k: after[k] for k in before} == before  # the packed routes were not touched
    assert sorted(set(after) - set(before)) == sorted(
        f"train/e/{f}.{read_manifest(folder, Preprocessing(SIZE))[0]['routes']['train/e']['signature'][:12]}.npy"
        for f in ("depth", "points", "rgb", "seg")
    )
    assert_same_batches(batches(datamodule(noisy_root, "none"), "train"), batches(datamodule(noisy_root, "packed"), "train"))  # fmt: skip


def test_pack_cli_reports_bad_routes_before_packing(noisy_root, capsys):
    layout.cloud_file(layout.split_dir(noisy_root, "val") / "c", "00004").unlink()
    argv = [f"root={noisy_root}", "size=8x12", "workers=0", "progress=false", "data.seq_gap=1"]
    assert cli.run("data.pack", argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("seqdeepipc.data.pack: error: ")
    assert "val_routes/c/camera/depth/cld_interp: cloud: missing for frames 00004" in err
    assert not (noisy_root / ".seqdeepipc_cache" / "packed").exists()
    for bad, message in (
        ([f"root={noisy_root / 'nope'}"], f"root={noisy_root / 'nope'}: dataset root not found"),
        ([f"root={noisy_root}", "size=8by12"], "size='8by12': expected a size H x W (rows x columns)"),
        ([f"root={noisy_root}", "seq=4"], "seq=[4]: each K must be one of 1, 2, 3"),
        (
            [f"root={noisy_root}", "workers=many"],
            "workers=many: Value 'many' of type 'str' could not be converted",
        ),
    ):
        assert cli.run("data.pack", bad) == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith("seqdeepipc.data.pack: error: ") and message in line, line


def test_pack_passes_the_other_arguments_to_the_training_config(noisy_root):
    cfg = pack.PackConfig(root=str(noisy_root), train=["variant=authors", "data.input_size=[16,24]"])
    options = pack.data_options(cfg)
    assert (
        options["input_size"] == [16, 24]
        and options["invalid_points"] == variant_options("authors")["invalid_points"]
    )
    options = pack.data_options(pack.PackConfig(root=str(noisy_root), size="8x12", float16=True, workers=3))
    assert {k: options[k] for k in ("input_size", "cache_dtype", "cache", "num_workers", "root")} == {
        "input_size": [8, 12], "cache_dtype": "float16", "cache": "packed", "num_workers": 3, "root": str(noisy_root),
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# stale caches are never used silently
# ---------------------------------------------------------------------------------------------


def rewrite_rgb(root: Path, split: str, route: str, stem: str) -> None:
    path = layout.rgb_file(layout.split_dir(root, split) / route, stem)
    import cv2

    assert cv2.imwrite(str(path), np.full((*HW, 3), 7, np.uint8))
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a coarse clock must not hide it


def test_changed_raw_file_is_repacked_with_a_message_or_refused(noisy_root, capsys):
    datamodule(noisy_root, "packed").dataset("val")
    rewrite_rgb(noisy_root, "val", "c", "00003")
    with pytest.raises(CacheError, match=r"val/c: raw files changed since it was packed.*cache_build=false"):
        datamodule(noisy_root, "packed", cache_build=False).dataset("val")
    capsys.readouterr()
    packed = datamodule(noisy_root, "packed")
    got = batches(packed, "val")
    assert "val/c: raw files changed since it was packed" in capsys.readouterr().err
    assert_same_batches(batches(datamodule(noisy_root, "none"), "val"), got)
    assert (got[0]["rgb"][0, -1] == 7).all()  # window 0's current frame is 00003: the new pixels


def test_another_preprocessing_is_never_used(noisy_root, capsys):
    paper = datamodule(noisy_root, "packed")
    paper.dataset("test")
    authors = datamodule(noisy_root, "packed", **variant_options("authors"))
    other_size = datamodule(noisy_root, "packed", input_size=(4, 6))
    folders = {pack_dir(noisy_root, dm.preprocessing()) for dm in (paper, authors, other_size)}
    assert len(folders) == 3  # keyed by every option: switching variants or sizes repacks nothing
    for dm in (authors, other_size):
        with pytest.raises(CacheError, match="no packed cache yet"):
            dm.__class__(**{**dict(dm.hparams), "cache_build": False}).dataset("test")

    # a cache folder whose manifest says it holds another preprocessing (copied, renamed, edited)
    folder = pack_dir(noisy_root, paper.preprocessing())
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["preprocessing"]["depth_range_m"] = 39.99999
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CacheError, match=r"packed with another preprocessing: depth_range_m 39.99999 \(wanted 40.0\)"):  # fmt: skip
        datamodule(noisy_root, "packed", cache_build=False).dataset("test")
    capsys.readouterr()
    got = batches(datamodule(noisy_root, "packed"), "test")
    assert (
        "another preprocessing: depth_range_m 39.99999 (wanted 40.0); rebuilding it"
        in capsys.readouterr().err
    )
    assert_same_batches(batches(datamodule(noisy_root, "none"), "test"), got)


def test_truncated_shard_is_detected(noisy_root, capsys):
    dm = datamodule(noisy_root, "packed")
    dm.dataset("train")
    folder = pack_dir(noisy_root, dm.preprocessing())
    entry = read_manifest(folder, dm.preprocessing())[0]["routes"]["train/b"]
    shard = folder / entry["shards"]["points"]["file"]
    full = shard.stat().st_size
    with open(shard, "r+b") as f:
        f.truncate(full - 100)
    with pytest.raises(
        CacheError, match=rf"points\.\w+\.npy: {full - 100} bytes, expected {full} \(truncated"
    ):
        datamodule(noisy_root, "packed", cache_build=False).dataset("train")
    with pytest.raises(CacheError, match="truncated or replaced while in use"):
        open_shard(folder, entry["shards"]["points"])  # a reader that mapped it before checks too
    capsys.readouterr()
    got = batches(datamodule(noisy_root, "packed"), "train")
    assert "train/b:" in capsys.readouterr().err and shard.stat().st_size == full
    assert_same_batches(batches(datamodule(noisy_root, "none"), "train"), got)


def test_killed_while_packing_keeps_the_routes_packed_before(noisy_root, monkeypatch, capsys):
    real = pack.read_frame

    def dies_on_route_b(route_dir, stem, *args):
        if route_dir.name == "b" and stem == "00005":
            raise KeyboardInterrupt  # as a Ctrl-C (or a kill between two writes) would stop it
        return real(route_dir, stem, *args)

    monkeypatch.setattr(pack, "read_frame", dies_on_route_b)
    with pytest.raises(KeyboardInterrupt):
        datamodule(noisy_root, "packed").dataset("train")
    folder = pack_dir(noisy_root, Preprocessing(SIZE))
    assert sorted(read_manifest(folder, Preprocessing(SIZE))[0]["routes"]) == ["train/a"]
    assert not list(folder.rglob("*.tmp"))  # the half-written shards were removed
    stray = folder / "train" / "b" / "rgb.0123.npy.999.tmp"  # what a SIGKILL leaves behind
    stray.write_bytes(b"partial")
    monkeypatch.setattr(pack, "read_frame", real)
    capsys.readouterr()
    got = batches(datamodule(noisy_root, "packed"), "train")
    assert "1 new route(s); packing 1 route(s), 12 frames" in capsys.readouterr().err
    assert not stray.exists()
    assert_same_batches(batches(datamodule(noisy_root, "none"), "train"), got)


def test_disk_full_while_packing_is_a_clear_error_and_the_raw_data_is_untouched(noisy_root, monkeypatch):
    def snapshot() -> dict[str, tuple[bytes, int]]:
        files = [p for p in noisy_root.rglob("*") if p.is_file() and ".seqdeepipc_cache" not in p.parts]
        return {str(p): (p.read_bytes(), p.stat().st_mtime_ns) for p in files}

    before = snapshot()
    folder = pack_dir(noisy_root, Preprocessing(SIZE))
    written = {"bytes": 0}
    real_write = os.write

    def write(fd, data):
        target = os.readlink(f"/proc/self/fd/{fd}")
        if target.startswith(str(folder)):
            written["bytes"] += len(data)
            if written["bytes"] > 20_000:  # route a (9 frames of 1536 B + manifest) fits, b does not
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", write)
    with pytest.raises(pack.PackError, match="disk full while packing") as caught:
        datamodule(noisy_root, "packed").dataset("train")
    monkeypatch.setattr(os, "write", real_write)
    message = str(caught.value)
    assert f"the raw data under {noisy_root} is untouched" in message
    assert "the cache needs about 0.0 MB more for 12 frames" in message and "data.cache=none" in message
    assert snapshot() == before
    assert not list(folder.rglob("*.tmp"))
    assert sorted(read_manifest(folder, Preprocessing(SIZE))[0]["routes"]) == ["train/a"]


# ---------------------------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------------------------


def test_loader_options(noisy_root):
    dm = datamodule(noisy_root, "none", num_workers=2)
    loader = dm.val_dataloader()
    assert loader.persistent_workers and not loader.pin_memory  # no trainer on CUDA: not pinned
    assert not datamodule(noisy_root, "none", num_workers=2, persistent_workers=False).val_dataloader().persistent_workers  # fmt: skip
    assert not datamodule(noisy_root, "none", num_workers=0).val_dataloader().persistent_workers
    assert datamodule(noisy_root, "none", pin_memory=True).use_pin_memory() is True
    assert datamodule(noisy_root, "none", pin_memory=None).use_pin_memory() is False
    with pytest.raises(ValueError, match=r"data.cache must be one of \('packed', 'none'\), got 'raw'"):
        datamodule(noisy_root, "raw")
    with pytest.raises(ValueError, match="data.cache_dtype must be one of"):
        datamodule(noisy_root, "packed", cache_dtype="int8")


def test_config_keys(tmp_path):
    for name in ("go2", "synthetic"):
        conf = yaml.safe_load((CONF_DIR / "data" / f"{name}.yaml").read_text())
        assert conf["cache"] == "packed" and conf["cache_build"] is True and conf["cache_dtype"] == "float32"
        assert conf["pin_memory"] is None and conf["persistent_workers"] is True and conf["cache_dir"] is None


class Squares(torch.utils.data.Dataset):
    def __len__(self):
        return 11

    def __getitem__(self, i):
        if i == 7:
            raise ValueError("window 7: broken on purpose")
        return torch.tensor([i * i])


def test_threaded_loader_keeps_the_order_and_raises_the_workers_errors():
    from seqdeepipc.data.packed import ThreadedDataLoader

    kw = dict(batch_size=3, sampler=[0, 5, 2, 9, 4, 3, 10], collate_fn=torch.cat)
    threaded = ThreadedDataLoader(Squares(), num_workers=2, prefetch_factor=1, **kw)
    assert len(threaded) == 3
    assert [b.tolist() for b in threaded] == [[0, 25, 4], [81, 16, 9], [100]]
    assert [b.tolist() for b in threaded] == [
        b.tolist() for b in torch.utils.data.DataLoader(Squares(), **kw)
    ]
    first = next(iter(threaded))  # an abandoned epoch leaves no thread behind that blocks the next
    assert first.tolist() == [0, 25, 4] and [b.tolist() for b in threaded][0] == [0, 25, 4]
    broken = ThreadedDataLoader(Squares(), num_workers=2, batch_size=4, collate_fn=torch.cat)
    with pytest.raises(ValueError, match="window 7: broken on purpose"):
        list(broken)


def test_packed_loaders_read_with_threads(noisy_root):
    from seqdeepipc.data.packed import ThreadedDataLoader

    loader = datamodule(noisy_root, "packed", num_workers=2).train_dataloader()
    assert type(loader) is ThreadedDataLoader and loader.num_workers == 2 and not loader.persistent_workers
    assert (
        type(datamodule(noisy_root, "none", num_workers=2).train_dataloader()) is torch.utils.data.DataLoader
    )
    assert_same_batches(batches(datamodule(noisy_root, "none"), "train"), list(loader))


def test_loader_threads_map_a_route_once(noisy_root, monkeypatch):
    # np.load parses each shard header with ast, which CPython 3.11 cannot do on two threads at once
    from seqdeepipc.data import packed

    dataset = datamodule(noisy_root, "packed", num_workers=2).dataset("train")
    calls, inside, overlapped = [], [0], [False]

    def slow_open(folder, shard):
        inside[0] += 1
        overlapped[0] |= inside[0] > 1
        time.sleep(0.05)  # long enough for the other threads to arrive
        calls.append(shard["file"])
        inside[0] -= 1
        return open_shard(folder, shard)

    monkeypatch.setattr(packed, "open_shard", slow_open)
    with ThreadPoolExecutor(4) as pool:
        maps = list(pool.map(lambda _: dataset._shards(0), range(4)))
    assert len(calls) == len(set(calls)) == len(packed.FIELDS) and not overlapped[0]
    assert all(m is maps[0] for m in maps)
    pickled = pickle.loads(pickle.dumps(dataset))  # a worker process's copy maps its own shards
    assert pickled._maps == {} and pickled._shards(0).keys() == maps[0].keys()

"""The one LightningDataModule for every net: route-level splits of a Go2 dataset root.

Constructor arguments are flat (Hydra instantiates it from YAML). Splits are the folders
``train_routes``, ``val_routes``, ``test_routes``; never by frame. Training order is a function of
``seed`` and the epoch alone (a seeded sampler Lightning advances with ``set_epoch``); validation and
test run in frame order.

``cache="packed"`` (the default) reads frames from the memory-mapped packed cache
(:mod:`seqdeepipc.data.packed`), packing what is missing or stale on first use; ``cache="none"``
decodes the raw files for every window. Both give identical batches.
"""

from __future__ import annotations

import hashlib
import json
import random
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from seqdeepipc.data import layout
from seqdeepipc.data.clips import ClipBatchSampler, EpochShuffleSampler, collate_clips, window_clips
from seqdeepipc.data.pack import ensure_packed, route_folders
from seqdeepipc.data.packed import (
    FLOAT_DTYPES,
    CacheStatus,
    PackedWindowDataset,
    Preprocessing,
    ThreadedDataLoader,
    inspect_cache,
    pack_dir,
)
from seqdeepipc.data.windows import DEPTH_RANGE_M, WindowDataset, WindowParams, collate, resolve_frame_rate
from seqdeepipc.errors import InputError
from seqdeepipc.navigation import geo

CACHE_MODES = ("packed", "none")


def seed_worker(worker_id: int) -> None:
    """Seed numpy and random in a loader worker from torch's per-worker seed.

    That seed comes from the loader's seeded generator, so workers are reproducible.
    """
    import cv2

    cv2.setNumThreads(0)  # one process per worker already; cv2's own pool only contends
    s = torch.initial_seed() % 2**32
    np.random.seed(s)  # noqa: NPY002 (seeds the legacy global state third-party code may use)
    random.seed(s)


def authors_drop_last(n_samples: int, batch_size: int) -> bool:
    """The authors' drop_last: only a last batch of one sample (docs/authors_code.md#training-loop)."""
    return n_samples % batch_size == 1


class Go2DataModule(L.LightningDataModule):
    """Train/val/test windows of a Go2 dataset root (the docs/batch.md schema)."""

    def __init__(
        self,
        root: str | Path,
        seq_len: int = 3,
        seq_gap: int = 3,
        wp_gap: int = 5,
        n_waypoints: int = 5,
        bearing_gap: int = 5,
        input_size: tuple[int, int] | list[int] = (128, 256),
        batch_size: int = 5,
        num_workers: int = 0,
        pin_memory: bool | None = None,
        persistent_workers: bool = True,
        control_dim: int = 3,
        rp_close: float = geo.GO2_RP_CLOSE_M,
        tau1: float = geo.GO2_TAU1_M,
        tau2: float = geo.GO2_TAU2_M,
        command_priority: Literal["left_first", "right_first"] = "left_first",
        invalid_points: Literal["nan", "authors"] = "nan",
        speed_unit: Literal["mps", "authors_kmh_x25"] = "mps",
        geo_constants: Literal["wgs84", "authors"] = "wgs84",
        frame_rate_hz: float | None = None,
        drop_last: Literal["authors"] | bool = "authors",
        seed: int = 0,
        limit_routes: int | None = None,
        depth_range_m: float = DEPTH_RANGE_M,
        bearing_hold: bool = True,
        rp_track_from: Literal["route_start", "first_window"] = "route_start",
        cache: Literal["packed", "none"] = "packed",
        cache_build: bool = True,
        cache_dtype: Literal["float32", "float16"] = "float32",
        cache_dir: str | Path | None = None,
        clip_windows: int = 1,
        test_batch_size: int | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()  # stored in checkpoints with the dataset fingerprint
        if drop_last != "authors" and not isinstance(drop_last, bool):
            raise InputError(f"drop_last must be 'authors', True or False, got {drop_last!r}")
        if cache not in CACHE_MODES:
            raise InputError(f"data.cache must be one of {CACHE_MODES}, got {cache!r}")
        if cache_dtype not in FLOAT_DTYPES:
            raise InputError(f"data.cache_dtype must be one of {FLOAT_DTYPES}, got {cache_dtype!r}")
        if batch_size < 1:
            raise InputError(f"batch_size must be >= 1, got {batch_size!r}")
        if test_batch_size is not None and (isinstance(test_batch_size, bool) or int(test_batch_size) < 1):
            raise InputError(f"data.test_batch_size must be an integer >= 1 or null, got {test_batch_size!r}")
        if isinstance(clip_windows, bool) or not isinstance(clip_windows, int) or clip_windows < 1:
            raise InputError(f"data.clip_windows must be an integer >= 1, got {clip_windows!r}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"{self.root}: dataset root not found (expected {{train,val,test}}_routes/)"
            )
        self.frame_rate_hz = resolve_frame_rate(self.root, frame_rate_hz)
        self.params = WindowParams(
            seq_len=int(seq_len),
            seq_gap=int(seq_gap),
            wp_gap=int(wp_gap),
            n_waypoints=int(n_waypoints),
            bearing_gap=int(bearing_gap),
            rp_close=float(rp_close),
            tau1=float(tau1),
            tau2=float(tau2),
            command_priority=command_priority,
            speed_unit=speed_unit,
            geo_constants=geo_constants,
            frame_rate_hz=self.frame_rate_hz,
            bearing_hold=bool(bearing_hold),
            rp_track_from=rp_track_from,
        )
        self.input_size = tuple(int(v) for v in input_size)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.pin_memory = None if pin_memory is None else bool(pin_memory)
        self.persistent_workers = bool(persistent_workers)
        self.control_dim = int(control_dim)
        self.invalid_points = invalid_points
        self.depth_range_m = float(depth_range_m)
        self.drop_last = drop_last
        self.seed = int(seed)
        self.limit_routes = limit_routes
        self.cache = cache
        self.cache_build = bool(cache_build)
        self.cache_dtype = cache_dtype
        self.cache_dir = cache_dir
        self.clip_windows = int(clip_windows)
        self.test_batch_size = self.batch_size if test_batch_size is None else int(test_batch_size)
        self.datasets: dict[str, WindowDataset] = {}

    # -- splits ---------------------------------------------------------------------------------

    def route_names(self, split: str) -> list[str]:
        names = layout.route_names(self.root, split)
        return names if self.limit_routes is None else names[: int(self.limit_routes)]

    def preprocessing(self) -> Preprocessing:
        """The per-frame options the packed cache is keyed by."""
        return Preprocessing(self.input_size, self.invalid_points, self.depth_range_m, self.cache_dtype)

    def cache_status(self, splits: tuple[str, ...] = layout.SPLITS) -> CacheStatus:
        """The packed cache's state for the routes of ``splits`` (nothing is written)."""
        prep = self.preprocessing()
        routes = route_folders(self.root, {s: self.route_names(s) for s in splits})
        return inspect_cache(pack_dir(self.root, prep, self.cache_dir), prep, routes)

    def dataset(self, split: str) -> WindowDataset:
        """The split's dataset, built (its index cached, its frames packed) on first use."""
        if split not in self.datasets:
            ds = WindowDataset(
                self.root,
                split,
                self.params,
                input_size=self.input_size,
                control_dim=self.control_dim,
                invalid_points=self.invalid_points,
                depth_range_m=self.depth_range_m,
                route_names=self.route_names(split),
                cache=True,
                cache_dir=self.cache_dir,
            )
            if self.cache == "packed":
                prep = self.preprocessing()
                ensure_packed(
                    self.root,
                    {split: ds.index.routes},
                    prep,
                    self.cache_dir,
                    workers=self.num_workers,
                    build=self.cache_build,
                    progress=None,  # a bar on a terminal, none in log files
                )
                ds = PackedWindowDataset(ds, pack_dir(self.root, prep, self.cache_dir), self.cache_dtype)
            self.datasets[split] = ds
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in splits.get(stage, layout.SPLITS) if stage else layout.SPLITS:
            self.dataset(split)

    # -- loaders --------------------------------------------------------------------------------

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        ds = self.dataset(split)
        drop = False
        if shuffle:
            drop = (
                authors_drop_last(len(ds), self.batch_size) if self.drop_last == "authors" else self.drop_last
            )
        # the packed cache is read by threads (a copy from a memory map releases the GIL)
        loader_class = ThreadedDataLoader if isinstance(ds, PackedWindowDataset) else DataLoader
        common = dict(
            num_workers=self.num_workers,
            pin_memory=self.use_pin_memory(),
            worker_init_fn=seed_worker,
            generator=torch.Generator().manual_seed(self.seed),
            persistent_workers=self.persistent_workers
            and self.num_workers > 0
            and loader_class is DataLoader,
        )
        if self.clip_windows > 1:
            self._check_single_process()
        if self.clip_windows > 1 and split in ("train", "val"):
            clips = window_clips(ds.index.route, ds.index.start, self.params.seq_gap, self.clip_windows)
            sampler = ClipBatchSampler(
                clips, self.batch_size, self.seed, drop_last=bool(drop), shuffle=shuffle
            )
            return loader_class(ds, batch_sampler=sampler, collate_fn=collate_clips, **common)
        return loader_class(
            ds,
            batch_size=self.test_batch_size if split == "test" else self.batch_size,
            sampler=EpochShuffleSampler(len(ds), self.seed) if shuffle else None,
            shuffle=False,
            drop_last=bool(drop),
            # the test keeps frame order (the stepped controller, the per-frame CSV); with clips on, its
            # consecutive windows still share frames, each encoded once
            collate_fn=collate_clips if self.clip_windows > 1 else collate,
            **common,
        )

    def _check_single_process(self) -> None:
        trainer = self.trainer
        if trainer is not None and trainer.world_size > 1:
            raise InputError(
                f"data.clip_windows={self.clip_windows} runs in one process only (its batch sampler does not "
                f"shard across the {trainer.world_size} ranks): set data.clip_windows=1 for multi-GPU training"
            )

    def use_pin_memory(self) -> bool:
        """``pin_memory`` as given, else (None) whether the attached trainer runs on CUDA."""
        if self.pin_memory is not None:
            return self.pin_memory
        from lightning.pytorch.accelerators import CUDAAccelerator

        accelerator = getattr(self.trainer, "accelerator", None)
        return isinstance(accelerator, CUDAAccelerator) and torch.cuda.is_available()

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    # -- description ----------------------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        """Statistics of every split (routes, frames, windows, skipped routes) and the settings."""
        out: dict[str, Any] = {
            "root": str(self.root),
            "fingerprint": self.fingerprint(),
            "frame_rate_hz": self.frame_rate_hz,
            "params": {**self.params.__dict__},
            "input_size": list(self.input_size),
            "batch_size": self.batch_size,
            "control_dim": self.control_dim,
            "invalid_points": self.invalid_points,
            "cache": self.cache,
            "clip_windows": self.clip_windows,
            "splits": {},
        }
        for split in layout.SPLITS:
            ds = self.dataset(split)
            ix = ds.index
            per_route = ix.per_route()
            out["splits"][split] = {
                "routes": len(ix.routes),
                "frames": int(sum(len(s) for s in ix.stems)),
                "windows": len(ds),
                "windows_per_route": per_route,
                "skipped_routes": [{"route": n, "frames": f} for n, f in ix.skipped],
                "commands": {c: int((ix.command == v).sum()) for v, c in enumerate(geo.COMMAND_NAMES)},
            }
        return out

    def fingerprint(self) -> str:
        """Short hash of dataset.yml and the split route names (stored in checkpoints)."""
        h = hashlib.sha256()
        meta = self.root / layout.METADATA_FILE
        h.update(meta.read_bytes() if meta.is_file() else b"no dataset.yml")
        names = {split: self.route_names(split) for split in layout.SPLITS}
        h.update(json.dumps(names, sort_keys=True).encode())
        return h.hexdigest()[:12]

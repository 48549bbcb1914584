"""The packed training cache: its format, its freshness check and the memory-mapped reader.

``python -m seqdeepipc.data.pack`` (the writer, :mod:`seqdeepipc.data.pack`) runs the loader's
per-frame preprocessing (:func:`seqdeepipc.data.windows.read_frame`) once per frame and stores the
result at the training size, one folder per preprocessing::

    <cache root>/packed/<H>x<W>-<invalid_points>-<f32|f16>-<digest>/
        manifest.json                       # format, version, preprocessing, one entry per route
        <split>/<route>/rgb.<token>.npy     # F x 3 x H x W uint8 (RGB)
        <split>/<route>/points.<token>.npy  # F x 2 x H x W float32 (or float16)
        <split>/<route>/depth.<token>.npy   # F x 1 x H x W float32 (or float16)
        <split>/<route>/seg.<token>.npy     # F x H x W uint8 class ids (trainId + 1, 255 -> 0)

F is every frame of the route (the cache does not depend on K or the window sampling); the window
index stays the JSON index of :mod:`seqdeepipc.data.windows`, written beside ``packed/``.

Why plain ``.npy`` shards and a JSON manifest: a shard is a fixed header plus the raw array, so a
local read is a memory map (no decoding, no decompression) and a remote reader can fetch any frame of
any shard from object storage with one HTTP range request; shards are per route, so adding routes
packs only those; nothing beyond numpy is needed to read it.

A route's entry is valid while its raw files keep their names, sizes and mtimes (:func:`raw_signature`):
checking that costs one ``stat`` per file, where a content hash would re-read the whole dataset (11 MB
a frame for the real recordings) at every start. Every tool that rewrites a file updates its mtime.
Shard names carry the route's signature, so the manifest switch is the commit of a repack; a shard
whose size differs from the manifest's (a copy cut short) is reported as truncated.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, get_worker_info
from torch.utils.data._utils.pin_memory import pin_memory

from seqdeepipc.data import layout
from seqdeepipc.data.windows import CACHE_DIR_NAME, DEPTH_RANGE_M, INVALID_POINTS, WindowDataset
from seqdeepipc.errors import InputError

FORMAT = "seqdeepipc-packed"
FORMAT_VERSION = 1
# Bump when read_frame's output changes for the same options: every older cache then reads as stale.
PREPROCESS_VERSION = 1
MANIFEST = "manifest.json"
FLOAT_DTYPES = ("float32", "float16")
FIELDS = ("rgb", "points", "depth", "seg")
NO_CACHE = "no packed cache yet"
NOT_PACKED = "not packed yet"


class CacheError(RuntimeError):
    """A packed cache that cannot be used as it is (stale, truncated, from another preprocessing)."""


@dataclass(frozen=True)
class Preprocessing:
    """Every option the packed frames depend on (K and the window sampling are not among them)."""

    input_size: tuple[int, int]
    invalid_points: str = "nan"
    depth_range_m: float = DEPTH_RANGE_M
    float_dtype: str = "float32"
    version: int = PREPROCESS_VERSION

    def __post_init__(self) -> None:
        h, w = (int(v) for v in self.input_size)
        if h < 1 or w < 1:
            raise InputError(f"input_size must be (H, W) with positive sizes, got {self.input_size!r}")
        object.__setattr__(self, "input_size", (h, w))
        object.__setattr__(self, "depth_range_m", float(self.depth_range_m))
        if self.invalid_points not in INVALID_POINTS:
            raise InputError(f"invalid_points must be one of {INVALID_POINTS}, got {self.invalid_points!r}")
        if self.float_dtype not in FLOAT_DTYPES:
            raise InputError(f"cache_dtype must be one of {FLOAT_DTYPES}, got {self.float_dtype!r}")

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "input_size": list(self.input_size)}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:10]

    def folder_name(self) -> str:
        h, w = self.input_size
        short = {"float32": "f32", "float16": "f16"}[self.float_dtype]
        return f"{h}x{w}-{self.invalid_points}-{short}-{self.digest()}"

    def shapes(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """Per-frame shape and dtype of each field."""
        h, w = self.input_size
        f = self.float_dtype
        return {
            "rgb": ((3, h, w), "uint8"),
            "points": ((2, h, w), f),
            "depth": ((1, h, w), f),
            "seg": ((h, w), "uint8"),
        }

    def frame_bytes(self) -> int:
        return sum(int(np.prod(s)) * np.dtype(d).itemsize for s, d in self.shapes().values())


def cache_root(root: str | Path, cache_dir: str | Path | None = None) -> Path:
    """The folder of a dataset's caches: ``cache_dir``, else ``<root>/.seqdeepipc_cache``."""
    return Path(cache_dir) if cache_dir is not None else Path(root) / CACHE_DIR_NAME


def pack_dir(root: str | Path, prep: Preprocessing, cache_dir: str | Path | None = None) -> Path:
    return cache_root(root, cache_dir) / "packed" / prep.folder_name()


def route_key(split: str, name: str) -> str:
    return f"{split}/{name}"


# ---------------------------------------------------------------------------------------------
# the .npy header of a shard
# ---------------------------------------------------------------------------------------------


def npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    """The ``.npy`` (version 1.0) header numpy writes for a C-order array of ``shape`` and ``dtype``."""
    buf = io.BytesIO()
    d = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buf, d)
    return buf.getvalue()


def shard_bytes(shape: tuple[int, ...], dtype: str) -> int:
    """Size of a complete shard file: header + data."""
    return len(npy_header(shape, dtype)) + int(np.prod(shape)) * np.dtype(dtype).itemsize


# ---------------------------------------------------------------------------------------------
# raw-file fingerprint
# ---------------------------------------------------------------------------------------------


def raw_signature(route_dir: Path) -> tuple[str, list[str]]:
    """(signature, stems) of a route: its frame list and the name, size and mtime_ns of every rgb,
    cloud and seg file the frames read (a missing file counts too)."""
    stems = layout.frame_stems(route_dir)
    h = hashlib.sha256()
    h.update(json.dumps(stems).encode())
    for path_of in (layout.rgb_file, layout.cloud_file, layout.seg_file):
        folder = path_of(route_dir, "x").parent
        stats: dict[str, tuple[int, int]] = {}
        try:
            with os.scandir(folder) as entries:
                for e in entries:
                    st = e.stat()
                    stats[e.name] = (st.st_size, st.st_mtime_ns)
        except OSError:
            pass
        for stem in stems:
            name = path_of(route_dir, stem).name
            size, mtime = stats.get(name, (-1, -1))
            h.update(f"{folder.name}/{name}\0{size}\0{mtime}\n".encode())
    return h.hexdigest(), stems


# ---------------------------------------------------------------------------------------------
# the manifest and the freshness check
# ---------------------------------------------------------------------------------------------


def new_manifest(prep: Preprocessing) -> dict[str, Any]:
    return {"format": FORMAT, "version": FORMAT_VERSION, "preprocessing": prep.to_json(), "routes": {}}


def read_manifest(folder: Path, prep: Preprocessing) -> tuple[dict[str, Any] | None, str | None]:
    """(manifest, None) when it is usable for ``prep``; (None, reason) otherwise (missing included)."""
    path = folder / MANIFEST
    if not path.is_file():
        return None, NO_CACHE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        return None, f"{path}: unreadable ({e.__class__.__name__}: {e})"
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        return None, f"{path}: not a {FORMAT} manifest"
    if data.get("version") != FORMAT_VERSION:
        return None, f"{path}: format version {data.get('version')!r}, this seqdeepipc reads {FORMAT_VERSION}"
    stored, wanted = data.get("preprocessing"), prep.to_json()
    if stored != wanted:
        if not isinstance(stored, dict):
            return None, f"{path}: field preprocessing missing; expected the options it was packed with"
        diffs = [f"{k} {stored.get(k)!r} (wanted {v!r})" for k, v in wanted.items() if stored.get(k) != v]
        return None, f"{path}: packed with another preprocessing: {', '.join(diffs)}"
    if not isinstance(data.get("routes"), dict):
        return None, f"{path}: field routes missing; expected a mapping of split/route entries"
    return data, None


def route_entry_problem(
    folder: Path, entry: Any, signature: str, stems: list[str], prep: Preprocessing
) -> str | None:
    """Why a route's manifest entry cannot be read as it is (None: it can)."""
    if entry is None:
        return NOT_PACKED
    try:
        if entry["signature"] != signature or entry["stems"] != stems:
            return "raw files changed since it was packed (names, sizes or mtimes differ)"
        for name, (shape, dtype) in prep.shapes().items():
            shard = entry["shards"][name]
            want_shape = [len(stems), *shape]
            if list(shard["shape"]) != want_shape or shard["dtype"] != dtype:
                return f"{name}: shard is {shard['dtype']} {shard['shape']}, expected {dtype} {want_shape}"
            path = folder / shard["file"]
            try:
                size = path.stat().st_size
            except OSError:
                return f"{path}: shard missing"
            expected = shard_bytes(tuple(want_shape), dtype)
            if size != expected:
                return (
                    f"{path}: {size} bytes, expected {expected} (truncated: killed while packing or copying?)"
                )
    except (KeyError, TypeError) as e:
        return f"manifest entry malformed ({e.__class__.__name__}: {e})"
    return None


@dataclass
class CacheStatus:
    """What a packed cache holds for a set of routes: the reasons a route (or all) must be packed."""

    folder: Path
    manifest: dict[str, Any] | None
    whole: str | None = None  # the whole cache is unusable (missing, other preprocessing, unreadable)
    stale: dict[str, str] = field(default_factory=dict)  # route key -> reason
    signatures: dict[str, tuple[str, list[str]]] = field(default_factory=dict)

    @property
    def fresh(self) -> bool:
        return self.whole is None and not self.stale

    def describe(self) -> str:
        if self.whole is not None:
            return self.whole
        shown = [f"{k}: {why}" for k, why in list(self.stale.items())[:5]]
        more = f"; ... ({len(self.stale)} routes in all)" if len(self.stale) > 5 else ""
        return "; ".join(shown) + more


def inspect_cache(folder: Path, prep: Preprocessing, routes: dict[str, Path]) -> CacheStatus:
    """Check the cache in ``folder`` against ``routes`` (route key -> raw route folder)."""
    signatures = {key: raw_signature(d) for key, d in routes.items()}
    manifest, why = read_manifest(folder, prep)
    if manifest is None:
        return CacheStatus(folder, None, why, dict.fromkeys(routes, why or ""), signatures)
    stale = {}
    for key, (sig, stems) in signatures.items():
        problem = route_entry_problem(folder, manifest["routes"].get(key), sig, stems, prep)
        if problem is not None:
            stale[key] = problem
    return CacheStatus(folder, manifest, None, stale, signatures)


def open_shard(folder: Path, shard: dict[str, Any]) -> np.ndarray:
    """A shard as a read-only memory map, its size, shape and dtype checked against the manifest."""
    path = folder / shard["file"]
    shape, dtype = tuple(shard["shape"]), shard["dtype"]
    expected = shard_bytes(shape, dtype)
    size = path.stat().st_size if path.is_file() else None
    if size != expected:
        raise CacheError(
            f"{path}: {'missing' if size is None else f'{size} bytes'}, expected {expected} "
            "(truncated or replaced while in use); repack with python -m seqdeepipc.data.pack"
        )
    arr = np.load(path, mmap_mode="r", allow_pickle=False)
    if arr.shape != shape or arr.dtype != np.dtype(dtype):
        raise CacheError(f"{path}: holds {arr.dtype} {arr.shape}, the manifest says {dtype} {list(shape)}")
    return arr


# ---------------------------------------------------------------------------------------------
# the reader
# ---------------------------------------------------------------------------------------------


# the batch layout of the four frame fields (K axis after the batch axis), as the raw loader gives them
_BATCH_DTYPES = {"rgb": torch.uint8, "points": torch.float32, "depth": torch.float32, "seg": torch.int64}


class StackedSamples(list):
    """Samples whose frame tensors are views into batch tensors ``stacked`` (``collate`` takes those
    as they are instead of stacking again). Still a plain list of sample dicts for any other collate."""

    def __init__(self, samples: list[dict[str, Any]], stacked: dict[str, torch.Tensor]) -> None:
        super().__init__(samples)
        self.stacked = stacked


def _batch_tensor(shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """An empty tensor, in shared memory inside a loader worker so sending it to the main process
    copies nothing (what torch's default_collate does)."""
    proto = torch.empty(0, dtype=dtype)
    if get_worker_info() is None:
        return torch.empty(shape, dtype=dtype)
    storage = proto._typed_storage()._new_shared(int(np.prod(shape)))
    return proto.new(storage).resize_(shape)


def _frame_selector(frames: list[int]) -> slice | np.ndarray:
    """A slice for evenly spaced frames (a memory-map view, read once), else an index array."""
    if len(frames) > 1:
        step = frames[1] - frames[0]
        if step > 0 and all(b - a == step for a, b in zip(frames, frames[1:])):
            return slice(frames[0], frames[-1] + 1, step)
    elif frames:
        return slice(frames[0], frames[0] + 1)
    return np.asarray(frames, dtype=np.intp)


class PackedWindowDataset(WindowDataset):
    """The windows of ``raw`` (its index, its sample assembly) with frames read from a packed cache.

    Batches equal ``raw``'s exactly (float16 caches aside). Shards are memory-mapped lazily in each
    process (a loader worker maps its own; nothing large is pickled to workers). A loader fetches a
    batch at once (``__getitems__``): each frame field is copied from the map straight into its batch
    tensor (casting uint8 labels to int64 on the way), one copy in all.
    """

    def __init__(self, raw: WindowDataset, folder: Path, float_dtype: str = "float32") -> None:
        self.__dict__.update(raw.__dict__)  # the same index and options: nothing is recomputed
        self.prep = Preprocessing(self.input_size, self.invalid_points, self.depth_range_m, float_dtype)
        self.folder = Path(folder)
        keys = {route_key(self.split, n): self._split_dir / n for n in self.index.routes}
        status = inspect_cache(self.folder, self.prep, keys)
        if not status.fresh:
            raise CacheError(
                f"{self.folder}: the packed cache is not usable for {self.split}: {status.describe()}; "
                f"pack it with python -m seqdeepipc.data.pack {self.root} (or use data.cache=none)"
            )
        manifest = status.manifest or {}
        self._entries = [manifest["routes"][route_key(self.split, n)] for n in self.index.routes]
        self._maps: dict[int, dict[str, np.ndarray]] = {}
        self._thread_state()

    def _thread_state(self) -> None:
        self._local = threading.local()  # per loader thread: the batch rows _window_frames writes to
        # One loader thread maps a route's shards: np.load parses each header with ast.literal_eval, and
        # CPython 3.11's parser is not thread-safe ("AST constructor recursion depth mismatch").
        self._open_lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_maps"] = {}  # each process maps the shards itself
        del state["_local"], state["_open_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._thread_state()

    def _shards(self, route: int) -> dict[str, np.ndarray]:
        maps = self._maps.get(route)
        if maps is None:
            with self._open_lock:
                maps = self._maps.get(route)  # another thread may have mapped it while this one waited
                if maps is None:
                    shards = self._entries[route]["shards"]
                    maps = {name: open_shard(self.folder, shards[name]) for name in FIELDS}
                    self._maps[route] = maps
        return maps

    def _window_frames(self, route: int, frames: list[int]) -> tuple[np.ndarray, ...]:
        maps = self._shards(route)
        sel = _frame_selector(frames)
        slot = getattr(self._local, "slot", None)
        if slot is not None:  # inside __getitems__: fill this sample's rows of the batch
            arrays, b = slot
            out = tuple(arrays[name][b] for name in FIELDS)
            for name, dst in zip(FIELDS, out):
                dst[...] = maps[name][sel]
            return out
        rgb, points, depth, seg = (np.array(maps[name][sel]) for name in FIELDS)
        if points.dtype != np.float32:
            points, depth = points.astype(np.float32), depth.astype(np.float32)
        return rgb, points, depth, seg.astype(np.int64)

    def __getitems__(self, indices: list[int]) -> StackedSamples:
        """The samples of one batch, their frame fields already stacked (see :class:`StackedSamples`)."""
        k = self.params.seq_len
        shapes = {name: (len(indices), k, *shape) for name, (shape, _) in self.prep.shapes().items()}
        stacked = {name: _batch_tensor(shapes[name], dtype) for name, dtype in _BATCH_DTYPES.items()}
        arrays = {name: t.numpy() for name, t in stacked.items()}
        samples = []
        try:
            for b, i in enumerate(indices):
                self._local.slot = (arrays, b)
                samples.append(self[int(i)])
        finally:
            self._local.slot = None
        return StackedSamples(samples, stacked)


# ---------------------------------------------------------------------------------------------
# the loader: worker threads
# ---------------------------------------------------------------------------------------------


class ThreadedDataLoader(DataLoader):
    """A DataLoader whose ``num_workers`` are threads of this process, for the packed cache.

    Reading a memory map is a memory copy that releases the GIL, so threads run it in parallel; worker
    processes would add a shared-memory copy per batch, and fresh shared-memory pages are what costs
    most on virtual machines (page faults). Order, batches, samplers and ``len`` are the DataLoader's;
    ``worker_init_fn`` and ``persistent_workers`` do not apply to threads.
    """

    def __iter__(self):
        if self.num_workers == 0:
            return super().__iter__()
        return _ThreadedIterator(self)


class _ThreadedIterator:
    """Batches of ``loader`` fetched by a thread pool, ``num_workers * prefetch_factor`` ahead, in order."""

    def __init__(self, loader: DataLoader) -> None:
        self.loader = loader
        self.batches = iter(loader._index_sampler)  # the loader's own batch sampler: same indices
        self.pool = ThreadPoolExecutor(loader.num_workers, thread_name_prefix="seqdeepipc-loader")
        self.ahead = loader.num_workers * (loader.prefetch_factor or 2)
        self.pending: deque = deque()

    def __iter__(self) -> _ThreadedIterator:
        return self

    def __len__(self) -> int:
        return len(self.loader)

    def _fetch(self, indices: list[int]) -> Any:
        ds = self.loader.dataset
        data = ds.__getitems__(indices) if hasattr(ds, "__getitems__") else [ds[i] for i in indices]
        return self.loader.collate_fn(data)

    def __next__(self) -> Any:
        while len(self.pending) < self.ahead:
            indices = next(self.batches, None)
            if indices is None:
                break
            self.pending.append(self.pool.submit(self._fetch, indices))
        if not self.pending:
            self.close()
            raise StopIteration
        try:
            batch = self.pending.popleft().result()
        except BaseException:
            self.close()
            raise
        if self.loader.pin_memory:
            batch = pin_memory(batch)
        return batch

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)

    def __del__(self) -> None:
        self.close()

"""Pack a dataset into the training cache: every frame read and preprocessed once (format: data.packed).

    python -m seqdeepipc.data.pack root=ROOT [size=HxW] [workers=N] [float16=true] [cache_dir=DIR]
                                   [seq=1,2,3] [check=true] [progress=false] [TRAINING OVERRIDE ...]

The preprocessing options come from the training config (every other ``key=value`` argument is one of
its overrides: ``variant=authors``, ``data.depth_range_m=30``, ``profile=quick``), so the cache holds
exactly what ``seqdeepipc.train`` with the same options reads. Routes already packed with unchanged raw
files are kept; new or changed ones are packed. The window index for each K in ``seq`` is written beside it. The data module calls
:func:`ensure_packed` itself on first use (``data.cache=packed``).

Writes are crash-safe: a shard is written under a temporary name, fsynced and renamed, and the
manifest (the commit) is replaced atomically after each route; parallel packers of one cache (sweep
jobs) take turns on a file lock and the later ones find the work done.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from omegaconf import MISSING

from seqdeepipc.config import ALLOWED_SEQ, hydra_main, parse_size
from seqdeepipc.data import layout
from seqdeepipc.data.packed import (
    FIELDS,
    MANIFEST,
    NO_CACHE,
    NOT_PACKED,
    CacheError,
    CacheStatus,
    Preprocessing,
    inspect_cache,
    new_manifest,
    npy_header,
    pack_dir,
    route_key,
    shard_bytes,
)
from seqdeepipc.data.windows import read_frame
from seqdeepipc.errors import InputError

NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class PackError(OSError):
    """Packing failed for a reason on the cache side (disk full, unwritable); the raw data is untouched."""


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# low-level writes
# ---------------------------------------------------------------------------------------------


def _write_all(fd: int, data: bytes | memoryview) -> None:
    """os.write until every byte is out (a write may be partial)."""
    view = memoryview(data).cast("B")
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every filesystem lets a folder be opened for fsync
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_file_atomic(path: Path, data: bytes) -> None:
    """``path`` holds ``data`` or its previous content, never part of it."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        _write_all(fd, data)
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    os.close(fd)
    os.replace(tmp, path)
    _fsync_dir(path.parent)


@contextlib.contextmanager
def _lock(folder: Path) -> Iterator[None]:
    """An exclusive lock on ``folder`` (a ``.lock`` file in it) while one process packs."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            _say(f"packed cache {folder}: another process is packing it; waiting")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


# ---------------------------------------------------------------------------------------------
# one route
# ---------------------------------------------------------------------------------------------


class _Frames:
    """Frames (route folder, stem) as a map-style dataset, so a DataLoader's workers preprocess them
    in order, across routes (one pool of workers for the whole pack)."""

    def __init__(self, frames: list[tuple[Path, str]], prep: Preprocessing) -> None:
        self.frames, self.prep = frames, prep

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> tuple[np.ndarray, ...]:
        p = self.prep
        route_dir, stem = self.frames[i]
        rgb, points, depth, seg = read_frame(route_dir, stem, p.input_size, p.invalid_points, p.depth_range_m)
        f = np.dtype(p.float_dtype)
        return rgb, points.astype(f, copy=False), depth.astype(f, copy=False), seg.astype(np.uint8)


def _first(batch: list[Any]) -> Any:
    return batch[0]


def preprocessed_frames(frames: list[tuple[Path, str]], prep: Preprocessing, workers: int) -> Iterator[tuple]:
    """rgb, points, depth, seg (cache dtypes) of each (route folder, stem), in order."""
    source = _Frames(frames, prep)
    if workers <= 0 or len(frames) < 2:
        yield from (source[i] for i in range(len(source)))
        return
    import torch
    from torch.utils.data import DataLoader

    # Its own generator: a loader without one draws its workers' base seed from the global torch RNG, so a
    # training run that packs its cache first would train with other dropout draws than one that finds it.
    loader = DataLoader(source, batch_size=1, num_workers=workers, collate_fn=_first, prefetch_factor=4,
                        generator=torch.Generator())  # fmt: skip
    yield from loader


def pack_route(
    folder: Path,
    split: str,
    route_dir: Path,
    signature: str,
    stems: list[str],
    prep: Preprocessing,
    frames: Iterator[tuple] | None = None,
    bar=None,
) -> dict[str, Any]:
    """Write the route's shards (temporary names, fsync, rename) and return its manifest entry.

    ``frames`` yields the route's preprocessed frames (from :func:`preprocessed_frames`; by default
    read here, serially); exactly ``len(stems)`` are taken from it.
    """
    if frames is None:
        frames = preprocessed_frames([(route_dir, s) for s in stems], prep, 0)
    out_dir = folder / split / route_dir.name
    out_dir.mkdir(parents=True, exist_ok=True)
    token = signature[:12]
    shapes = prep.shapes()
    n = len(stems)
    entry: dict[str, Any] = {"signature": signature, "stems": stems, "frames": n, "shards": {}}
    tmps, fds = {}, {}
    try:
        for name in FIELDS:
            shape, dtype = shapes[name]
            final = out_dir / f"{name}.{token}.npy"
            tmps[name] = final.with_name(f"{final.name}.{os.getpid()}.tmp")
            fds[name] = os.open(tmps[name], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            _write_all(fds[name], npy_header((n, *shape), dtype))
            entry["shards"][name] = {
                "file": final.relative_to(folder).as_posix(),
                "shape": [n, *shape],
                "dtype": dtype,
            }
        for _ in range(n):
            frame = next(frames)
            for name, arr in zip(FIELDS, frame):
                _write_all(fds[name], np.ascontiguousarray(arr).data)
            if bar is not None:
                bar.update(1)
        for name in FIELDS:
            os.fsync(fds[name])
            size = os.fstat(fds[name]).st_size
            expected = shard_bytes(tuple(entry["shards"][name]["shape"]), shapes[name][1])
            if size != expected:
                raise OSError(errno.EIO, f"wrote {size} bytes, expected {expected}", str(tmps[name]))
            os.close(fds.pop(name))
            os.replace(tmps.pop(name), folder / entry["shards"][name]["file"])
        _fsync_dir(out_dir)
    finally:
        for fd in fds.values():
            os.close(fd)
        for tmp in tmps.values():
            tmp.unlink(missing_ok=True)
    return entry


def _remove_unlisted(folder: Path, keys: set[str], manifest: dict[str, Any]) -> None:
    """Delete shards of ``keys``' route folders that the manifest no longer lists (older packs)."""
    for key in keys:
        route_dir = folder / key
        entry = manifest["routes"].get(key)
        keep = {Path(s["file"]).name for s in entry["shards"].values()} if entry else set()
        if route_dir.is_dir():
            for p in route_dir.iterdir():
                if p.is_file() and p.name not in keep and (p.suffix == ".npy" or p.name.endswith(".tmp")):
                    p.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------
# a whole cache
# ---------------------------------------------------------------------------------------------


def route_folders(root: Path, names: dict[str, list[str]]) -> dict[str, Path]:
    return {route_key(s, n): layout.split_dir(root, s) / n for s, ns in names.items() for n in ns}


def ensure_packed(
    root: str | Path,
    names: dict[str, list[str]],
    prep: Preprocessing,
    cache_dir: str | Path | None = None,
    workers: int = 0,
    build: bool = True,
    progress: bool | None = True,
) -> CacheStatus:
    """Pack what is missing or stale among the routes ``names`` (split -> route names).

    Returns the cache's status after packing (fresh). With ``build=False`` a missing or stale cache
    raises :class:`CacheError` with the reason instead. Raises :class:`PackError` when the disk fills
    up (nothing under ``root`` is written in any case).
    """
    root = Path(root)
    folder = pack_dir(root, prep, cache_dir)
    routes = route_folders(root, names)
    status = inspect_cache(folder, prep, routes)
    if status.fresh:
        return status
    if not build:
        raise CacheError(
            f"{folder}: packed cache not usable ({status.describe()}) and data.cache_build=false; "
            f"pack it with python -m seqdeepipc.data.pack {root} or set data.cache_build=true"
        )
    try:
        with _lock(folder):
            status = inspect_cache(folder, prep, routes)  # another process may have packed it meanwhile
            if not status.fresh:
                _pack(root, folder, prep, status, routes, workers, progress)
    except OSError as e:
        if isinstance(e, PackError):
            raise
        if e.errno in NO_SPACE:
            raise _no_space(root, folder, prep, inspect_cache(folder, prep, routes), e) from e
        raise PackError(
            e.errno, f"{e.filename or folder}: cannot write the packed cache ({e.strerror or e}); "
            f"the raw data under {root} is untouched; set data.cache_dir= to a writable folder "
            "or use data.cache=none"
        ) from e  # fmt: skip
    return inspect_cache(folder, prep, routes)


def _no_space(root: Path, folder: Path, prep: Preprocessing, status: CacheStatus, e: OSError) -> PackError:
    frames = sum(len(status.signatures[k][1]) for k in status.stale)
    need = frames * prep.frame_bytes() / 1e6
    try:
        free = f"{shutil.disk_usage(folder).free / 1e6:.0f} MB free"
    except OSError:
        free = "free space unknown"
    return PackError(
        e.errno,
        f"{folder}: disk full while packing ({e.strerror or e}): the cache needs about {need:.1f} MB more "
        f"for {frames} frames ({free}); the raw data under {root} is untouched and the cache keeps the routes "
        "packed before. Free space, set data.cache_dir= (pack --cache-dir) to another disk, or use "
        "data.cache=none",
    )


def _pack(
    root: Path,
    folder: Path,
    prep: Preprocessing,
    status: CacheStatus,
    routes: dict[str, Path],
    workers: int,
    progress: bool | None,
) -> None:
    frames = sum(len(status.signatures[k][1]) for k in status.stale)
    h, w = prep.input_size
    if status.whole == NO_CACHE:
        why = "missing"
    elif status.whole is not None:
        why = f"{status.whole}; rebuilding it"
    else:
        new = [k for k, reason in status.stale.items() if reason == NOT_PACKED]
        changed = CacheStatus(folder, None, stale={k: r for k, r in status.stale.items() if r != NOT_PACKED})
        why = ", ".join(
            ([f"{len(new)} new route(s)"] if new else []) + ([changed.describe()] if changed.stale else [])
        )
    _say(
        f"packed cache {folder}: {why}; packing {len(status.stale)} route(s), {frames} frames at {h}x{w} "
        f"({frames * prep.frame_bytes() / 1e6:.0f} MB)"
    )
    manifest = status.manifest if status.manifest is not None else new_manifest(prep)
    if status.manifest is None:  # whole cache unusable: its shards go
        for split in layout.SPLITS:
            shutil.rmtree(folder / split, ignore_errors=True)
    from tqdm.auto import tqdm

    todo = [(routes[key], stem) for key in status.stale for stem in status.signatures[key][1]]
    source = preprocessed_frames(todo, prep, workers)
    bar = tqdm(total=frames, unit="frame", desc="pack", disable=None if progress is None else not progress)
    with bar, contextlib.closing(source):  # closing stops the loader's workers on an error too
        for key in status.stale:
            split = key.split("/", 1)[0]
            signature, stems = status.signatures[key]
            manifest["routes"][key] = pack_route(
                folder, split, routes[key], signature, stems, prep, source, bar
            )
            write_file_atomic(folder / MANIFEST, json.dumps(manifest, indent=1).encode())
            _remove_unlisted(folder, {key}, manifest)


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------


@dataclass
class PackConfig:
    PASSTHROUGH: ClassVar[str] = "train"  # every other key=value argument: an override of the training config
    root: str = MISSING  # the dataset root, holding {train,val,test}_routes/
    size: str | None = None  # the training input size HxW; null = the training config's data.input_size
    workers: int | None = None  # reader processes; null = min(8, cores)
    float16: bool = False  # store points / depth as float16 (half the size)
    cache_dir: str | None = None  # the cache folder; null = <root>/.seqdeepipc_cache
    seq: list[int] = field(default_factory=lambda: [1, 2, 3])  # the K whose window index to write
    check: bool = False  # only report whether the cache is fresh (exit status 1 if not)
    progress: bool = True  # the progress bar
    train: list[str] = field(default_factory=list)  # overrides of the training config (variant=, data.*)


def data_options(cfg: PackConfig) -> dict[str, Any]:
    """The data module's options as the train config composes them with these arguments."""
    from omegaconf import OmegaConf

    from seqdeepipc.config import compose_train

    composed = compose_train(list(cfg.train))
    data = OmegaConf.to_container(composed.data, resolve=True)
    data.pop("_target_", None)
    data.pop("_convert_", None)
    data["root"] = str(cfg.root)
    if cfg.size is not None:
        data["input_size"] = list(parse_size(cfg.size))
    if cfg.cache_dir is not None:
        data["cache_dir"] = str(cfg.cache_dir)
    data.update(cache="packed", cache_build=True, num_workers=workers_of(cfg))
    if cfg.float16:
        data["cache_dtype"] = "float16"
    return data


def workers_of(cfg: PackConfig) -> int:
    return min(8, os.cpu_count() or 1) if cfg.workers is None else cfg.workers


def check_options(cfg: PackConfig) -> None:
    """Refuse what the command cannot take, naming the key, before anything is read."""
    if not Path(cfg.root).is_dir():
        raise InputError(f"root={cfg.root}: dataset root not found (expected {{train,val,test}}_routes/)")
    if cfg.size is not None:
        parse_size(cfg.size)
    if cfg.workers is not None and cfg.workers < 0:
        raise InputError(f"workers={cfg.workers}: must be >= 0")
    if not cfg.seq or any(k not in ALLOWED_SEQ for k in cfg.seq):
        raise InputError(f"seq={list(cfg.seq)}: each K must be one of {', '.join(map(str, ALLOWED_SEQ))}")


@hydra_main("data.pack", schema=PackConfig)
def main(cfg: PackConfig) -> int:
    import warnings

    from seqdeepipc.data.datamodule import Go2DataModule

    check_options(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # routes too short for a K: the summary counts them
        options = data_options(cfg)
        raw = Go2DataModule(**{**options, "cache": "none"})
        if cfg.check:
            status = raw.cache_status()
            print(f"{status.folder}: {'fresh' if status.fresh else 'not fresh: ' + status.describe()}")
            return 0 if status.fresh else 1
        # every route validated (all problems at once) before the first frame is read
        names = {s: raw.dataset(s).index.routes for s in layout.SPLITS}
        status = ensure_packed(
            Path(cfg.root), names, raw.preprocessing(), cfg.cache_dir, workers_of(cfg),
            progress=None if cfg.progress else False,
        )  # fmt: skip
        summary = []
        for k in cfg.seq:
            dm = Go2DataModule(**{**options, "seq_len": k})
            windows = ", ".join(f"{s} {len(dm.dataset(s))}" for s in layout.SPLITS)
            summary.append(f"K={k}: {windows} windows (index written)")
    routes = (status.manifest or {}).get("routes", {})
    frames = sum(len(e["stems"]) for e in routes.values())
    size = sum(p.stat().st_size for p in status.folder.rglob("*.npy"))
    print(
        f"{status.folder}: {len(routes)} routes, {frames} frames, {size / 1e6:.1f} MB "
        f"({size / max(frames, 1) / 1e6:.3f} MB a frame)"
    )
    for line in summary:
        print("  " + line)
    return 0


if __name__ == "__main__":
    main()

"""Shared pieces: records, repeated timing, precision / memory-format variants, peak-memory probes."""

from __future__ import annotations

import contextlib
import ctypes
import gc
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

RECORD_KEYS = ("model", "seq", "what", "device", "median", "min", "max", "unit")


def record(what: str, seq: int | None, values: list[float], unit: str, **extra: Any) -> dict[str, Any]:
    """One result: median / min / max of ``values`` plus the benchmark's own fields (``extra``)."""
    if not values:
        raise ValueError(f"record({what!r}): no values")
    return {
        "model": extra.pop("model", "-"),
        "seq": seq,
        "what": what,
        "device": extra.pop("device", "cpu"),
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "unit": unit,
        **extra,
    }


def synchronize(device: str) -> None:
    """Wait for queued GPU work so a wall-clock interval covers it (no-op on CPU)."""
    if device == "cuda":
        torch.cuda.synchronize()


def time_ms(fn: Callable[[], Any], device: str, warmup: int, repeats: int) -> list[float]:
    """Milliseconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    synchronize(device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        synchronize(device)
        times.append((time.perf_counter() - t0) * 1000.0)
    return times


def time_interleaved(
    runners: dict[Any, Callable[[], Any]],
    device: str,
    warmup: int,
    repeats: int,
    min_seconds: float = 0.0,
    max_repeats: int = 30,
) -> dict[Any, list[float]]:
    """Milliseconds per call of several callables timed in rounds (A, B, A, B, ...) after ``warmup``
    untimed calls of each, so drifting load from other processes hits them alike.

    Rounds go on until every runner has ``repeats`` timings and ``min_seconds`` of timed calls, or
    ``max_repeats`` timings.
    """
    for run in runners.values():
        for _ in range(warmup):
            run()
    synchronize(device)
    times: dict[Any, list[float]] = {key: [] for key in runners}
    while True:
        for key, run in runners.items():
            t0 = time.perf_counter()
            run()
            synchronize(device)
            times[key].append((time.perf_counter() - t0) * 1000.0)
        n = len(next(iter(times.values())))
        enough = all(sum(t) >= 1000.0 * min_seconds for t in times.values())
        if n >= max_repeats or (n >= repeats and enough):
            return times


@dataclass(frozen=True)
class Variant:
    """A precision x memory-format combination: ``fp32``, ``bf16`` (autocast), ``*_cl`` (channels_last)."""

    name: str

    @property
    def bf16(self) -> bool:
        return self.name.startswith("bf16")

    @property
    def channels_last(self) -> bool:
        return self.name.endswith("_cl")

    @property
    def layout(self) -> str:
        return "channels_last" if self.channels_last else "nchw"

    def autocast(self, device: str) -> contextlib.AbstractContextManager:
        """bf16 autocast for the bf16 variants, nothing otherwise."""
        if self.bf16:
            return torch.autocast(device_type=device, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def frame(self, x: torch.Tensor) -> torch.Tensor:
        """A B x C x H x W input in this variant's memory format."""
        return x.contiguous(memory_format=torch.channels_last) if self.channels_last else x


# ------------------------------------------------------------------------------------------ peak memory
def _proc_status_kib(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_rss_high_water_mark() -> bool:
    """Linux >= 4.0: writing 5 to /proc/self/clear_refs resets the peak RSS to the current RSS."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def _malloc_trim() -> None:
    """Hand freed heap pages back to the OS so the RSS baseline holds no stale free memory (glibc only)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


CPU_MEMORY_MEASURE = "peak RSS - RSS at start (VmHWM reset via /proc/self/clear_refs)"
CUDA_MEMORY_MEASURE = "torch.cuda.max_memory_allocated - memory_allocated at start"


class PeakMemory:
    """Peak memory a block adds on top of what is held when it starts, in MiB.

    CPU: the process's peak resident set size (``VmHWM``, what ``getrusage`` reports as ``ru_maxrss``)
    minus its RSS at the start, with the high-water mark reset at the start so earlier peaks do not
    hide this one; ``mib`` is None where the reset is impossible (not Linux). CUDA: the caching
    allocator's peak of allocated bytes minus the bytes allocated at the start.
    """

    def __init__(self, device: str) -> None:
        self.device = device
        self.measure = CUDA_MEMORY_MEASURE if device == "cuda" else CPU_MEMORY_MEASURE
        self.mib: float | None = None
        self._start = 0
        self._ok = False

    def __enter__(self) -> PeakMemory:
        gc.collect()
        if self.device == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
            self._start = torch.cuda.memory_allocated()
        else:
            _malloc_trim()
            self._ok = _reset_rss_high_water_mark()
            self._start = _proc_status_kib("VmRSS") or 0
        return self

    def __exit__(self, *exc: object) -> None:
        if self.device == "cuda":
            torch.cuda.synchronize()
            self.mib = (torch.cuda.max_memory_allocated() - self._start) / 2**20
            return
        peak = _proc_status_kib("VmHWM")
        if self._ok and peak is not None:
            self.mib = max(0, peak - self._start) / 1024.0


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[int]:
    """Run with ``n`` intra-op threads (0 = leave torch's default); yields the count in use."""
    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(before)


def profile_table(fn: Callable[[], Any], device: str, path: Path, title: str, rows: int = 15) -> Path:
    """Run ``fn`` once under torch.profiler and write the top ops by self time to ``path``."""
    from torch.profiler import ProfilerActivity, profile

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device == "cuda" else [])
    with profile(activities=activities) as prof:
        fn()
        synchronize(device)
    sort = "self_device_time_total" if device == "cuda" else "self_cpu_time_total"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# {title}\n\n" + prof.key_averages().table(sort_by=sort, row_limit=rows) + "\n")
    return path

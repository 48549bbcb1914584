"""Clip batching: batches of consecutive windows that share frames, each distinct frame read once.

Two windows of a route whose starts lie ``seq_gap`` stored frames apart share K - 1 input frames.
``data.clip_windows=L`` groups the training windows into clips of up to L such windows (a chain of
one route, its starts ``seq_gap`` apart) and fills each batch with whole clips, so that a K = 3 batch
of L-window clips holds about (L + K - 1) / L distinct frames a window instead of K. The batch keeps
the docs/batch.md schema (B x K image fields) and adds where its distinct frames are:

- ``frame_first``: N int64, the position (in the B * K flattened frames) of each distinct frame's
  first occurrence;
- ``frame_inverse``: B x K int64, which of the N distinct frames each window's slot shows.

The training step encodes the N frames once (``training.clips``). Every window is still sampled once
an epoch: the clips are shuffled (seeded by ``seed`` and the epoch), laid end to end and cut into
batches of ``batch_size`` windows, so a clip is split only at a batch boundary. Validation takes its
clips in order (its metrics are means, the order does not matter). The test keeps its windows in frame
order, which the stepped controller and the per-frame CSV need; its consecutive windows still share
frames, and the test step encodes each once unless a ``probe=`` rewrites the window slots.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Sampler

from seqdeepipc.data.windows import collate
from seqdeepipc.errors import InputError


def epoch_permutation(n: int, seed: int, epoch: int) -> list[int]:
    """A permutation of ``range(n)`` drawn from ``seed`` and ``epoch``: the same for the same pair."""
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=g).tolist()


def window_clips(route: np.ndarray, start: np.ndarray, seq_gap: int, length: int) -> list[list[int]]:
    """The windows (indices into ``route`` / ``start``) grouped into clips of at most ``length``.

    A clip's windows belong to one route and start ``seq_gap`` frames after one another; a chain of
    such windows longer than ``length`` is cut into consecutive clips. Every window is in exactly one.
    """
    if length < 1:
        raise InputError(f"data.clip_windows must be an integer >= 1, got {length!r}")
    route = np.asarray(route, dtype=np.int64)
    start = np.asarray(start, dtype=np.int64)
    # chains: one route, one residue of the start modulo seq_gap, in start order
    order = np.lexsort((start, start % seq_gap, route))
    clips: list[list[int]] = []
    current: list[int] = []
    for i in order.tolist():
        follows = (
            bool(current) and route[i] == route[current[-1]] and start[i] == start[current[-1]] + seq_gap
        )
        if not follows or len(current) == length:
            if current:
                clips.append(current)
            current = []
        current.append(i)
    if current:
        clips.append(current)
    return clips


class EpochShuffleSampler(Sampler[int]):
    """A permutation of ``range(n)`` drawn from ``seed + epoch``: the same order for the same pair."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n = int(n)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[int]:
        return iter(epoch_permutation(self.n, self.seed, self.epoch))


class ClipBatchSampler(Sampler[list[int]]):
    """Batches of ``batch_size`` windows made of whole clips (see the module docstring).

    The order is a function of ``seed`` and the epoch (``set_epoch``, which Lightning calls), or the
    clips' own with ``shuffle=False`` (validation); ``drop_last`` drops a short last batch.
    """

    def __init__(
        self,
        clips: Sequence[Sequence[int]],
        batch_size: int,
        seed: int = 0,
        drop_last: bool = False,
        shuffle: bool = True,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        self.clips = [list(c) for c in clips]
        self.n_windows = sum(len(c) for c in self.clips)
        self.batch_size = int(batch_size)
        self.drop_last = bool(drop_last)
        self.shuffle = bool(shuffle)
        self.clip_order = EpochShuffleSampler(len(self.clips), seed)  # the shuffled clips' order

    def set_epoch(self, epoch: int) -> None:
        self.clip_order.set_epoch(epoch)

    def __len__(self) -> int:
        full, rest = divmod(self.n_windows, self.batch_size)
        return full + (1 if rest and not self.drop_last else 0)

    def __iter__(self) -> Iterator[list[int]]:
        order = self.clip_order if self.shuffle else range(len(self.clips))
        windows = [w for c in order for w in self.clips[c]]
        for b in range(len(self)):
            yield windows[b * self.batch_size : (b + 1) * self.batch_size]


def shared_frames(meta: Sequence[dict[str, Any]]) -> tuple[torch.Tensor, torch.Tensor]:
    """(``frame_first``, ``frame_inverse``) of a batch from its windows' route and input-frame stems."""
    first: list[int] = []
    inverse: list[list[int]] = []
    seen: dict[tuple[str, str], int] = {}
    k = len(meta[0]["frames"])
    for b, m in enumerate(meta):
        row = []
        for j, stem in enumerate(m["frames"]):
            key = (str(m["route"]), str(stem))
            if key not in seen:
                seen[key] = len(first)
                first.append(b * k + j)
            row.append(seen[key])
        inverse.append(row)
    return torch.tensor(first, dtype=torch.int64), torch.tensor(inverse, dtype=torch.int64)


def collate_clips(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`data.windows.collate` plus ``frame_first`` and ``frame_inverse``."""
    batch = collate(samples)
    batch["frame_first"], batch["frame_inverse"] = shared_frames(batch["meta"])
    return batch

"""The K-frame buffer at the trained spacing, holding each frame's encoded features (the feature cache).

Training feeds frames ``seq_gap`` stored frames apart (``seq_gap / frame_rate_hz`` seconds; 0.75 s for
seq_gap 3 at 4 Hz), the last being the current one. Online, every camera frame is encoded once when it
arrives (``encode_frame`` of the exported net) and kept with its stamp; a decision takes, for each
required stamp ``now - j * spacing`` (j = K-1 .. 0), the buffered frame closest to it, so the network
re-encodes nothing and a replay at the recorded rate picks exactly the training frames.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from torch import Tensor


@dataclass(frozen=True)
class BufferedFrame:
    """One encoded frame: its stamp, a running index and ``encode_frame``'s outputs."""

    stamp: float
    index: int
    features: dict[str, Tensor]


class FrameBuffer:
    """Encoded frames of the last ``(K-1) * spacing_s`` seconds (plus a tolerance).

    Args:
        seq_len: K.
        spacing_s: seconds between the K frames (``seq_gap / frame_rate_hz``).
        tolerance_s: how far a picked frame may be from its required stamp (half a frame period).
    """

    def __init__(self, seq_len: int, spacing_s: float, tolerance_s: float) -> None:
        if seq_len < 1:
            raise ValueError(f"FrameBuffer: seq_len must be >= 1, got {seq_len}")
        if not spacing_s > 0 or not tolerance_s >= 0:
            raise ValueError(
                f"FrameBuffer: spacing_s must be > 0 and tolerance_s >= 0, got {spacing_s}, {tolerance_s}"
            )
        self.seq_len = int(seq_len)
        self.spacing_s = float(spacing_s)
        self.tolerance_s = float(tolerance_s)
        self.span_s = (self.seq_len - 1) * self.spacing_s
        self.frames: deque[BufferedFrame] = deque()
        self._count = 0

    def clear(self) -> None:
        self.frames.clear()

    def __len__(self) -> int:
        return len(self.frames)

    def push(self, stamp: float, features: dict[str, Tensor]) -> BufferedFrame:
        """Add the newest frame and drop frames no selection can need any more."""
        if self.frames and stamp <= self.frames[-1].stamp:
            raise ValueError(f"FrameBuffer: stamps must increase, got {stamp} after {self.frames[-1].stamp}")
        frame = BufferedFrame(float(stamp), self._count, features)
        self._count += 1
        self.frames.append(frame)
        horizon = stamp - self.span_s - 2.0 * self.tolerance_s
        while len(self.frames) > 1 and self.frames[1].stamp <= horizon:
            self.frames.popleft()  # frames[1] is old enough to serve the oldest slot: frames[0] is not needed
        return frame

    def required_stamps(self, now: float) -> list[float]:
        """The K stamps a decision at ``now`` needs, oldest first."""
        return [now - (self.seq_len - 1 - j) * self.spacing_s for j in range(self.seq_len)]

    def select(self, now: float) -> list[BufferedFrame] | None:
        """The K frames closest to the required stamps, oldest first; None while a slot has no frame
        within the tolerance (the buffer is still filling, or frames were dropped)."""
        if not self.frames:
            return None
        picked: list[BufferedFrame] = []
        for wanted in self.required_stamps(now):
            best = min(self.frames, key=lambda f: abs(f.stamp - wanted))
            if abs(best.stamp - wanted) > self.tolerance_s:
                return None
            picked.append(best)
        return picked

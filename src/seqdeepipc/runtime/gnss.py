"""Heading and speed from GNSS fixes, as the training data derived them, robust to dropouts.

Training (``seqdeepipc.data.route``) takes the bearing from the fix ``bearing_gap`` frames earlier to
the current fix (:func:`seqdeepipc.navigation.geo.bearing`), holds the last valid bearing where the two fixes
coincide, and the speed as that displacement over ``bearing_gap`` frame periods. Online, the
reference fix is the stored fix whose age is closest to ``bearing_gap / frame_rate`` seconds, so a
replay at the recorded rate picks exactly the fix training used.

Beyond training: a baseline shorter than ``min_baseline_m`` (GNSS noise of a standing robot) keeps
the last good bearing instead of a noise direction; a dropout (``None`` or a non-finite fix) keeps
the last fix and bearing until the fix is older than ``stale_after_s``; after a dropout a reference
fix older than ``max_reference_age_s`` is not used (a chord across a turn), so the bearing is held
until enough fresh fixes arrived.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from seqdeepipc.navigation import geo

# RTK fixes jitter by 1-2 cm at rest (docs/frames.md#gnss-latitude-and-longitude); 0.1 m is far above
# that and far below a walking baseline (>= 0.3 m over 1.25 s), so it only matters when the robot stands.
MIN_BASELINE_M = 0.1


@dataclass(frozen=True)
class GnssEstimate:
    """The navigation state from GNSS at one step.

    ``lat``/``lon``: the latest usable fix (None before the first); ``fix_age_s``: its age;
    ``bearing``: radians clockwise from north (None until a first good baseline); ``bearing_fresh``:
    computed at this step (False = held); ``baseline_m``/``reference_age_s``: of this step's reference
    pair (None without one); ``speed_mps``: displacement / reference age (the last value while none);
    ``dropout``: this step brought no usable fix; ``stale``: the fix is older than ``stale_after_s``.
    """

    lat: float | None
    lon: float | None
    fix_age_s: float | None
    bearing: float | None
    bearing_fresh: bool
    baseline_m: float | None
    reference_age_s: float | None
    speed_mps: float | None
    dropout: bool
    stale: bool


def valid_fix(fix) -> bool:
    """A (lat, lon) pair of finite degrees within range."""
    if fix is None:
        return False
    try:
        lat, lon = (float(v) for v in fix)
    except (TypeError, ValueError):
        return False
    return math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0


class GnssHeading:
    """Bearing and speed from a stream of stamped fixes.

    Args:
        bearing_gap_s: the trained baseline in seconds (``bearing_gap / frame_rate_hz``).
        tolerance_s: how far a reference fix's age may fall short of ``bearing_gap_s`` (half a frame
            period: a fix is never taken one frame too young).
        min_baseline_m: baselines below this hold the previous bearing.
        stale_after_s: a fix older than this is stale.
        max_reference_age_s: oldest usable reference fix (default ``2 * bearing_gap_s``).
        constants: ``"wgs84"`` or ``"authors"`` metres (the trained data's ``geo_constants``).
    """

    def __init__(
        self,
        bearing_gap_s: float,
        tolerance_s: float,
        min_baseline_m: float = MIN_BASELINE_M,
        stale_after_s: float = 1.0,
        max_reference_age_s: float | None = None,
        constants: str = "wgs84",
    ) -> None:
        if not (
            bearing_gap_s > 0
            and stale_after_s > 0
            and 0 <= tolerance_s < bearing_gap_s
            and min_baseline_m >= 0
        ):
            raise ValueError(
                "GnssHeading: need bearing_gap_s > 0, stale_after_s > 0, "
                "0 <= tolerance_s < bearing_gap_s and "
                f"min_baseline_m >= 0; got bearing_gap_s={bearing_gap_s}, stale_after_s={stale_after_s}, "
                f"tolerance_s={tolerance_s}, min_baseline_m={min_baseline_m}"
            )
        self.bearing_gap_s = float(bearing_gap_s)
        self.tolerance_s = float(tolerance_s)
        self.min_baseline_m = float(min_baseline_m)
        self.stale_after_s = float(stale_after_s)
        self.max_reference_age_s = float(
            2.0 * bearing_gap_s if max_reference_age_s is None else max_reference_age_s
        )
        if self.max_reference_age_s < self.bearing_gap_s:
            raise ValueError(
                f"GnssHeading: max_reference_age_s ({self.max_reference_age_s}) must be >= bearing_gap_s "
                f"({self.bearing_gap_s})"
            )
        self.constants = constants
        self.reset()

    def reset(self) -> None:
        """Forget every fix and the held bearing and speed."""
        self._fixes: deque[tuple[float, float, float]] = deque()  # (stamp, lat, lon), oldest first
        self._last: tuple[float, float, float] | None = None
        self._bearing: float | None = None
        self._speed: float | None = None

    def _reference(self, stamp: float) -> tuple[float, float, float] | None:
        """The stored fix whose age is closest to the gap, among ages in [gap - tol, max age]."""
        best, best_err = None, math.inf
        for fix in self._fixes:
            age = stamp - fix[0]
            if self.bearing_gap_s - self.tolerance_s <= age <= self.max_reference_age_s:
                err = abs(age - self.bearing_gap_s)
                if err < best_err:
                    best, best_err = fix, err
        return best

    def update(self, stamp: float, fix) -> GnssEstimate:
        """Add this step's fix (``(lat, lon)`` degrees, or None for a dropout) and estimate."""
        dropout = not valid_fix(fix)
        baseline = ref_age = None
        fresh = False
        if not dropout:
            lat, lon = (float(v) for v in fix)
            ref = self._reference(stamp)
            if ref is not None:
                ref_age = stamp - ref[0]
                baseline = float(geo.distance_m(ref[1], ref[2], lat, lon, self.constants))
                self._speed = baseline / ref_age  # ref_age >= gap - tolerance > 0
                if baseline > 0.0 and baseline >= self.min_baseline_m:
                    self._bearing = float(geo.bearing(ref[1], ref[2], lat, lon))
                    fresh = True
            self._last = (float(stamp), lat, lon)
            self._fixes.append(self._last)
        while self._fixes and stamp - self._fixes[0][0] > self.max_reference_age_s:
            self._fixes.popleft()
        last = self._last
        age = None if last is None else float(stamp - last[0])
        return GnssEstimate(
            lat=None if last is None else last[1],
            lon=None if last is None else last[2],
            fix_age_s=age,
            bearing=self._bearing,
            bearing_fresh=fresh,
            baseline_m=baseline,
            reference_age_s=ref_age,
            speed_mps=self._speed,
            dropout=dropout,
            stale=age is None or age > self.stale_after_s,
        )

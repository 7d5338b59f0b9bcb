"""CO2 source detection from an SCD30 on a moving robot (seed 002 §4.3, §6.3.3, §6.4).

Readings are smoothed by a sliding average of five (the seed's fix for rotor noise), then attributed
to where the robot was ``lag_s`` earlier: the SCD30 answers a rising edge with a ~20 s first-order lag,
so the value read now was breathed in back along the path. Above the threshold (1800 ppm in the seed's
runs) a detection is made; a stronger reading within ``separation_m`` moves that detection to the
stronger place (the seed's own improvement: the strongest reading of the area, not the first over the
threshold) instead of making another one, so there is at most one detection per 5 m.

Two rules decide when a reading counts (``GasConfig.rule``): ``threshold``, the seed's absolute
level, and ``rise``, a reading that rises ``rise_margin_ppm`` above the local background (the median
of the robot's own smoothed readings over the last ``background_s``): a plume recognised by standing
out of the air around it, however weak the room around the source leaves it. Both then keep the
strongest (lag-compensated) reading of the area. Neither tells a strong source in a large room from a
weak one in a small room: both rise and peak, and the small room's peak is the higher (see
``DetectorConfig.gas_rule``).
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np

NS_PER_S = 1_000_000_000
RULES = ("threshold", "rise")


@dataclass(frozen=True)
class GasConfig:
    threshold_ppm: float = 1800.0
    window: int = 5
    lag_s: float = 20.0
    separation_m: float = 5.0
    pose_history_s: float = 120.0
    deconvolve: bool = True
    """Invert the sensor's first-order lag (input = y + lag_s dy/dt, slope fitted over the window):
    a short visit to a room then reads what the room holds, not a third of it."""
    rule: str = "threshold"
    """``threshold``: a reading at or above ``threshold_ppm``; ``rise``: ``rise_margin_ppm`` above the
    local background (see the module docstring)."""
    rise_margin_ppm: float = 200.0
    background_s: float = 300.0

    def validate(self) -> None:
        if self.threshold_ppm <= 0.0 or self.window < 1 or self.lag_s < 0.0 or self.separation_m <= 0.0:
            raise ValueError("gas: threshold_ppm, separation_m must be positive; window >= 1; lag_s >= 0")
        if self.rule not in RULES:
            raise ValueError(f"gas: rule {self.rule!r} is not one of {', '.join(RULES)}")
        if self.rise_margin_ppm <= 0.0 or self.background_s <= 0.0:
            raise ValueError("gas: rise_margin_ppm and background_s must be positive")

    def __post_init__(self) -> None:
        self.validate()


@dataclass
class GasDetection:
    index: int
    position_m: np.ndarray
    floor: int
    peak_ppm: float
    stamp_ns: int
    readings: int = 1


class PoseTrail:
    """Recent poses (stamp, x, y, z, floor), for looking up where the robot was at a past stamp."""

    def __init__(self, history_s: float) -> None:
        self.history_ns = int(history_s * NS_PER_S)
        self.stamps: deque[int] = deque()
        self.poses: deque[tuple[float, float, float, int]] = deque()

    def add(self, stamp_ns: int, x_m: float, y_m: float, z_m: float, floor: int) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return  # out of order: the trail keeps only a monotonic path
        self.stamps.append(stamp_ns)
        self.poses.append((x_m, y_m, z_m, floor))
        while self.stamps and self.stamps[0] < stamp_ns - self.history_ns:
            self.stamps.popleft()
            self.poses.popleft()

    def at(self, stamp_ns: int, tolerance_ns: int = 2 * NS_PER_S) -> tuple[np.ndarray, int] | None:
        """Linear interpolation between the poses around ``stamp_ns``; ``None`` outside the trail."""
        if (
            not self.stamps
            or stamp_ns < self.stamps[0] - tolerance_ns
            or stamp_ns > self.stamps[-1] + tolerance_ns
        ):
            return None
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i <= 0 or i >= len(self.stamps):
            j = 0 if i <= 0 else len(self.stamps) - 1
            return np.array(self.poses[j][:3]), self.poses[j][3]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        p0, p1 = np.array(self.poses[i - 1][:3]), np.array(self.poses[i][:3])
        w = (stamp_ns - t0) / max(t1 - t0, 1)
        floor = self.poses[i - 1][3] if w < 0.5 else self.poses[i][3]
        return p0 + w * (p1 - p0), floor


class GasDetector:
    """Per robot: poses in, CO2 readings in, detections (new or moved) out."""

    def __init__(self, config: GasConfig | None = None) -> None:
        self.config = config or GasConfig()
        self.trail = PoseTrail(max(self.config.pose_history_s, self.config.lag_s + 10.0))
        self._window: deque[float] = deque(maxlen=self.config.window)
        self._stamps: deque[int] = deque(maxlen=self.config.window)
        self._recent: deque[tuple[int, float]] = deque()
        """(stamp, smoothed reading) over the last ``background_s``, for the local background."""
        self.detections: list[GasDetection] = []

    def add_pose(self, stamp_ns: int, position_m: np.ndarray, floor: int) -> None:
        self.trail.add(stamp_ns, float(position_m[0]), float(position_m[1]), float(position_m[2]), floor)

    def add_reading(self, stamp_ns: int, co2_ppm: float, valid: bool = True) -> GasDetection | None:
        """One reading; returns the detection it created or moved, if any."""
        if not valid or not np.isfinite(co2_ppm):
            return None
        self._window.append(float(co2_ppm))
        self._stamps.append(stamp_ns)
        if len(self._window) < self.config.window:
            return None
        smoothed, at_ns = self._input_estimate()
        if not self._counts(stamp_ns, smoothed):
            return None
        where = self.trail.at(at_ns)
        if where is None:
            return None
        return self._place(stamp_ns, where[0], where[1], smoothed)

    def _counts(self, stamp_ns: int, smoothed_ppm: float) -> bool:
        """Whether this smoothed reading is a detection's reading under the configured rule."""
        if self.config.rule == "threshold":
            return smoothed_ppm >= self.config.threshold_ppm
        self._recent.append((stamp_ns, smoothed_ppm))
        horizon_ns = stamp_ns - int(self.config.background_s * NS_PER_S)
        while self._recent[0][0] < horizon_ns:
            self._recent.popleft()
        background_ppm = float(np.median([v for _, v in self._recent]))
        return smoothed_ppm - background_ppm >= self.config.rise_margin_ppm

    def _input_estimate(self) -> tuple[float, int]:
        """(concentration the sensor was exposed to, the stamp it refers to)."""
        y = np.array(self._window)
        mean = float(y.mean())
        lag_ns = int(self.config.lag_s * NS_PER_S)
        if not self.config.deconvolve or len(y) < 3:
            # The sliding average itself lags by (window - 1) / 2 samples; the sensor by lag_s.
            return mean, self._stamps[-1] - lag_ns
        t_s = (np.array(self._stamps) - self._stamps[0]) / NS_PER_S
        slope = float(np.polyfit(t_s, y, 1)[0]) if np.ptp(t_s) > 0 else 0.0
        centre_ns = int(np.mean(self._stamps))
        return mean + self.config.lag_s * slope, centre_ns

    def _place(self, stamp_ns: int, position_m: np.ndarray, floor: int, ppm: float) -> GasDetection | None:
        sep_m = self.config.separation_m
        near = [
            d for d in self.detections
            if d.floor == floor and np.linalg.norm(d.position_m[:2] - position_m[:2]) < sep_m
        ]  # fmt: skip
        if not near:
            det = GasDetection(len(self.detections), position_m.copy(), floor, ppm, stamp_ns)
            self.detections.append(det)
            return det
        det = max(near, key=lambda d: d.peak_ppm)
        det.readings += 1
        if ppm <= det.peak_ppm:
            return None
        det.position_m, det.peak_ppm, det.stamp_ns = position_m.copy(), ppm, stamp_ns
        return det

"""Exposure metered on the marker: keep its white below clipping, whatever the rest of the frame does.

A web camera's auto exposure meters the whole frame. The marker's white margin on a dark shutter is
several times brighter than the frame's mean, so from ~30 lux it clips; a clipped edge is no longer a
symmetric step, its corners move inward by a varying fraction of a pixel (the range reads up to 2 %
long, the yaw degrees off). This controller reads the marker's white level in each frame where the
marker was found and asks the camera for the exposure × gain that puts it at ``target_white`` (linear),
exposure time first (up to ``max_exposure_s``), then gain, as the camera's own auto exposure would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sextant.services.docking.edges import linear_light


@dataclass
class ExposureConfig:
    """The ``[docking.exposure]`` table."""

    enabled: bool = True
    target_white: float = 0.5
    """Linear level (0..1) for the marker's white: headroom for highlights, well above the noise."""
    clipped_level: int = 250
    """Encoded level from which a white counts as clipped."""
    max_exposure_s: float = 0.033
    max_gain: float = 16.0
    deadband: float = 0.15
    """Relative change below which no new exposure is sent."""

    def validate(self) -> None:
        if not 0.0 < self.target_white < 1.0:
            raise ValueError("exposure.target_white: must be in (0, 1)")
        if not 0 < self.clipped_level <= 255:
            raise ValueError("exposure.clipped_level: must be in 1..255")
        if self.max_exposure_s <= 0.0 or self.max_gain < 1.0 or self.deadband < 0.0:
            raise ValueError("exposure: max_exposure_s > 0, max_gain >= 1 and deadband >= 0 required")


def white_level(image: np.ndarray, corners_px: np.ndarray) -> tuple[float, bool]:
    """The marker's white (95th percentile inside the code square grown by half, so that the margin
    counts) as an encoded level, and whether it is clipped at 255."""
    corners = np.asarray(corners_px, np.float64).reshape(4, 2)
    centre = corners.mean(axis=0)
    grown = centre + 1.5 * (corners - centre)
    x0, y0 = np.floor(grown.min(axis=0)).astype(int)
    x1, y1 = np.ceil(grown.max(axis=0)).astype(int) + 1
    h, w = image.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return math.nan, False
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, np.round(grown - (x0, y0)).astype(np.int32), 1)
    values = image[y0:y1, x0:x1][mask > 0]
    if values.size == 0:
        return math.nan, False
    level = float(np.percentile(values, 95))
    return level, level >= 255.0


class MarkerExposure:
    """From a frame's exposure and its marker's white, the next exposure to ask for (or None)."""

    def __init__(self, config: ExposureConfig) -> None:
        config.validate()
        self.config = config
        self._asked: float | None = None

    def next_exposure(
        self, image: np.ndarray, corners_px: np.ndarray, exposure_s: float, gain: float
    ) -> tuple[float, float] | None:
        c = self.config
        if not c.enabled or exposure_s <= 0.0 or gain <= 0.0:
            return None  # the camera does not say how it exposed: nothing to scale from
        level, _ = white_level(image, corners_px)
        if not math.isfinite(level):
            return None
        now = exposure_s * gain
        if level >= c.clipped_level:
            wanted = 0.5 * now
        else:
            white = float(linear_light(np.array([[round(level)]], np.uint8), "srgb")[0, 0])
            wanted = now * float(np.clip(c.target_white / max(white, 1e-3), 0.5, 2.0))
        wanted = min(wanted, c.max_exposure_s * c.max_gain)
        reference = self._asked if self._asked is not None else now
        if abs(math.log(wanted / reference)) < math.log1p(c.deadband) and level < c.clipped_level:
            return None
        self._asked = wanted
        exposure = min(wanted, c.max_exposure_s)
        return exposure, max(wanted / exposure, 1.0)

"""Printing a mark where it belongs: the run-up, the predicted trigger and the pose gate (seed 000 §5.4.1).

The 20 Hz control cycle alone puts the mark up to v / 20 Hz = 7.5 mm late at 0.15 m/s. Instead, each
cycle predicts where the ink would land if the trigger were given now (the printer's measured delay
later) and where it would land if it were given at the next cycle; the trigger goes now when now is
nearer. The along-track error is then at most half a cycle's travel (3.75 mm) and zero on average.

Before a mark the pose must be good enough: the radius that holds the print head's true position with
95 % confidence, from the estimate's covariance (position plus the heading's lever arm), must be
within the tolerance; a pose that is lost, unknown or stale is never good enough.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sextant.schemas import PoseEstimate, PoseStatus
from sextant.world.geometry import Pose2

# P(|e| < k sigma) = 0.95 for a circular two-dimensional Gaussian.
K95 = math.sqrt(-2.0 * math.log(0.05))
CHAR_M = 0.04
"""Length of one printed character along the text."""


@dataclass(frozen=True)
class MarkingConfig:
    print_speed_mps: float = 0.15
    cycle_s: float = 0.05
    printer_delay_s: float = 0.050
    """Measured delay from the trigger to ink on the floor (calibrated, seed §5.4.1)."""
    head_x_m: float = 0.0
    head_y_m: float = 0.0
    settle_m: float = 0.6
    """Straight run at print speed before the first print (stabilise the course and the speed)."""
    text_gap_m: float = 0.12
    gate_within_m: float = 0.03
    """Mark only when the print head is within this of the estimate with 95 % confidence: the 3 cm
    the fair's organiser specified for an automatically marked point (seed 000 §2). Below about twice
    the estimator's honest sigma the gate refuses good poses (20 mm refused most of the hall's start)."""
    pose_max_age_s: float = 0.5

    def validate(self) -> None:
        if not 0 < self.print_speed_mps <= 0.6:
            raise ValueError("print_speed_mps: must be within (0, 0.6]")
        if self.cycle_s <= 0 or self.printer_delay_s < 0 or self.gate_within_m <= 0:
            raise ValueError("cycle_s and gate_within_m must be positive, printer_delay_s not negative")


def text_length_m(text: str) -> float:
    return CHAR_M * len(text)


def head_position(pose: Pose2, cfg: MarkingConfig) -> np.ndarray:
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return np.array(
        [pose.x_m + c * cfg.head_x_m - s * cfg.head_y_m, pose.y_m + s * cfg.head_x_m + c * cfg.head_y_m]
    )


def should_trigger(
    head_xy_m: np.ndarray, velocity_xy_mps: np.ndarray, mark_xy_m: np.ndarray, cfg: MarkingConfig
) -> bool:
    """True when ink triggered now lands nearer the mark than ink triggered at the next cycle.

    Only while moving at (about) print speed: standing still, now and later are the same place."""
    if float(np.linalg.norm(velocity_xy_mps)) < 0.5 * cfg.print_speed_mps:
        return False
    now = head_xy_m + velocity_xy_mps * cfg.printer_delay_s
    later = now + velocity_xy_mps * cfg.cycle_s
    return bool(np.linalg.norm(now - mark_xy_m) <= np.linalg.norm(later - mark_xy_m))


def lead_m(cfg: MarkingConfig) -> float:
    """How far before a print position the trigger goes at print speed (the printer's delay)."""
    return cfg.print_speed_mps * cfg.printer_delay_s


@dataclass(frozen=True)
class GateDecision:
    ok: bool
    reason: str
    radius_m: float


def pose_gate(pose: PoseEstimate | None, now_ns: int, cfg: MarkingConfig) -> GateDecision:
    """May the robot mark with this estimate? (the estimator's PoseStatus and covariance, and its age)"""
    if pose is None:
        return GateDecision(False, "no pose estimate", math.inf)
    if pose.status == PoseStatus.POSE_STATUS_LOST:
        return GateDecision(False, "localisation lost", math.inf)
    if pose.status == PoseStatus.POSE_STATUS_UNKNOWN or len(pose.covariance) != 9:
        return GateDecision(False, "no usable pose covariance", math.inf)
    age_s = (now_ns - pose.header.stamp_ns) / 1e9
    if age_s > cfg.pose_max_age_s:
        return GateDecision(False, f"pose estimate {age_s:.1f} s old", math.inf)
    cov = np.asarray(pose.covariance, float).reshape(3, 3)
    lever_m = math.hypot(cfg.head_x_m, cfg.head_y_m)
    pos = cov[:2, :2] + lever_m**2 * cov[2, 2] * np.eye(2)
    radius = K95 * math.sqrt(max(float(np.linalg.eigvalsh(pos).max()), 0.0))
    if not math.isfinite(radius) or radius > cfg.gate_within_m:
        return GateDecision(
            False, f"pose uncertainty {radius * 1e3:.1f} mm > {cfg.gate_within_m * 1e3:.0f} mm", radius
        )
    return GateDecision(True, "ok", radius)


@dataclass(frozen=True)
class RunUp:
    """The straight line a mark is printed on: from ``start`` at heading ``yaw_rad`` through the point."""

    start_m: tuple[float, float]
    point_m: tuple[float, float]
    yaw_rad: float
    text1_at_m: float
    """Distance from the start at which text1's ink begins (NaN: no text1)."""

    @property
    def length_m(self) -> float:
        return math.dist(self.start_m, self.point_m)

    def along_m(self, xy_m: tuple[float, float] | np.ndarray) -> float:
        return float(
            (xy_m[0] - self.start_m[0]) * math.cos(self.yaw_rad)
            + (xy_m[1] - self.start_m[1]) * math.sin(self.yaw_rad)
        )

    def lateral_m(self, xy_m: tuple[float, float] | np.ndarray) -> float:
        return float(
            -(xy_m[0] - self.start_m[0]) * math.sin(self.yaw_rad)
            + (xy_m[1] - self.start_m[1]) * math.cos(self.yaw_rad)
        )


def run_up(point_m: tuple[float, float], yaw_rad: float, text1: str, cfg: MarkingConfig) -> RunUp:
    """The run-up for a mark approached along ``yaw_rad``: settle, text1, a gap, the symbol."""
    t1 = text_length_m(text1)
    length = cfg.settle_m + (t1 + cfg.text_gap_m if text1 else 0.0) + 0.05
    start = (point_m[0] - length * math.cos(yaw_rad), point_m[1] - length * math.sin(yaw_rad))
    return RunUp(start, point_m, yaw_rad, cfg.settle_m if text1 else math.nan)

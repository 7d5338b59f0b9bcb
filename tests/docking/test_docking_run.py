"""Lock-step dockings: the core drives the simulated robot onto the line from the hand-over envelope, and
aborts (alert, back-off, stop) when the marker is hidden. Frames without motion blur, for speed."""

from __future__ import annotations

import math

from sextant.drivers.sim.camera import ImagingConfig
from sextant.services.docking.core import DockingConfig, Phase
from sextant.services.docking.simulation import Scenario, run_docking

FAST = ImagingConfig(max_blur_subframes=1, supersample=1)  # motion blur and anti-aliasing off: for speed


def test_docking_from_the_edge_of_the_envelope_ends_within_the_window() -> None:
    r = run_docking(Scenario(0.1, math.radians(10.0), lux=30.0, seed=7, imaging=FAST), DockingConfig())
    assert r.outcome == "arrived", r.core.result
    assert r.duration_s < 20.0
    assert abs(r.lateral_mm) <= 50.0 and abs(r.along_mm) <= 50.0 and abs(r.yaw_deg) <= 6.0, (
        r.along_mm,
        r.lateral_mm,
        r.yaw_deg,
    )


def test_hidden_marker_aborts_backs_off_and_stops() -> None:
    scenario = Scenario(0.0, 0.0, lux=30.0, seed=8, imaging=FAST, occlude_after_s=1.5, extra_s=0.5)
    r = run_docking(scenario, DockingConfig(max_duration_s=4.0))
    core = r.core
    assert core.phase == Phase.FAILED
    assert r.outcome == "docking.marker_lost"
    backs = [t for t in core.trace if t.linear_mps < 0.0]
    assert backs, "the robot must back off"
    assert core.trace[-1].linear_mps == 0.0

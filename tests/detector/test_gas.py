"""CO2: a robot that drives past and into a room with a source detects it within 5 m, with the 20 s
lag compensated along its path; a run without a source detects nothing."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sextant.drivers.sim.co2 import Co2Sensor, Co2SensorConfig, GasPlume, GasSource, PlumeConfig
from sextant.services.detector.gas import GasConfig, GasDetector
from tests.sim.test_co2 import room_with_door

NS = 1_000_000_000
SOURCE = (1.5, 0.8)


def visit_path(speed_mps: float = 0.5) -> list[np.ndarray]:
    """Along the hallway (y = 3.5), into the room through its door (x 1..2), a look around for 15 s,
    back out and on down the hallway; one pose per second."""
    legs = [(-15.0, 3.5), (1.5, 3.5), (1.5, 1.0), (1.5, 1.0), (1.5, 3.5), (25.0, 3.5)]
    out = [np.array(legs[0])]
    for a, b in itertools.pairwise(legs):
        a, b = np.array(a), np.array(b)
        steps = max(int(np.linalg.norm(b - a) / speed_mps), 15)
        out += [a + (b - a) * (k / steps) for k in range(1, steps + 1)]
    return out


def drive(sources: list[GasSource], config: GasConfig) -> list:
    plume = GasPlume(sources, {0: room_with_door(True)}, PlumeConfig())
    plume.spin_up(3600.0)
    sensor = Co2Sensor(plume, Co2SensorConfig(), np.random.default_rng(4))
    detector = GasDetector(config)
    t0 = 3600 * NS
    for k, xy in enumerate(visit_path()):
        stamp = t0 + k * NS
        detector.add_pose(stamp, np.array([xy[0], xy[1], 0.0]), 0)
        reading = sensor.measure(stamp, float(xy[0]), float(xy[1]), 0, 0.4)
        detector.add_reading(stamp, reading.co2_ppm, reading.valid)
    return detector.detections


def test_source_found_within_5_m_with_lag_compensation() -> None:
    dets = drive([GasSource("57GG", *SOURCE, 0, 60.0)], GasConfig())
    assert len(dets) == 1
    assert np.linalg.norm(dets[0].position_m[:2] - np.array(SOURCE)) < 5.0
    # Without compensation the strongest (lagged) reading is placed down the hallway, farther away.
    late = drive([GasSource("57GG", *SOURCE, 0, 60.0)], GasConfig(lag_s=0.0))
    assert late and np.linalg.norm(late[0].position_m[:2] - np.array(SOURCE)) > np.linalg.norm(
        dets[0].position_m[:2] - np.array(SOURCE)
    )


def test_clean_run_has_no_detection() -> None:
    assert drive([], GasConfig()) == []


def test_rise_rule_finds_a_weak_source_the_threshold_misses() -> None:
    """A weak release (its room peaks far below 1400 ppm) stands out of the hallway's air: the rise
    rule detects it at the source, the absolute threshold does not, and clean air gives nothing."""
    weak = [GasSource("41-G", *SOURCE, 0, 10.0)]
    assert drive(weak, GasConfig(threshold_ppm=1400.0)) == []
    dets = drive(weak, GasConfig(rule="rise", rise_margin_ppm=200.0))
    assert len(dets) == 1
    assert dets[0].peak_ppm < 1400.0
    assert np.linalg.norm(dets[0].position_m[:2] - np.array(SOURCE)) < 2.0
    assert drive([], GasConfig(rule="rise", rise_margin_ppm=200.0)) == []


def test_bad_rule_is_named() -> None:
    with pytest.raises(ValueError, match="rule 'gradient'"):
        GasConfig(rule="gradient")

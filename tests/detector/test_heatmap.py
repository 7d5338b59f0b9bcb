"""Heat maps of the base's estimates for the page: the grid contract, mirror solutions, and the real
aggregator process publishing them at ``sx/base/heatmap``."""

from __future__ import annotations

import threading
import time

import numpy as np

from sextant.schemas import Detection, DetectionKind
from sextant.schemas.estimation_pb2 import ObjectHeatMap
from sextant.services.basestation.fusion import heat_map
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from tests.conftest import read_line_with, wait_for


def phone(x: float, y: float, cov_xy: list[float], floor: int = 0) -> Detection:
    d = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id="aa:bb:cc", floor=floor, evidence_count=40)
    d.header.robot, d.header.stamp_ns = "r1", 123
    d.position.x_m, d.position.y_m = x, y
    d.covariance.extend([cov_xy[0], cov_xy[1], 0, cov_xy[1], cov_xy[2], 0, 0, 0, 1.0])
    return d


def cells_of(m: ObjectHeatMap) -> np.ndarray:
    assert len(m.cells) == m.width * m.height
    return np.frombuffer(m.cells, np.uint8).reshape(m.height, m.width)


def centre_of(m: ObjectHeatMap, row: int, col: int) -> np.ndarray:
    return np.array([m.origin_x + (col + 0.5) * m.resolution_m, m.origin_y + (row + 0.5) * m.resolution_m])


def test_heat_map_peaks_at_the_estimate_and_follows_its_covariance() -> None:
    m = heat_map(phone(12.0, -3.0, [4.0, 0.0, 0.25]), resolution_m=0.25)
    grid = cells_of(m)
    row, col = np.unravel_index(int(np.argmax(grid)), grid.shape)
    assert grid.max() == 255 and np.linalg.norm(centre_of(m, row, col) - [12.0, -3.0]) < 0.3
    assert m.artifact_id == "aa:bb:cc" and m.header.stamp_ns == 123
    # Wider along x (sigma 2 m) than along y (0.5 m): row 0 is at origin_y, so x runs along a row.
    assert m.width * m.resolution_m > 2.5 * m.height * m.resolution_m
    assert grid[row, min(col + 8, m.width - 1)] > grid[min(row + 8, m.height - 1), col]


def test_heat_map_of_a_straight_hallway_shows_both_mirror_solutions() -> None:
    det = phone(30.0, 0.0, [1.0, 0.0, 0.3**2 + 1.1**2])  # 0.3 m across each side
    for y in (1.1, -1.1):
        a = det.alternatives.add()
        a.x_m, a.y_m = 30.0, y
    m = heat_map(det, resolution_m=0.1)
    grid = cells_of(m)
    col = int((30.0 - m.origin_x) / m.resolution_m)
    rows = {y: int((y - m.origin_y) / m.resolution_m) for y in (1.1, 0.0, -1.1)}
    assert grid[rows[1.1], col] > 200 and grid[rows[-1.1], col] > 200
    assert grid[rows[0.0], col] < grid[rows[1.1], col] / 2


def test_heat_map_size_is_bounded_for_vague_estimates() -> None:
    m = heat_map(phone(0.0, 0.0, [900.0, 0.0, 900.0]), resolution_m=0.25, max_cells=200)
    assert m.width <= 200 and m.height <= 200 and m.resolution_m > 0.25


def test_aggregator_process_publishes_heat_maps(procs, write_config, bus_port) -> None:
    config = write_config("[aggregator]\nheatmap_period_s = 0.2\n")
    agg = procs.sextant("run", "aggregator", "--robot", "base", "--config", str(config))
    read_line_with(agg, "aggregator running", 20)
    got: list[ObjectHeatMap] = []
    lock = threading.Lock()

    def on_map(_key: str, msg) -> None:
        with lock:
            got.append(msg)

    with Bus.open(BusConfig(port=bus_port), "r1", "test") as bus:
        bus.subscribe(st.robot_key(st.BASE, "heatmap"), on_map, ObjectHeatMap)
        time.sleep(1.0)
        bus.put(st.base_record_key("r1", "detection"), phone(5.0, 7.0, [1.0, 0.0, 1.0], floor=2), st.RECORD)
        wait_for(lambda: got, 20, "a heat map")
    with lock:
        m = got[-1]
    grid = cells_of(m)
    row, col = np.unravel_index(int(np.argmax(grid)), grid.shape)
    assert m.artifact_id == "aa:bb:cc" and m.floor == 2 and m.header.robot == st.BASE
    assert np.linalg.norm(centre_of(m, row, col) - [5.0, 7.0]) < 0.5

"""The full restart (``RobustLaterator.refine``): its answer does not depend on when the spread-out
multi-start last ran, and the height's variance covers what receivers at one height cannot tell."""

from __future__ import annotations

import numpy as np
import pytest

from sextant.drivers.sim.wifi import WifiConfig, WifiScanner, make_phone
from sextant.services.detector.core import DetectorConfig, DetectorCore
from sextant.services.detector.lateration import LaterationConfig, RobustLaterator, storey_height
from sextant.services.detector.pathloss import PathLossModel
from tests.detector.samples import l_shape, scan_run
from tests.detector.test_withdraw import drive


def _fed(samples, a_dbm: float, config: LaterationConfig) -> RobustLaterator:
    lat = RobustLaterator(PathLossModel(a_dbm, 2.0, 6.0), config)
    for p, rssi in samples:
        if rssi > -80.0:
            lat.add(p, 0, rssi)
    return lat


def test_the_final_restart_finds_the_same_answer_from_a_wrong_basin() -> None:
    phone = np.array([13.0, 7.0, 0.8])
    samples, a = scan_run(l_shape(20.0, 0.25), tuple(phone), seed=3)
    settled = _fed(samples, a, LaterationConfig())
    stuck = _fed(samples, a, LaterationConfig(reseed_every=10**6))
    stuck._theta = stuck._theta.copy()
    stuck._theta[:2] = (-12.0, 25.0)  # as if the last spread-out restart had not run yet
    stuck._relinearise(np.arange(stuck.chunks.size))
    before = np.linalg.norm(stuck.estimate().position_m[:2] - settled.estimate().position_m[:2])
    assert before > 10.0
    settled.refine()
    stuck.refine()
    a_m, b_m = settled.estimate().position_m, stuck.estimate().position_m
    assert np.linalg.norm(a_m[:2] - b_m[:2]) < 0.3
    assert np.linalg.norm(a_m[:2] - phone[:2]) < 5.0


def test_receivers_at_one_height_leave_the_height_open_and_say_so() -> None:
    phone = np.array([13.0, 7.0, 6.5])  # high up; every receiver at 0.5 m
    samples, a = scan_run(l_shape(20.0, 0.25), tuple(phone), seed=4)
    lat = _fed(samples, a, LaterationConfig())
    lat.refine()
    est = lat.estimate()
    assert est is not None and est.height_range_m is not None
    lo, hi = est.height_range_m
    assert lo <= 1.0 and hi >= phone[2]  # the data do not rule out the floor nor the true height
    assert 2.0 * np.sqrt(est.covariance_m2[2, 2]) >= abs(phone[2] - est.position_m[2])
    assert "height" in est.note


def test_the_core_sends_the_restarted_estimate_once_and_only_for_new_data() -> None:
    rng = np.random.default_rng(9)
    scanner = WifiScanner([make_phone(13.0, 7.0, 0.5, 0, rng)], {}, WifiConfig(), rng)
    core = DetectorCore("r1", DetectorConfig(emit_period_s=1e6, emit_move_m=0.0))
    drive(core, scanner, l_shape(20.0, 0.5), 0)
    (track,) = core.tracks.values()
    track.laterator._theta = track.laterator._theta.copy()
    track.laterator._theta[:2] = (-12.0, 25.0)  # a wrong basin, as between two spread-out restarts
    track.laterator._relinearise(np.arange(track.laterator.chunks.size))
    outs = core.refine(100 * 10**9)
    assert len(outs) == 1 and outs[0].stream == "detection"
    det = outs[0].msg
    assert np.hypot(det.position.x_m - 13.0, det.position.y_m - 7.0) < 5.0
    assert "height" in det.note
    assert core.refine(101 * 10**9) == []  # nothing new since: no search, nothing sent


def test_an_open_height_is_put_on_the_storey_that_hears_the_phone_best() -> None:
    """A robot drives the ground floor (antenna 0.4 m) and a mezzanine deck (5.4 m); the phone lies on
    the deck. The height the data leave open is centred on the deck's receivers, not between the
    two storeys."""
    z = np.array([0.4, 0.4, 0.4, 5.4, 5.4])
    weights = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    floors = np.array([1, 1, 1, 2, 2])
    deck_strongest = np.array([-70.0, -68.0, -72.0, -50.0, -55.0])
    ground_strongest = np.array([-40.0, -68.0, -72.0, -50.0, -55.0])
    assert storey_height(z, weights, floors, deck_strongest) == pytest.approx(5.4)
    assert storey_height(z, weights, floors, ground_strongest) == pytest.approx(0.4)
    # No weight on the strongest storey yet: the mean of all receivers.
    unweighted = np.array([1.0, 1.0, 1.0, 0.0, 0.0])
    assert storey_height(z, unweighted, floors, np.array([-70.0] * 3 + [-50.0] * 2)) == pytest.approx(0.4)


def _grid_run(step_m: float = 0.25) -> np.ndarray:
    """Three parallel 24 m passes 6 m apart, the receivers 0.5 m up (a robot crossing a big room)."""
    s = np.arange(0.0, 24.0, step_m)
    passes = [np.column_stack([s, np.full_like(s, y), np.full_like(s, 0.5)]) for y in (0.0, 6.0, 12.0)]
    return np.concatenate(passes)


@pytest.mark.parametrize(("path", "seed"), [(l_shape(20.0, 0.25), 8), (_grid_run(), 11)])
def test_the_height_profile_keeps_a_high_phones_own_basin(path: np.ndarray, seed: int) -> None:
    """A phone 7.5 m up heard from 0.5 m: each fixed-height fit started only from the current (low)
    solution stays in its basin, and the heights near the phone's own looked ruled out; fitting each
    height also from its neighbour's fit keeps the true height inside the range the data allow."""
    phone = np.array([13.0, 6.5, 7.5])
    samples, a = scan_run(path, tuple(phone), seed=seed)
    lat = _fed(samples, a, LaterationConfig())
    lat.refine()
    est = lat.estimate()
    assert est is not None and est.height_range_m is not None
    lo, hi = est.height_range_m
    assert lo <= 1.0 and hi >= phone[2]
    assert 2.0 * np.sqrt(est.covariance_m2[2, 2]) >= abs(phone[2] - est.position_m[2])


@pytest.mark.parametrize("seed", [3, 4])
def test_a_lifted_height_backed_by_a_dozen_chunks_from_a_gallery_is_adopted(seed: int) -> None:
    """A phone 7.5 m up: a robot crosses the room at 0.5 m and passes it once on a gallery 5.5 m up
    (14 chunks, three scans each). The profile lifts the phone off the floor and the gallery's
    chunks back it, so the height follows the data instead of staying on the floor."""
    phone = np.array([13.0, 6.5, 7.5])
    s = np.arange(0.0, 7.0, 0.5)
    gallery = np.column_stack([phone[0] - 3.5 + s, np.full_like(s, phone[1] + 0.3), np.full_like(s, 5.5)])
    path = np.concatenate([l_shape(20.0, 0.25), np.repeat(gallery, 3, axis=0)])
    samples, a = scan_run(path, tuple(phone), seed=seed)
    lat = _fed(samples, a, LaterationConfig())
    lat.refine()
    est = lat.estimate()
    assert est is not None and est.height_range_m is not None
    assert est.height_range_m[0] > 2.0  # lifted off the floor, and kept so
    assert abs(est.position_m[2] - phone[2]) < 2.5
